# The gelatin steer with 3DOF position sensing only (sigma_f 0.5 mm, a fluoroscope-like sensor,
# seed sections 3.6-3.7): QuatNet3D (the shipped model, components/estimators/learned/models/
# quatnet3d.pt) estimates the whole tip orientation from the positions and the base roll; with
# the measured position it drives the continuous SMC (seed Fig 3.13 right). The 50 steps at rest
# after homing are the warm-up of section 3.7.1: the estimate converges before the controller
# moves. The eigen-gap of A(theta) is published as quatnet3d.confidence.
name: gelatin-3dof-quatnet3d
description: Gelatin phantom, helical needle (stick_slip torsion), 3DOF sensing (0.5 mm), QuatNet3D + SMC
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
  quatnet3d_error:
    class: components.estimators:AngularErrorMonitor
    period: 25 ms
    parameters: {active_phases: [steer]}

services:
  quatnet3d:
    class: components.estimators.learned.services:QuatNet3DEstimator
    period: 25 ms
    parameters: {model: quatnet3d}
  controller:
    class: components.controllers:SlidingModeController
    period: 25 ms
    parameters: {insertion_speed_mm_per_s: 5.0, rotation_speed_rad_per_s: 6.283185307179586}

connections:
  - target.target -> controller.target
  - tracker.measured_tip2em -> quatnet3d.measured_tip2em
  - tracker.status -> quatnet3d.status
  - setpoint.insertion_mm -> quatnet3d.insertion_mm
  - setpoint.base_roll_rad -> quatnet3d.base_roll_rad
  - quatnet3d.estimated_tip2em -> controller.tip2em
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
  - quatnet3d.estimated_tip2em -> stop.tip2em
  - target.target -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - stop.stop -> monitor.stop
  - needle.tip2em -> quatnet3d_error.true_tip2em
  - quatnet3d.estimated_tip2em -> quatnet3d_error.estimated_tip2em

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: warmup, until: warmup.warmup_done}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
