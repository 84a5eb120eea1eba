# The calibration bench (docs/calibration-bench.md): what the real team can record on the bench
# to calibrate the robot-side parameters, and nothing the robot could not record. The helical
# needle (stick_slip torsion truth) in a gelatin phantom, three sensors on its tip (a 6DOF coil,
# a 5DOF coil, a 3DOF sensor), driven by a fixed schedule (ScriptedMotion) after the homing:
#
#   rest          5 s at rest: the trackers' noise; the roll the homing left
#   insert        35 mm straight at 5 mm/s, no rotation: the needle's curvature
#   settle        0.5 s
#   sweep         the base swept +-270 deg at 180 deg/s, insertion held: the quasi-static
#                 deadband plateau and the roll registration
#   insert_sweep  the base swept +-180 deg at 360 deg/s while inserting at 5 mm/s: the loop
#                 continuous control turns through
#
# The fits read the trackers, the commanded insertion and base roll, and the schedule's window:
#   twin run scenarios/calibration/needle-bench.yaml --out runs/
#   twin calibrate runs/needle-bench-1.mcap --fit torsion --out calibration/torsion-stick-slip.json
#   twin calibrate runs/needle-bench-1.mcap --fit needle-radius --out calibration/needle-radius.json
#   twin calibrate runs/needle-bench-1.mcap --fit tracker-noise --out calibration/tracker-noise.json
# Another truth (--set torsion.model=asymmetric, a richer needle) gives that truth's parameters.
name: needle-bench
description: Calibration bench, helical needle in gelatin, 6DOF/5DOF/3DOF tip sensors, scripted motion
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
    parameters: {model: stick_slip}
  needle:
    fmu: ../../fmus/build/needle.fmu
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

connections:
  - bench.command -> setpoint.command: {delay: 1 ms}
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

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: calibrate, until: bench.schedule_done}

record: {path: "runs/{name}-{seed}.mcap"}
