# A steer in a 10 % gelatin phantom (seed section 3.8.1): 6DOF EM feedback at 40 Hz, continuous
# sliding-mode control (lambda1 5 mm/s, lambda2 2*pi rad/s), target drawn by the seed from the
# reachable workspace (insertion 40-75 mm inside the 200 mm bounding-radius cone). The robot
# transmission homes first; its needle carriage then follows the host's 250 Hz setpoints and
# drives the torsion and needle FMUs.
#
# Hardware in the loop: the tracker is the NDI Aurora (source: hardware), through the real driver
# (sksurgerynditracker); `emulate: true` starts the Aurora emulator in its own process, on a
# pseudo-terminal, measuring the simulated needle with the simulated tracker's error model. For
# the real device drop `emulate` and give `settings: {serial_port: /dev/ttyUSB0}`. A hardware
# source runs in real time; the tracker's deadlines are hard.
name: gelatin-6dof-smc-hil
description: Gelatin phantom, 6DOF Aurora as hardware (emulated in its own process), continuous SMC, real time
duration: 30 s
seed: 1

components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    parameters: {mode: reachable_cone, insertion_mm: [40, 75], bounding_radius_mm: 200}
  setpoint:
    class: components.needle.setpoint:SetpointGenerator
    period: 4 ms
    parameters: {active_phases: [steer]}
  transmission:
    fmu: ../fmus/build/transmission.fmu
    period: 4 ms
    # the needle carriage powers up at its home sensor; its roll finds the mark during homing
    parameters: {start_offset_needle_insertion: 0.0}
  torsion:
    fmu: ../fmus/build/torsion.fmu
    period: 4 ms
    parameters: {model: rigid}
  needle:
    fmu: ../fmus/build/needle.fmu
    period: 4 ms
    parameters: {model: unicycle, radius_mm: 100}
  tracker:
    class: components.tracking:AuroraTracker
    source: hardware
    hardware: {emulate: true}
    period: 25 ms
    parameters: {sensor: 6dof, noise_std_mm: 0.1, noise_std_deg: 0.2}
  stop:
    # the steer ends on what the system knows: the tip it estimates passing its target's plane
    class: components.needle.stop:StopRule
    period: 4 ms
  monitor:
    class: components.needle.monitor:SteerMonitor
    period: 4 ms

services:
  controller:
    class: components.controllers:SlidingModeController
    period: 25 ms
    parameters: {insertion_speed_mm_per_s: 5.0, rotation_speed_rad_per_s: 6.283185307179586}

connections:
  - target.target -> controller.target
  - tracker.measured_tip2em -> controller.tip2em
  - controller.command -> setpoint.command: {delay: 1 ms}
  - setpoint.insertion_mm -> transmission.needle_insertion_setpoint_mm
  - setpoint.base_roll_rad -> transmission.needle_roll_setpoint_rad
  - setpoint.heartbeat -> transmission.host_heartbeat
  - transmission.needle_insertion_mm -> needle.insertion_mm
  - transmission.needle_roll_rad -> torsion.base_roll_rad
  - torsion.tip_roll_rad -> needle.roll_rad
  - needle.tip2em -> tracker.true_tip2em
  - needle.tip2em -> monitor.tip2em
  - target.target -> monitor.target
  - transmission.needle_insertion_mm -> monitor.insertion_mm
  - tracker.measured_tip2em -> stop.tip2em
  - target.target -> stop.target
  - setpoint.insertion_mm -> stop.insertion_mm
  - stop.stop -> monitor.stop

phases:
  - {name: homing, until: "transmission.homed >= 1"}
  - {name: steer, until: stop.steer_finished}

realtime: {factor: 1.0, policy: hard_limit, max_misses: 0, hard: [tracker], priority: 10}

record: {path: "runs/{name}-{seed}.mcap"}
