# Ex vivo lung (issue 5): a statically inflated porcine lung, CT-to-EM registration by four
# live-tracked chest-wall fiducials refined by ICP on an airway probe cloud, done once before the
# steer (the seed's FRE about 3.4 mm and ICP cloud RMS about 7 -> 3.3 mm), then the steer of
# gelatin-5dof-ekf-piecewise: helical needle (stick_slip torsion), transmission homing, 5DOF
# Aurora, TipEKF, piece-wise SMC.
#
# Truth firewall (docs/truth.md): the true target (target, role: model, drawn in the needle's
# reachable workspace) reaches the robot only through the scan (RegistrationMeasurements, a
# sensor: the CT and the fiducial and probe readings, the lung moved since the scan) and the
# fit (RegistrationFit, a decision). The target is the end of an airway leaf in CT; the
# controller aims at it as mapped to EM by the ESTIMATED registration; the steer stops on the
# EKF's tip passing its plane. The monitor scores both frames: targeting_error_mm /
# targeting_error_tracker_mm (tip to the registered target, what the seed measures) and
# targeting_error_ct_mm (tip to the true target, registration error included).
#
# The EKF and the lookup baseline assume the quasi-static deadband plateau (2C = 108 deg) that
# the piece-wise controller's rotations, made with the insertion stopped, go through (see
# gelatin-5dof-ekf-piecewise; seeds 1-10: 1.43 mm tracker / 2.13 mm CT with the loop measured
# while inserting, 0.37 / 1.78 mm with the plateau).
#
# Aiming is not modelled: the needle launches from the EM origin along +z, and the patient is
# placed (the true ct2em's translation) so that the true target lies in the needle's reachable
# workspace at 45-55 mm depth (as gelatin-5dof-ekf-piecewise's TargetSource).
name: exvivo-lung-5dof-piecewise
description: Ex vivo static lung, fiducial + ICP registration, helical needle, 5DOF EKF + piece-wise SMC
duration: 60 s
seed: 1

components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    role: model  # the true target: the robot knows it only through the CT and the registration
    parameters: {mode: reachable_cone, insertion_mm: [45, 55], bounding_radius_mm: 200}
  scan:
    class: components.registration.stage:RegistrationMeasurements
    period: 25 ms
    parameters: {target_mode: leaf, noise: live, lung_motion: true}
  registration:
    class: components.registration.stage:RegistrationFit
    period: 25 ms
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
    class: components.needle.stop:StopRule
    period: 4 ms
  monitor:
    class: components.registration.targeting:TwoFrameTargetingMonitor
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
  - target.target -> scan.target_placement
  - scan.target_ct -> registration.target_ct
  - scan.fiducials_ct -> registration.fiducials_ct
  - scan.fiducials_em -> registration.fiducials_em
  - scan.cloud_em -> registration.cloud_em
  - scan.measured -> registration.measured
  - registration.target_registered -> controller.target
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
  - registration.target_registered -> monitor.target_registered
  - target.target -> monitor.target_true
  - ekf.estimated_tip2em -> stop.tip2em
  - registration.target_registered -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - stop.stop -> monitor.stop
  - transmission.needle_insertion_mm -> monitor.insertion_mm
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
