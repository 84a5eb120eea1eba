# In vivo breath-hold steering (seed section 2.3.5): a ventilated lung, the breath-hold gate and
# the needle embedded in breathing tissue, with the 5DOF EKF + piece-wise SMC of
# gelatin-5dof-ekf-piecewise (see its header for the deadband calibration).
#
# - lung: volume-controlled ventilator FMU (defaults: 750 mL, 15 bpm, PEEP 10, leak after 10 s).
#   Its `seed` parameter (breath-to-breath volume variation) is tied to nothing: fixed at 7, so
#   every run seed breathes the same breaths; the run seed varies the tracker noise only.
# - gate: BreathHoldGate (gating on). It requests a hold, opens steer_enable for one 10 mm
#   segment (the piece-wise controller does "reorient, insert" in each window), pauses 1 s,
#   releases, waits 2 breathing cycles. `--set gate.gating=false` steers through the breathing.
# - tissue: TissueCoupling. The needle FMU integrates in the tissue frame (= CT frame = EM frame
#   at the CT volume, 750 mL, the hold plateau); it is driven by the insertion relative to the
#   tissue; the tracker and the monitor read the tip in EM (tissue.tip2em), and the target is a
#   tissue-fixed point (its true position tissue.target2em, following the breathing).
# - registered: RegisteredTarget (components.registration.stage). One simulated registration at
#   initialize (ctx.rng: 4 live chest-wall fiducials, probe cloud in the airway tree, trimmed ICP,
#   as RegistrationStage; the CT target is a random airway leaf, placed by the true ct2em at
#   [5, -4, 60] mm in EM) gives a fixed rigid error E = ct2em_est @ inv(ct2em_true). The
#   controller aims at E @ tissue.target2em every step (it follows the breathing and carries the
#   registration error); the TwoFrameTargetingMonitor scores the true tip against it (tracker
#   frame, targeting_error_mm = targeting_error_tracker_mm) and against tissue.target2em (CT
#   frame, targeting_error_ct_mm). No lung motion since the scan (lung_motion: false): the tissue
#   coupling models the lung during the procedure, and ICP registering to airways moved by
#   ProbeSetup's motion would put that motion (mean 9.7 mm at the target) into the rigid E.
# - target: fixed in tissue at [5, -4, 60] mm (tissue frame), a trajectory of about 60 mm
#   (inside the 40-75 mm of the seed's trials: 43, 48, 74 mm); other depths with
#   `--set tissue.target_tissue_mm=[x,y,z]` (and registered.target_em_mm to place the registration's
#   CT target there too). The tissue's own frames coincide at the CT volume (tissue2ct, ct2em
#   identity); the registration error enters through the registered target only.
#
# Work in progress (issue 5). Seeds 1-10, registration in the loop: tracker frame gated mean
# 2.18 mm, worst 2.22 mm (2.18 / 2.21 mm before registration; the issue asks for under 2 mm;
# 2.57 mm before the EKF's free_process_std_mm); CT frame mean 2.23 mm, worst 2.45 mm; FRE mean
# 3.84 mm (2.13-5.21), TRE at the target after ICP mean 0.39 mm, worst 1.08 mm. Ungated (before
# registration, tracker frame) 1.60 mm.
# Between holds the tip rides the tissue (up to 4.1 mm); without the free-motion noise the EKF
# lagged it (0.9 mm at the hold start, covariance tight) and the first insertion of the hold
# folded that residual into the roll (40-47 deg roll error). The stick-slip twist is ~0 at every
# hold boundary (the insertion has released it); what remains is the twist left after each
# reorientation (~7 deg) released by the next insertion, which the EKF's deadband does not model.
name: invivo-lung-breathhold
description: In vivo breathing lung, breath-hold gating, tissue coupling, 5DOF EKF + piece-wise SMC
duration: 200 s
seed: 1

components:
  lung:
    fmu: ../fmus/build/lung.fmu
    period: 4 ms
    parameters: {seed: 7}
  gate:
    class: components.lung.gating:BreathHoldGate
    period: 4 ms
    parameters: {gating: true, active_phases: [steer]}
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
  registered:
    class: components.registration.stage:RegisteredTarget
    period: 4 ms
    parameters: {target_mode: leaf, target_em_mm: [5.0, -4.0, 60.0], noise: live}
  monitor:
    class: components.registration.targeting:TwoFrameTargetingMonitor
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
      sensor: 5dof
      radius_mm: 100
      deadband: asymmetric
      left_deg: 38.3
      right_deg: 17.2
      initial_hysteresis: right_edge
      roll_offset_deg: 57.29577951308232
      # between steer windows the tip rides the breathing tissue, which the EKF's process model
      # does not describe: per-step noise of the size of that motion (rms 0.07 mm, peak 0.43 mm
      # per 25 ms at the tip), so the estimate follows the tracker and starts each hold on it
      free_process_std_mm: 0.1
  controller:
    class: components.controllers:PiecewiseSlidingModeController
    period: 25 ms
    parameters:
      segment_length_mm: 10
      insertion_speed_mm_per_s: 5.0
      rotation_speed_rad_per_s: 6.283185307179586
      deadband_model: static
      deadband_deg: 108
      initial_twist_deg: -32

connections:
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
  # registration: the controller aims at the registered target (E @ tissue.target2em)
  - tissue.target2em -> registered.target_true
  - registered.target_registered -> controller.target
  - registered.target_registered -> monitor.target_registered
  - registered.target_true -> monitor.target_true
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
  - {name: steer, until: monitor.steer_finished}

record: {path: "runs/{name}-{seed}.mcap"}
