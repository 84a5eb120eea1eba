# In vivo breath-hold steering (seed section 2.3.5): a ventilated lung, the breath-hold gate and
# the needle embedded in breathing tissue, with the 5DOF EKF + piece-wise SMC of
# gelatin-5dof-ekf-piecewise. The README's main scenario; docs/lung-procedure.md explains it.
#
# Truth firewall (docs/truth.md): the robot knows only what it senses. The true tip reaches it
# through the tracker, the true target and vessels through the CT and the registration made in
# the plan hold; the steer stops on the EKF's tip passing the registered target's plane.
#
# - target: a seeded TargetSource in the needle's reachable workspace, 40-75 mm deep (the seed's
#   trials: 43, 48, 74 mm), in the tissue frame (= CT = EM at the CT volume, 750 mL, the hold
#   plateau): the true lesion (role: model). The tissue fixes it in tissue; the CT sees it.
# - vessels: VesselAnatomy: 2 true vessels fixed in tissue across the straight path from the
#   needle's launch to the target (a scene in which a plan exists); the tissue moves them.
# - lung: volume-controlled ventilator FMU (750 mL, 15 bpm, PEEP 10, leak after 10 s). Its `seed`
#   parameter (breath-to-breath variation) is fixed at 7: every run seed breathes the same
#   breaths; the run seed draws the target, the registration, the vessels and the tracker noise.
# - gate: BreathHoldGate. The first hold is the plan hold (plan_hold): the registration and the
#   plan are made in it, then the gate releases. Per segment afterwards: hold, one 10 mm segment
#   (the piece-wise controller's "reorient, insert"), 1 s pause with zero input while the EKF
#   keeps receiving measurements, release, two breathing cycles. `--set gate.gating=false`
#   steers through the breathing (and skips the plan hold: the plan is made at once).
# - tissue: TissueCoupling: the needle FMU integrates in the tissue frame, driven by the
#   insertion relative to the tissue; the tracker, the monitor and the EKF see the tip in EM.
# - scan: RegistrationMeasurements (a sensor): the CT before the procedure (target, vessels,
#   fiducial spheres), and in the plan hold the 4 live chest-wall fiducials' EM readings and a
#   probe cloud in the airways, the anatomy where the truth has it then.
# - registration: RegistrationFit (a decision): fiducials, then trimmed ICP; the CT's target
#   and vessels mapped into EM once, and held there: the registered target is fixed in EM.
# - planner: PlanningStage: in the plan hold, from the EKF's launch pose to the registered
#   target, around the registered vessels; the controller pursues the plan, then the target.
# - stop: StopRule: the EKF's tip passing the registered target's plane, in a steer window.
# - monitor: TwoFrameTargetingMonitor (a scorer): at the stop, the true tip against the
#   registered target (tracker frame, targeting_error_mm = targeting_error_tracker_mm) and the
#   true one (CT frame); clearance: ClearanceMonitor, the true tip against the true vessels.
# - ekf: the piece-wise controller turns the base with the insertion stopped; the band that holds
#   then is the quasi-static plateau of the stick-slip truth (2C = 108.5 deg: `python -m
#   components.estimators.deadband --model stick_slip --insertion-mm 35`), not the loop
#   measured while inserting (C_l 38.3, C_r 17.2 deg), which left 15-40 deg of roll error after
#   each reorientation (seed 1: 2.21 -> 0.36 mm). Between steer windows the tip rides the tissue:
#   free_process_std_mm lets the position follow the tracker, and free_consider_roll keeps that
#   unmodelled motion out of the roll.
#
# Figures (docs/lung-procedure.md): python tools/seed_table.py scenarios/invivo-lung-breathhold.yaml
#   --seeds 1-10 --columns targeting_error_ct_mm,trajectory_length_mm,breath_holds,fre_mm
name: invivo-lung-breathhold
description: In vivo breathing lung, breath-hold gating, tissue coupling, 5DOF EKF + piece-wise SMC
duration: 200 s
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
    class: components.lung.tissue:TissueCoupling
    period: 4 ms
    parameters: {target_tissue_mm: [5.0, -4.0, 60.0]}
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
  scan:
    class: components.registration.stage:RegistrationMeasurements
    period: 4 ms
    parameters: {target_mode: leaf, noise: live}
  registration:
    class: components.registration.stage:RegistrationFit
    period: 4 ms
  planner:
    class: components.planning.stage:PlanningStage
    period: 25 ms
    # 2 mm of margin beyond the needle radius: the steered tip strays up to about 1.4 mm from
    # the plan (piece-wise segments, tissue motion), and with the default 1 mm the needle touched
    # a vessel in seed 3 (steered clearance -0.43 mm)
    parameters: {margin_mm: 2.0, min_radius_mm: {calibrated: ../calibration/needle-radius.json, key: radius_mm}}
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
  ekf_error:
    class: components.estimators:AngularErrorMonitor
    period: 25 ms
    parameters: {active_phases: [steer]}

services:
  ekf:
    class: components.estimators:TipEKF
    period: 25 ms
    parameters:
      sensor: 5dof
      # robot-side parameters from the calibration bench (docs/calibration-bench.md); the
      # deadband is the quasi-static plateau the piece-wise rotations go through (the header)
      radius_mm: {calibrated: ../calibration/needle-radius.json}
      deadband: static
      deadband_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      initial_hysteresis: measured
      initial_hysteresis_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      roll_offset_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      measurement_std_mm: {calibrated: ../calibration/tracker-noise.json, key: measurement_std_mm_5dof}
      measurement_std_deg: {calibrated: ../calibration/tracker-noise.json, key: measurement_std_deg_5dof}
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
      deadband_deg: {calibrated: ../calibration/torsion-stick-slip.json}
      initial_twist_deg: {calibrated: ../calibration/torsion-stick-slip.json}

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
  - needle.tip2em -> tissue.needle_tip2tissue: {delay: 1 ms}
  - tissue.effective_insertion_mm -> needle.insertion_mm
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
  - tissue.tip2em -> ekf_error.true_tip2em
  - ekf.estimated_tip2em -> ekf_error.estimated_tip2em

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: steer, until: stop.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
# a checkpoint per breath hold (the plan hold, then each steer window) besides the phases':
# `twin fork RUN.mcap --at gate.steer#2` (the third hold) starts from one without running on
checkpoints: {events: [gate.plan, gate.steer]}
