# A steer in a 10 % gelatin phantom with the helical needle and a 5DOF Aurora coil (seed sections
# 2.3.2-2.3.3 and 3.1.4): the tracker sees no roll, so the tip roll comes from the EKF of
# appendix B (unicycle + deadband, 5DOF tangent-space axis measurement), which feeds the
# continuous sliding-mode controller (lambda1 5 mm/s, lambda2 2*pi rad/s, 40 Hz). The truth of
# the base-to-tip roll is the frozen stick_slip torsion model, its friction growing with the
# inserted length. Beside the EKF, two baselines (rigid roll, deadband lookup) are scored by
# their own AngularErrorMonitors; only the EKF drives the controller.
#
# Deadband of the EKF and the lookup: calibrated from the truth model's MEASURED loop with
#   python -m components.estimators.deadband --model stick_slip --insertion-mm 35 \
#       --insertion-speed-mm-per-s 5 --rate-deg-per-s 360
# (base swept +-360 deg at lambda2 while inserting at lambda1 from 35 mm, the middle of a
# 0-70 mm steer): steady lags C_l 38.3 deg, C_r 17.2 deg. The quasi-static loop (insertion held,
# Fig 3.4's plateau) is much wider (2C 108 deg at 35 mm) because axial sliding releases the
# twist while the needle inserts; see docs/estimation.md for both and their results.
# The EKF's and the lookup's initial_hysteresis_deg, -32.5 deg (the bench's state at rest,
# measured against the quasi-static band, 111.6 deg wide), lies outside their band, the
# loop seen while inserting, [-26.05, 38.92] (left_deg / right_deg): they start clamped to
# its right edge, -26.05 deg (DeadbandModel.initial_state).
name: gelatin-5dof-ekf
description: Gelatin phantom, helical needle (stick_slip torsion), 5DOF Aurora, EKF + SMC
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
    parameters: {sensor: 5dof, noise_std_mm: 0.1, noise_std_deg: 0.2}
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

services:
  ekf:
    class: components.estimators:TipEKF
    period: 25 ms
    parameters:
      sensor: 5dof
      # robot-side parameters from the calibration bench (docs/calibration-bench.md): the loop
      # the tip goes through while inserting, as continuous control turns it
      radius_mm: {calibrated: ../calibration/needle-radius.json}
      deadband: asymmetric
      left_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      right_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      measurement_std_mm: {calibrated: ../calibration/tracker-noise.json, key: measurement_std_mm_5dof}
      measurement_std_deg: {calibrated: ../calibration/tracker-noise.json, key: measurement_std_deg_5dof}
  rigid:
    class: components.estimators:RigidRollEstimator
    period: 25 ms
    parameters:
      axis_source: measured
      roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}
  lookup:
    class: components.estimators:DeadbandLookupEstimator
    period: 25 ms
    parameters:
      axis_source: measured
      deadband: asymmetric
      left_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      right_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}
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

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
