# The gelatin steer of gelatin-5dof-ekf.yaml (helical needle, frozen stick_slip torsion truth, 5DOF
# Aurora 0.1 mm / 0.2 deg, continuous SMC lambda1 5 mm/s, lambda2 2*pi rad/s, 40 Hz) with the
# learned 5DOF estimator of seed section 3.5 in the loop: AxangNet (the shipped ensemble of 10,
# components/estimators/learned/models/axangnet.pt) turns the measured axis, the position and the
# base roll into the tip roll; its pose drives the controller (seed Fig 3.13 left) and its
# AngularErrorMonitor scores it. After homing, 50 steps at rest (the dataset's warm-up), then the
# steer. Another model: --set axangnet.model=PATH; MC-dropout: --set axangnet.uncertainty=mc_dropout.
name: gelatin-5dof-axangnet
description: Gelatin phantom, helical needle (stick_slip torsion), 5DOF Aurora, AxangNet + SMC
duration: 30 s
seed: 1

components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    parameters: {mode: reachable_cone, insertion_mm: [40, 75], bounding_radius_mm: 200}
  warmup:
    class: components.estimators.learned:WarmupTimer
    period: 25 ms
    parameters: {steps: 50}
  setpoint:
    class: components.needle.setpoint:SetpointGenerator
    period: 4 ms
    parameters: {active_phases: [steer]}
  transmission:
    fmu: ../fmus/build/transmission.fmu
    period: 4 ms
    parameters: {start_offset_needle_insertion: 0.0}
  torsion:
    fmu: ../fmus/build/torsion.fmu
    period: 4 ms
    parameters: {model: stick_slip}
  needle:
    fmu: ../fmus/build/needle.fmu
    period: 4 ms
    parameters: {model: unicycle, radius_mm: 100}
  tracker:
    class: components.tracking:AuroraTracker
    period: 25 ms
    parameters: {sensor: 5dof, noise_std_mm: 0.1, noise_std_deg: 0.2}
  stop:
    # the steer ends on what the system knows: the tip it estimates passing its target's plane
    class: components.needle.stop:StopRule
    period: 4 ms
  monitor:
    class: components.needle.monitor:SteerMonitor
    period: 4 ms
  axangnet_error:
    class: components.estimators:AngularErrorMonitor
    period: 25 ms
    parameters: {active_phases: [steer]}

services:
  axangnet:
    class: components.estimators.learned.services:AxangNetEstimator
    period: 25 ms
    parameters: {model: axangnet, axis_source: measured}
  controller:
    class: components.controllers:SlidingModeController
    period: 25 ms
    parameters: {insertion_speed_mm_per_s: 5.0, rotation_speed_rad_per_s: 6.283185307179586}

connections:
  - target.target -> controller.target
  - tracker.measured_tip2em -> axangnet.measured_tip2em
  - tracker.status -> axangnet.status
  - setpoint.insertion_mm -> axangnet.insertion_mm
  - setpoint.base_roll_rad -> axangnet.base_roll_rad
  - axangnet.estimated_tip2em -> controller.tip2em
  - controller.command -> setpoint.command: {delay: 1 ms}
  - setpoint.insertion_mm -> transmission.needle_insertion_setpoint_mm
  - setpoint.base_roll_rad -> transmission.needle_roll_setpoint_rad
  - setpoint.heartbeat -> transmission.host_heartbeat
  - transmission.needle_insertion_mm -> needle.insertion_mm
  - transmission.needle_insertion_mm -> torsion.insertion_mm
  - transmission.needle_roll_rad -> torsion.base_roll_rad
  - torsion.tip_roll_rad -> needle.roll_rad
  - needle.tip2em -> tracker.true_tip2em
  - needle.tip2em -> monitor.tip2em
  - target.target -> monitor.target
  - transmission.needle_insertion_mm -> monitor.insertion_mm
  - axangnet.estimated_tip2em -> stop.tip2em
  - target.target -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - stop.stop -> monitor.stop
  - needle.tip2em -> axangnet_error.true_tip2em
  - axangnet.estimated_tip2em -> axangnet_error.estimated_tip2em

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: warmup, until: warmup.warmup_done}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
