# The calibration bench of needle-bench.yaml (docs/calibration-bench.md) on the realistic truth
# world (components.truth.setting, docs/truth-world.md): the 1.24 mm helical needle of chapter 3 (a 6DOF coil in its tip), the flexure-tip
# needle in gelatin, the helical torsion truth, Aurora coils with their static field error,
# the bronchoscope's distortion and latency. Its recording calibrates every robot-side
# parameter of the realistic scenarios that use this needle, as the real team would on the bench:
#   twin run scenarios/calibration/realistic-needle-bench-ch3.yaml --out runs/
#   twin calibrate runs/realistic-needle-bench-ch3-1.mcap --fit torsion \
#       --out calibration/realistic-ch3-torsion.json
#   twin calibrate runs/realistic-needle-bench-ch3-1.mcap --fit needle-radius \
#       --out calibration/realistic-ch3-needle-radius.json
#   twin calibrate runs/realistic-needle-bench-ch3-1.mcap --fit tracker-noise \
#       --out calibration/realistic-ch3-tracker-noise.json
name: realistic-needle-bench-ch3
description: Calibration bench on the realistic truth, ch3 needle in gelatin, scripted motion
duration: 45 s
seed: 1

components:
  bench:
    class: components.calibration.robot:ScriptedMotion
    period: 25 ms
    parameters:
      schedule: [5.0, 0.0, 0.0,
                 7.0, 5.0, 0.0,
                 0.5, 0.0, 0.0,
                 1.5, 0.0, 3.141592653589793, 3.0, 0.0, -3.141592653589793,
                 3.0, 0.0, 3.141592653589793, 3.0, 0.0, -3.141592653589793,
                 0.5, 5.0, 6.283185307179586, 1.0, 5.0, -6.283185307179586,
                 1.0, 5.0, 6.283185307179586, 1.0, 5.0, -6.283185307179586,
                 1.0, 5.0, 6.283185307179586]
      names: [rest, insert, settle, sweep, sweep, sweep, sweep,
              insert_sweep, insert_sweep, insert_sweep, insert_sweep, insert_sweep]
  setpoint:
    class: components.needle.setpoint:SetpointGenerator
    period: 4 ms
    parameters: {active_phases: [calibrate]}
  transmission:
    fmu: ../../fmus/build/transmission.fmu
    period: 4 ms
    parameters: {start_offset_needle_insertion: 0.0}
  torsion:
    fmu: ../../fmus/build/torsion.fmu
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
    fmu: ../../fmus/build/needle.fmu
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

connections:
  - bench.command -> setpoint.command: {delay: 1 ms}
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

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: calibrate, until: bench.schedule_done}

record: {path: "runs/{name}-{seed}.mcap"}
