# Realistic twin: in vivo breath-hold steering (seed section 2.3.5), 5DOF EKF + piece-wise SMC.
# invivo-lung-breathhold on the realistic truth: the seed's 3 steers (3.4, 1.78, 1.88 mm, EM
# tracker frame). Lung truth beyond the ventilator: cardiac motion, the scope tip riding half
# the airway's motion (and the tracker's distortion with it), the CT at another lung volume;
# the inflated lung's tighter radius, layers and septa; the aiming device's launch error.
#
# The realistic truth world (docs/truth-world.md): the same robot as the idealised scenario
# (its models and every robot-side parameter from the calibration bench run on this truth:
# calibration/realistic-lung5dof-*.json), and a truth apart from them: the flexure-tip needle
# (Table 4.3) with the tissue's curvature, the helical torsion (asymmetric, growing, stick-slip,
# windup kept while inserting), the Aurora's static field error, the bronchoscope's distortion,
# one frame of latency and dropouts. Every truth value is components.truth.setting's, set once
# for all experiments (tests/scenarios/test_realistic.py checks it). scorer.measured_error_mm is
# the targeting error as the seed measured it (tracked tip to the target, EM frame).
name: realistic-invivo-5dof-piecewise
description: Realistic truth, in vivo breathing lung, breath-hold gating, helical lung needle, 5DOF EKF + piece-wise SMC
duration: 400 s
seed: 1

