# One training steer for the learned estimators (seed sections 3.5.1, 3.7.1, 3.8.1): continuous
# SMC (lambda1 5 mm/s, lambda2 2*pi rad/s, 40 Hz) on 6DOF feedback steers the helical needle
# (frozen stick_slip torsion truth, unicycle r 100 mm) to a target drawn in the reachable cone
# (200 mm bounding radius, insertion 40-75 mm). Beside the 6DOF coil that closes the loop, a 5DOF
# coil (0.1 mm / 0.2 deg, AxangNet's input) and a 3DOF sensor (sigma_f 0.5 mm, QuatNet3D's input)
# watch the same tip; the probe records, at 40 Hz, exactly what an estimator service would read,
# with the truth. After homing, 50 steps at rest (the warm-up of section 3.7.1), then the steer.
# Everything runs in the master (no services): a dataset is 300 of these, `twin dataset`.
name: gelatin-dataset
description: Training steer for AxangNet / QuatNet3D (6DOF SMC, stick_slip truth, 5DOF + 3DOF probes)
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
    parameters: {sensor: 6dof, noise_std_mm: 0.1, noise_std_deg: 0.2}
  tracker5:
    class: components.tracking:AuroraTracker
    period: 25 ms
    parameters: {sensor: 5dof, noise_std_mm: 0.1, noise_std_deg: 0.2}
  tracker3:
    class: components.tracking:AuroraTracker
    period: 25 ms
    parameters: {sensor: 3dof, noise_std_mm: 0.5}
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

connections:
  - target.target -> controller.target
  - tracker.measured_tip2em -> controller.tip2em
  - controller.command -> setpoint.command: {delay: 1 ms}
  - setpoint.insertion_mm -> transmission.needle_insertion_setpoint_mm
  - setpoint.base_roll_rad -> transmission.needle_roll_setpoint_rad
  - setpoint.heartbeat -> transmission.host_heartbeat
  - transmission.needle_insertion_mm -> needle.insertion_mm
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

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: warmup, until: warmup.warmup_done}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
