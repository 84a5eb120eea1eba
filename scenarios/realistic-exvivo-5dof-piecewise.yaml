# Realistic twin: ex vivo inflated porcine lung, 5DOF EKF + piece-wise SMC (seed section 2.3.4).
# Fiducial + ICP registration, a plan around the vessels the registration places (the needle
# stage of the seed's 3-stage plan, re-planned from the needle's sensed pose), 10 random
# targets in the seed (3.67 mm mean, EM tracker frame). Lung truth: the inflated lung's
# tighter radius, layers and fluid-filled septa; the aiming device's launch error (launch:
# LaunchJoint); targets 40-75 mm deep (the seed's steers).
#
# The realistic truth world (docs/truth-world.md): the same robot as the idealised scenario
# (its models and every robot-side parameter from the calibration bench run on this truth:
# calibration/realistic-lung5dof-*.json), and a truth apart from them: the flexure-tip needle
# (Table 4.3) with the tissue's curvature, the helical torsion (asymmetric, growing, stick-slip,
# windup kept while inserting), the Aurora's static field error, the bronchoscope's distortion,
# one frame of latency and dropouts. Every truth value is components.truth.setting's, set once
# for all experiments (tests/unit/test_realistic_scenarios.py checks it).
# scorer.measured_error_mm is the targeting error as the seed measured it (tracked tip to the
# target, EM frame).
name: realistic-exvivo-5dof-piecewise
description: Realistic truth, ex vivo inflated lung, fiducials + ICP, planner, helical lung needle, 5DOF EKF + piece-wise SMC
duration: 150 s
seed: 1

components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    role: model  # the true target: the robot knows it only through the CT and the registration
    parameters: {mode: reachable_cone, insertion_mm: [40, 75], bounding_radius_mm: 200}
  scan:
    class: components.registration.stage:RegistrationMeasurements
    period: 25 ms
    parameters: {target_mode: leaf, noise: live, lung_motion: true}
  registration:
    class: components.registration.stage:RegistrationFit
    period: 25 ms
  vessels:
    # truth: vessels crossing the straight path, as in vivo (the planner sees them through
    # the CT and the registration)
    class: components.planning.vessels:VesselAnatomy
    period: 25 ms
    parameters: {n_vessels: 2, margin_mm: 2.0}
  plan:
    class: components.planning.trigger:PlanNow
    period: 25 ms
    parameters: {active_phases: [steer]}
  planner:
    class: components.planning.stage:PlanningStage
    period: 25 ms
    parameters: {margin_mm: 2.0, min_radius_mm: {calibrated: ../calibration/realistic-lung5dof-needle-radius.json, key: radius_mm}}
  clearance:
    class: components.planning.vessels:ClearanceMonitor
    period: 4 ms
    parameters: {active_phases: [steer]}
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
    # truth: the helical torsion, components.truth.setting.torsion_parameters('lung5dof', 'exvivo')
    parameters:
      helical.channel_factor: 1.874
      model: helical
      helical.reference_insertion_mm: 35.0
      helical.growth_per_mm: 0.011666666666666667
      helical.kinetic_ratio: 0.9
      helical.axial_coupling: 0.1
      helical.frequency_hz: 400.0
      helical.damping_ratio: 0.2
      helical.left_deg: 217.0
      helical.right_deg: 29.0
      helical.contact_radius_mm: 0.34
  needle:
    fmu: ../fmus/build/needle.fmu
    period: 4 ms
    # truth: the flexure-tip needle (Table 4.3), components.truth.setting.needle_parameters()
    parameters:
      model: flexure
      k_x: 1.0361
      k_y: 121.1273
      c_n: 2848.1
      c_b: 1449.9
      c_t: 418.9384
      c_p: 0.1176
      b: 107.2
  curvature:
    class: components.needle.tissue:TissueCurvature
    period: 4 ms
    # truth: the tissue's curvature, components.truth.setting.curvature_parameters('exvivo')
    parameters:
      friction_std: 0.15
      mean_scale: 1.74
      per_insertion_std: 0.1
      layer_length_mm: 10.0
      layer_std: 0.15
      septum_spacing_mm: [10.0, 25.0]
      septum_width_mm: 1.0
      septum_factor: 2.0
  tracker:
    class: components.tracking.distortion:DistortedAuroraTracker
    period: 25 ms
    # truth in the sensor: components.truth.setting.tracker_parameters('5dof')
    parameters:
      sensor: 5dof
      noise_std_mm: 0.1
      noise_std_deg: 0.2
      field_error_mm: 0.7
      field_error_deg: 0.2
      field_wavelength_mm: 300.0
      metal_error_mm: 1.0
      metal_error_deg: 1.0
      metal_reference_mm: 10.0
      metal_center_mm: [0.0, 0.0, -14.0]
      dropout_probability: 0.005
      latency_frames: 1
  stop:
    class: components.needle.stop:StopRule
    period: 4 ms
  monitor:
    class: components.registration.targeting:TwoFrameTargetingMonitor
    period: 4 ms
  estimate_error:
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

  scorer:
    # the targeting error as the seed measured it: the tracked tip against the target
    class: components.needle.scoring:MeasuredTargetingScorer
    period: 25 ms
  launch:
    # truth: the aiming device's launch error, components.truth.setting.LAUNCH_PARAMETERS
    class: components.planning.launch:LaunchJoint
    period: 4 ms
    parameters:
      launch_tilt_std_deg: 3.0
      piercing_std_mm: 1.0
