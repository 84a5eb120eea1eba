# Piece-wise sliding-mode control (seed section 2.3.3) with the 5DOF deadband EKF on the helical
# needle: pure-insertion segments of 10 mm; between segments the controller reorients the base
# through the deadband and leaves the tip at the middle of it. Targets near 50 mm deep, as the
# seed's (under 4 mm over trajectories averaging 50 mm).
#
# The controller rotates with the insertion stopped, so it uses the truth model's quasi-static
# plateau: 2C about 108 deg at 35 mm (Fig 3.4, measured with
#   python -m components.estimators.deadband --model stick_slip --insertion-mm 35
# ), as a static deadband; after homing the twist sits about -32 deg from the middle. The EKF and
# the lookup baseline assume the same plateau: the twist they must follow is made in those
# rotations. With the loop measured while inserting (C_l 38.3, C_r 17.2 deg, gelatin-5dof-ekf's,
# for continuous SMC) each reorientation left 15-40 deg of roll error at the next insertion.
name: gelatin-5dof-ekf-piecewise
description: Gelatin phantom, helical needle (stick_slip torsion), 5DOF Aurora, EKF + piece-wise SMC
duration: 60 s
seed: 1

components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    parameters: {mode: reachable_cone, insertion_mm: [45, 55], bounding_radius_mm: 200}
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
      # robot-side parameters from the calibration bench (docs/calibration-bench.md)
      radius_mm: {calibrated: ../calibration/needle-radius.json}
      deadband: static
      deadband_deg: {calibrated: ../calibration/torsion-stick-slip.json}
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
      deadband: static
      deadband_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}
  controller:
    class: components.controllers:PiecewiseSlidingModeController
    period: 25 ms
    parameters:
      segment_length_mm: 10
      insertion_speed_mm_per_s: 5.0
      rotation_speed_rad_per_s: 6.283185307179586
      deadband_model: static
      deadband_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      initial_twist_deg: {calibrated: ../calibration/torsion-stick-slip.json}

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
  - setpoint.base_roll_rad -> controller.base_roll_rad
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