components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    role: model  # the true lesion in tissue: the robot knows it only through the CT
    parameters: {mode: reachable_cone, insertion_mm: [40, 75]}
  vessels:
    class: components.planning.vessels:VesselAnatomy
    period: 25 ms
    parameters: {n_vessels: 2, margin_mm: 2.0}
  lung:
    fmu: ../fmus/build/lung.fmu
    period: 4 ms
    parameters: {seed: 7}
  gate:
    class: components.lung.gating:BreathHoldGate
    period: 4 ms
    # plan_min_s: a nominal time to localize the fiducials and replan (chosen, not the seed's)
    parameters: {gating: true, plan_hold: true, plan_min_s: 4.0, active_phases: [steer]}
  tissue:
    # truth: the live lung beyond the ventilator (heartbeat, breathing scope tip, the CT
    # at another volume), components.truth.setting.INVIVO_TISSUE_PARAMETERS
    class: components.lung.cardiac:BeatingTissueCoupling
    period: 4 ms
    parameters:
      target_tissue_mm: [5.0, -4.0, 60.0]
      cardiac_amplitude_mm: 2.0
      heart_rate_bpm: 90.0
      heart_distance_mm: [20.0, 60.0]
      cardiac_decay_mm: 30.0
      scope_follow: 0.5
      reference_volume_ml: 525.0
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
    # truth: the helical torsion, components.truth.setting.torsion_parameters('lung5dof', 'invivo')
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
    # truth: the tissue's curvature, components.truth.setting.curvature_parameters('invivo')
    parameters:
      friction_std: 0.15
      mean_scale: 1.74
      per_insertion_std: 0.1
      layer_length_mm: 10.0
      layer_std: 0.15
      septum_spacing_mm: [10.0, 25.0]
      septum_width_mm: 1.0
      septum_factor: 1.5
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
      metal_moves: true
      dropout_probability: 0.005
      latency_frames: 1
  scan:
    class: components.registration.stage:RegistrationMeasurements
    period: 4 ms
    # the lung moved against the chest wall since the CT (ICP from 7.3 mm, section 2.3.5)
    parameters: {target_mode: leaf, noise: live, lung_motion: true}
  registration:
    class: components.registration.stage:RegistrationFit
    period: 4 ms
  planner:
    class: components.planning.stage:PlanningStage
    period: 25 ms
    # 2 mm of margin beyond the needle radius: the steered tip strays up to about 1.4 mm from
    # the plan (piece-wise segments, tissue motion), and with the default 1 mm the needle touched
    # a vessel in seed 3 (steered clearance -0.43 mm)
    parameters: {margin_mm: 2.0, min_radius_mm: {calibrated: ../calibration/realistic-lung5dof-needle-radius.json, key: radius_mm}}
  stop:
    class: components.needle.stop:StopRule
    period: 4 ms
  monitor:
    class: components.registration.targeting:TwoFrameTargetingMonitor
    period: 4 ms
  clearance:
    class: components.planning.vessels:ClearanceMonitor
    period: 4 ms
    parameters: {active_phases: [steer]}
  estimate_error:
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
      # robot-side parameters from the calibration bench (docs/calibration-bench.md); the
      # deadband is the quasi-static plateau the piece-wise rotations go through (the header)
      radius_mm: {calibrated: ../calibration/realistic-lung5dof-needle-radius.json}
      deadband: static
      deadband_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      roll_offset_deg: {calibrated: ../calibration/realistic-lung5dof-torsion.json}
      measurement_std_mm: {calibrated: ../calibration/realistic-lung5dof-tracker-noise.json, key: measurement_std_mm_5dof}
      measurement_std_deg: {calibrated: ../calibration/realistic-lung5dof-tracker-noise.json, key: measurement_std_deg_5dof}
      # between steer windows the tip rides the breathing tissue, which the EKF's process model
      # does not describe: per-step noise of the size of that motion (rms 0.07 mm, peak 0.43 mm
      # per 25 ms at the tip), so the estimate follows the tracker and starts each hold on it
      free_process_std_mm: 0.1
      # and that motion tells nothing about the roll: outside the windows the update leaves the
      # roll and the hysteresis state alone (Schmidt consider states)
      free_consider_roll: true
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
  # the seeded target, fixed in tissue (tissue frame = EM at the CT volume)
  - target.target -> tissue.target_tissue
  - target.target -> vessels.target
  - vessels.vessels -> tissue.vessels_tissue
  # lung and gate
  - gate.breath_hold -> lung.breath_hold: {delay: 1 ms}
  - lung.phase -> gate.lung_phase
  - setpoint.insertion_mm -> gate.insertion_mm
  - gate.steer_enable -> controller.enable
  - gate.steer_enable -> ekf.steer_enable
  - gate.steer_enable -> setpoint.enable: {delay: 1 ms}
  # tissue coupling
  - lung.volume_ml -> tissue.volume_ml
  - transmission.needle_insertion_mm -> tissue.insertion_mm
  - launch.tip2out -> tissue.needle_tip2tissue: {delay: 1 ms}
  - tissue.effective_insertion_mm -> needle.insertion_mm
  - tissue.effective_insertion_mm -> curvature.insertion_mm
  - curvature.curvature_scale -> needle.curvature_scale
  - curvature.friction_scale -> torsion.friction_scale
  - tissue.effective_insertion_mm -> torsion.insertion_mm
  # the CT before the procedure, the EM measurements in the first hold (the gate's plan
  # state), the fit, and the plan; the controller pursues the plan, then the registered target
  - target.target -> scan.target_placement
  - vessels.vessels -> scan.vessels_tissue
  - tissue.target2em -> scan.target_now
  - gate.plan_window -> scan.register
  - scan.target_ct -> registration.target_ct
  - scan.vessels_ct -> registration.vessels_ct
  - scan.fiducials_ct -> registration.fiducials_ct
  - scan.fiducials_em -> registration.fiducials_em
  - scan.cloud_em -> registration.cloud_em
  - scan.measured -> registration.measured
  - gate.plan_window -> planner.plan_window
  - registration.target_registered -> planner.target
  - registration.vessels_registered -> planner.vessels
  - ekf.estimated_tip2em -> planner.launch2em
  - planner.plan_ready -> gate.plan_ready: {delay: 1 ms}
  - planner.waypoint -> controller.target
  # the stop, on what the system knows
  - ekf.estimated_tip2em -> stop.tip2em
  - registration.target_registered -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - gate.steer_enable -> stop.enable
  # scoring: the true tip against the registered and the true target, and the true vessels
  - registration.target_registered -> monitor.target_registered
  - tissue.target2em -> monitor.target_true
  - stop.stop -> monitor.stop
  - tissue.tip2em -> clearance.tip2em
  - tissue.vessels2em -> clearance.vessels
  # estimation and control (as gelatin-5dof-ekf-piecewise)
  - tracker.measured_tip2em -> ekf.measured_tip2em
  - tracker.status -> ekf.status
  - setpoint.insertion_mm -> ekf.insertion_mm
  - setpoint.base_roll_rad -> ekf.base_roll_rad
  - ekf.estimated_tip2em -> controller.tip2em
  - controller.command -> setpoint.command: {delay: 1 ms}
  - setpoint.base_roll_rad -> controller.base_roll_rad
  - setpoint.insertion_mm -> transmission.needle_insertion_setpoint_mm
  - setpoint.base_roll_rad -> transmission.needle_roll_setpoint_rad
  - setpoint.heartbeat -> transmission.host_heartbeat
  - transmission.needle_roll_rad -> torsion.base_roll_rad
  - torsion.tip_roll_rad -> needle.roll_rad
  # the tip in EM: tracker, monitor, EKF error
  - tissue.tip2em -> tracker.true_tip2em
  - tissue.tip2em -> monitor.tip2em
  - transmission.needle_insertion_mm -> monitor.insertion_mm
  - tissue.tip2em -> estimate_error.true_tip2em
  - ekf.estimated_tip2em -> estimate_error.estimated_tip2em
  - tracker.measured_tip2em -> scorer.measured_tip2em
  - tracker.status -> scorer.status
  - registration.target_registered -> scorer.target
  - needle.tip2em -> launch.tip2launch
  - tissue.scope2em -> tracker.metal2em

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
# a checkpoint per breath hold (the plan hold, then each steer window) besides the phases':
# `twin fork RUN.mcap --at gate.steer#2` (the third hold) starts from one without running on
checkpoints: {events: [gate.plan, gate.steer]}
