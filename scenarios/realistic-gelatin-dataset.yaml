# Realistic twin: one training steer for the learned estimators (seed sections 3.5.1, 3.8.1).
# Continuous SMC on the 6DOF coil steers the chapter 3 helical needle (1.24 mm) to a target
# in the reachable cone; the same coil read as 5DOF (AxangNet's input) and with the
# fluoroscope's 0.5 mm (QuatNet3D's) feed the probe, which records what a service reads (one
# frame late, as the estimators do) with the truth:
#   twin dataset --scenario scenarios/realistic-gelatin-dataset.yaml --out datasets/realistic
#
# The realistic truth world (docs/truth-world.md): the same robot as the idealised scenario
# (its models and every robot-side parameter from the calibration bench run on this truth:
# calibration/realistic-ch3-*.json), and a truth apart from them: the flexure-tip needle
# (Table 4.3) with the tissue's curvature, the helical torsion (asymmetric, growing, stick-slip,
# windup kept while inserting), the Aurora's static field error, the bronchoscope's distortion,
# one frame of latency and dropouts. Every truth value is components.truth.setting's, set once
# for all experiments (tests/unit/test_realistic_scenarios.py checks it).
# scorer.measured_error_mm is the targeting error as the seed measured it (tracked tip to the
# target, EM frame).
name: realistic-gelatin-dataset
description: Realistic truth, training steer for AxangNet and QuatNet3D (6DOF SMC, chapter 3 needle)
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
    # truth: the helical torsion, components.truth.setting.torsion_parameters('ch3', 'gelatin')
    parameters:
      helical.channel_factor: 1.0
      model: helical
      helical.reference_insertion_mm: 35.0
      helical.growth_per_mm: 0.011666666666666667
      helical.kinetic_ratio: 0.9
      helical.axial_coupling: 0.1
      helical.frequency_hz: 400.0
      helical.damping_ratio: 0.2
      helical.left_deg: 104.1
      helical.right_deg: 13.9
      helical.contact_radius_mm: 0.62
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
    # truth: the tissue's curvature, components.truth.setting.curvature_parameters('gelatin')
    parameters:
      mean_scale: 1.0
      per_insertion_std: 0.05
      friction_std: 0.15
  tracker:
    class: components.tracking.distortion:DistortedAuroraTracker
    period: 25 ms
    # truth in the sensor: components.truth.setting.tracker_parameters('6dof')
    parameters:
      sensor: 6dof
      noise_std_mm: 0.1
      noise_std_deg: 0.2
      field_error_mm: 0.48
      field_error_deg: 0.3
      field_wavelength_mm: 300.0
      metal_error_mm: 1.0
      metal_error_deg: 1.0
      metal_reference_mm: 10.0
      metal_center_mm: [0.0, 0.0, -14.0]
      dropout_probability: 0.005
      latency_frames: 1
  tracker5:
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
      field_stream: tracker
  tracker3:
    class: components.tracking.distortion:DistortedAuroraTracker
    period: 25 ms
    # truth in the sensor: components.truth.setting.tracker_parameters('3dof')
    parameters:
      sensor: 3dof
      noise_std_mm: 0.5
      field_error_mm: 0.48
      field_error_deg: 0.3
      field_wavelength_mm: 300.0
      metal_error_mm: 1.0
      metal_error_deg: 1.0
      metal_reference_mm: 10.0
      metal_center_mm: [0.0, 0.0, -14.0]
      dropout_probability: 0.005
      latency_frames: 1
      field_stream: tracker
  controller:
    class: components.controllers:SlidingModeController
    period: 25 ms
    parameters: {insertion_speed_mm_per_s: 5.0, rotation_speed_rad_per_s: 6.283185307179586}
  probe:
    class: components.estimators.learned:DatasetProbe
    period: 25 ms
  stop:
    # the steer ends on what the system knows: the tip it estimates passing its target's plane
    class: components.needle.stop:StopRule
    period: 4 ms
  monitor:
    class: components.needle.monitor:SteerMonitor
    period: 4 ms

  scorer:
    # the targeting error as the seed measured it: the tracked tip against the target
    class: components.needle.scoring:MeasuredTargetingScorer
    period: 25 ms
connections:
  - target.target -> controller.target
  - tracker.measured_tip2em -> controller.tip2em
  - controller.command -> setpoint.command: {delay: 1 ms}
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
  - needle.tip2em -> tracker.true_tip2em
  - needle.tip2em -> tracker5.true_tip2em
  - needle.tip2em -> tracker3.true_tip2em
  - needle.tip2em -> probe.true_tip2em
  - tracker5.measured_tip2em -> probe.measured5_tip2em
  - tracker5.status -> probe.status5
  - tracker3.measured_tip2em -> probe.measured3_tip2em
  - tracker3.status -> probe.status3
  - setpoint.insertion_mm -> probe.insertion_mm
  - setpoint.base_roll_rad -> probe.base_roll_rad
  - needle.tip2em -> monitor.tip2em
  - target.target -> monitor.target
  - transmission.needle_insertion_mm -> monitor.insertion_mm
  - tracker.measured_tip2em -> stop.tip2em
  - target.target -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - stop.stop -> monitor.stop
  - tracker.measured_tip2em -> scorer.measured_tip2em
  - tracker.status -> scorer.status
  - target.target -> scorer.target

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: warmup, until: warmup.warmup_done}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
