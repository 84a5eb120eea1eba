# The gelatin steer of gelatin-5dof-ekf.yaml with 3DOF position sensing only (a fluoroscope-like
# sensor, sigma 0.5 mm per axis, seed sections 3.6-3.7): the EKF of appendix B in 3dof mode
# (position residuals only, seed Fig 3.6) feeds the continuous sliding-mode controller; the tip
# axis and roll are unobserved except through the model and the path's curvature. Beside it:
# the rigid baseline on the finite-difference axis of eq 3.4 (n = 20; it IS the FD estimator of
# section 3.6.1 with the roll taken from the base), the FD estimator with n = 10, and the
# deadband lookup on the n = 20 FD axis, each scored by its own AngularErrorMonitor.
# Deadband: the same measured calibration of the stick_slip truth as gelatin-5dof-ekf.yaml
# (C_l 38.3 deg, C_r 17.2 deg; see that file and docs/estimation.md).
# The EKF's and the lookup's initial_hysteresis_deg, -32.5 deg (the bench's state at rest,
# measured against the quasi-static band, 111.6 deg wide), lies outside their band, the
# loop seen while inserting, [-26.05, 38.92] (left_deg / right_deg): they start clamped to
# its right edge, -26.05 deg (DeadbandModel.initial_state).
name: gelatin-3dof-ekf
description: Gelatin phantom, helical needle (stick_slip torsion), 3DOF position sensing (0.5 mm), EKF + SMC
duration: 30 s
seed: 1

components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    parameters: {mode: reachable_cone, insertion_mm: [40, 75], bounding_radius_mm: 200}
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
  ekf_error:
    class: components.estimators:AngularErrorMonitor
    period: 25 ms
    parameters: {active_phases: [steer]}
  rigid_error:
    class: components.estimators:AngularErrorMonitor
    period: 25 ms
    parameters: {active_phases: [steer]}
  lookup_error:
    class: components.estimators:AngularErrorMonitor
    period: 25 ms
    parameters: {active_phases: [steer]}
  fd10_error:
    class: components.estimators:AngularErrorMonitor
    period: 25 ms
    parameters: {active_phases: [steer]}

services:
  ekf:
    class: components.estimators:TipEKF
    period: 25 ms
    parameters:
      sensor: 3dof
      # robot-side parameters from the calibration bench (docs/calibration-bench.md)
      measurement_std_mm: {calibrated: ../calibration/tracker-noise.json, key: measurement_std_mm_3dof}
      radius_mm: {calibrated: ../calibration/needle-radius.json}
      deadband: asymmetric
      left_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      right_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}
  rigid:
    class: components.estimators:RigidRollEstimator
    period: 25 ms
    parameters:
      axis_source: finite_difference
      window: 20
      roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}
  lookup:
    class: components.estimators:DeadbandLookupEstimator
    period: 25 ms
    parameters:
      axis_source: finite_difference
      window: 20
      deadband: asymmetric
      left_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      right_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}
  fd10:
    class: components.estimators:FiniteDifferenceAxis
    period: 25 ms
    parameters: {window: 10, roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}}
  controller:
    class: components.controllers:SlidingModeController
    period: 25 ms
    parameters: {insertion_speed_mm_per_s: 5.0, rotation_speed_rad_per_s: 6.283185307179586}

connections:
  - target.target -> controller.target
  - tracker.measured_tip2em -> ekf.measured_tip2em
  - tracker.status -> ekf.status
  - setpoint.insertion_mm -> ekf.insertion_mm
  - setpoint.base_roll_rad -> ekf.base_roll_rad
  - ekf.estimated_tip2em -> controller.tip2em
  - tracker.measured_tip2em -> rigid.measured_tip2em
  - tracker.status -> rigid.status
  - setpoint.insertion_mm -> rigid.insertion_mm
  - setpoint.base_roll_rad -> rigid.base_roll_rad
  - tracker.measured_tip2em -> lookup.measured_tip2em
  - tracker.status -> lookup.status
  - setpoint.insertion_mm -> lookup.insertion_mm
  - setpoint.base_roll_rad -> lookup.base_roll_rad
  - tracker.measured_tip2em -> fd10.measured_tip2em
  - tracker.status -> fd10.status
  - setpoint.insertion_mm -> fd10.insertion_mm
  - setpoint.base_roll_rad -> fd10.base_roll_rad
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
  - ekf.estimated_tip2em -> stop.tip2em
  - target.target -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - stop.stop -> monitor.stop
  - needle.tip2em -> ekf_error.true_tip2em
  - ekf.estimated_tip2em -> ekf_error.estimated_tip2em
  - needle.tip2em -> rigid_error.true_tip2em
  - rigid.estimated_tip2em -> rigid_error.estimated_tip2em
  - needle.tip2em -> lookup_error.true_tip2em
  - lookup.estimated_tip2em -> lookup_error.estimated_tip2em
  - needle.tip2em -> fd10_error.true_tip2em
  - fd10.estimated_tip2em -> fd10_error.estimated_tip2em

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