services:
  ekf:
    class: components.estimators:TipEKF
    period: 25 ms
    parameters:
      sensor: 5dof
      # robot-side parameters from the calibration bench (docs/calibration-bench.md)
      radius_mm: {calibrated: ../calibration/realistic-lung5dof-needle-radius.json}
      deadband: static
      deadband_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      roll_offset_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      measurement_std_mm: {calibrated: ../calibration/realistic-lung5dof-tracker-noise.json, key: measurement_std_mm_5dof}
      measurement_std_deg: {calibrated: ../calibration/realistic-lung5dof-tracker-noise.json, key: measurement_std_deg_5dof}
  rigid:
    class: components.estimators:RigidRollEstimator
    period: 25 ms
    parameters:
      axis_source: measured
      roll_offset_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
  lookup:
    class: components.estimators:DeadbandLookupEstimator
    period: 25 ms
    parameters:
      axis_source: measured
      deadband: static
      deadband_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      roll_offset_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
  controller:
    class: components.controllers:PiecewiseSlidingModeController
    period: 25 ms
    parameters:
      segment_length_mm: 10
      insertion_speed_mm_per_s: 5.0
      rotation_speed_rad_per_s: 6.283185307179586
      deadband_model: static
      deadband_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      initial_twist_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}

connections:
  - target.target -> scan.target_placement
  - scan.target_ct -> registration.target_ct
  - target.target -> vessels.target
  - vessels.vessels -> scan.vessels_tissue
  - scan.vessels_ct -> registration.vessels_ct
  - plan.plan_window -> planner.plan_window
  - registration.target_registered -> planner.target
  - registration.vessels_registered -> planner.vessels
  - ekf.estimated_tip2em -> planner.launch2em
  - launch.tip2out -> clearance.tip2em
  - vessels.vessels -> clearance.vessels
  - scan.fiducials_ct -> registration.fiducials_ct
  - scan.fiducials_em -> registration.fiducials_em
  - scan.cloud_em -> registration.cloud_em
  - scan.measured -> registration.measured
  - planner.waypoint -> controller.target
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
  - transmission.needle_insertion_mm -> curvature.insertion_mm
  - curvature.curvature_scale -> needle.curvature_scale
  - curvature.friction_scale -> torsion.friction_scale
  - transmission.needle_insertion_mm -> torsion.insertion_mm
  - transmission.needle_roll_rad -> torsion.base_roll_rad
  - torsion.tip_roll_rad -> needle.roll_rad
  - launch.tip2out -> tracker.true_tip2em
  - launch.tip2out -> monitor.tip2em
  - registration.target_registered -> monitor.target_registered
  - target.target -> monitor.target_true
  - ekf.estimated_tip2em -> stop.tip2em
  - registration.target_registered -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - stop.stop -> monitor.stop
  - transmission.needle_insertion_mm -> monitor.insertion_mm
  - launch.tip2out -> estimate_error.true_tip2em
  - ekf.estimated_tip2em -> estimate_error.estimated_tip2em
  - launch.tip2out -> rigid_error.true_tip2em
  - rigid.estimated_tip2em -> rigid_error.estimated_tip2em
  - launch.tip2out -> lookup_error.true_tip2em
  - lookup.estimated_tip2em -> lookup_error.estimated_tip2em
  - tracker.measured_tip2em -> scorer.measured_tip2em
  - tracker.status -> scorer.status
  - registration.target_registered -> scorer.target
  - needle.tip2em -> launch.tip2launch

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
