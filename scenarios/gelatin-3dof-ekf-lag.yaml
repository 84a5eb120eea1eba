# Seed section 3.1.4, Figs 3.5/3.6: the 3DOF EKF under continuous sliding-mode control against
# injected UNMODELED torsional lag. The gelatin steer of gelatin-3dof-ekf.yaml (3DOF position
# sensing, sigma_f 0.5 mm per axis, seed section 3.7.1; EKF of appendix B in 3dof mode -> SMC),
# with two changes for the experiment:
#   - truth torsion: the static deadband (symmetric backlash, seed section 2.3.2) of full width
#     2C = torsion.deadband_deg; 0 deg is torsionally rigid. Campaigns sweep this width: it is
#     the injected lag. (The seed's static deadband range is the model parameter of Fig 3.5.)
#   - the EKF models NO lag (deadband: none, the torsionally-rigid model, Fig 3.5's black line),
#     all other filter parameters as in gelatin-3dof-ekf.yaml.
# Target: one fixed point for every steer (point mode; "All simulated steers target the same point
# with the same controller parameters", Fig 3.6), reachable inside the 200 mm bounding-radius cone
# (lateral reach 10.9 mm at 65 mm depth; this point is 6.7 mm off axis). The seed then only
# changes the tracker noise (and nothing else) from steer to steer.
# The baselines of gelatin-3dof-ekf.yaml are left out (they do not feed the controller); the
# EKF's angular error is still scored (ekf_error, mean_angular_error_deg).
name: gelatin-3dof-ekf-lag
description: Gelatin phantom, static-deadband truth torsion (injected lag), 3DOF sensing (0.5 mm), lag-unaware EKF + SMC, fixed target
duration: 30 s
seed: 1

components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    parameters: {mode: point, point_mm: [6.0, 3.0, 65.0]}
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
    parameters: {model: deadband, deadband_deg: 0.0}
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

services:
  ekf:
    class: components.estimators:TipEKF
    period: 25 ms
    parameters:
      sensor: 3dof
      # robot-side parameters from the calibration bench (docs/calibration-bench.md); the lag
      # stays unmodelled on purpose (deadband: none)
      measurement_std_mm: {calibrated: ../calibration/tracker-noise.json, key: measurement_std_mm_3dof}
      radius_mm: {calibrated: ../calibration/needle-radius.json}
      deadband: none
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

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
