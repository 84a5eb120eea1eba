# The seed's finite-difference method (section 3.6.1) in the loop: 3DOF positions (0.5 mm), the
# tip axis from eq 3.4's chord over n = 20 samples, and AxangNet's roll (the shipped ensemble,
# fed that numerical axis) turned about it; the pose drives the continuous SMC. n = 10:
# --set fd.window=10.
name: gelatin-3dof-fd
description: Gelatin phantom, helical needle (stick_slip torsion), 3DOF sensing (0.5 mm), FD axis + AxangNet roll + SMC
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
    parameters: {sensor: 3dof, noise_std_mm: 0.5}
  stop:
    # the steer ends on what the system knows: the tip it estimates passing its target's plane
    class: components.needle.stop:StopRule
    period: 4 ms
  monitor:
    class: components.needle.monitor:SteerMonitor
    period: 4 ms
  fd_error:
    class: components.estimators:AngularErrorMonitor
    period: 25 ms
    parameters: {active_phases: [steer]}

services:
  fd:
    class: components.estimators.learned.services:AxangNetEstimator
    period: 25 ms
    parameters: {model: axangnet, axis_source: finite_difference, window: 20}
  controller:
    class: components.controllers:SlidingModeController
    period: 25 ms
    parameters: {insertion_speed_mm_per_s: 5.0, rotation_speed_rad_per_s: 6.283185307179586}

connections:
  - target.target -> controller.target
  - tracker.measured_tip2em -> fd.measured_tip2em
  - tracker.status -> fd.status
  - setpoint.insertion_mm -> fd.insertion_mm
  - setpoint.base_roll_rad -> fd.base_roll_rad
  - fd.estimated_tip2em -> controller.tip2em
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
  - fd.estimated_tip2em -> stop.tip2em
  - target.target -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - stop.stop -> monitor.stop
  - needle.tip2em -> fd_error.true_tip2em
  - fd.estimated_tip2em -> fd_error.estimated_tip2em

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: warmup, until: warmup.warmup_done}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
