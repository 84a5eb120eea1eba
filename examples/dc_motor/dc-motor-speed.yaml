# A second twin on the same framework: a DC motor's speed loop, not a needle.
# Run from the repository root:  python examples/dc_motor/demo.py
#                           or:  PYTHONPATH=examples/dc_motor twin run examples/dc_motor/dc-motor-speed.yaml
name: dc-motor-speed
description: >
  A 24 V DC motor (FMU) steps to 200 rad/s under a PI speed controller (a service on the bus)
  that sees only an incremental encoder; once the speed has settled, a load torque is applied.
duration: 0.4 s
seed: 1

components:
  motor:
    fmu: fmus/build/dcmotor.fmu
    period: 1 ms
  reference:
    class: dcmotor.plant:SpeedReference
    period: 1 ms
    parameters: {speed_rad_per_s: 200.0, start_s: 0.01}
  load:
    class: dcmotor.plant:LoadTorque
    period: 1 ms
    parameters: {torque_nm: 0.03, active_phases: [loaded]}
  encoder:
    class: dcmotor.plant:Encoder
    period: 1 ms
    parameters: {counts_per_rev: 4096, jitter_probability: 0.1}
  monitor:
    class: dcmotor.monitor:SpeedMonitor
    period: 1 ms
    parameters: {band_pct: 2.0, hold_s: 0.05}

services:
  controller:
    class: dcmotor.controllers:PiController
    period: 1 ms
    parameters: {kp: 0.1, ki: 20.0, voltage_limit_v: 24.0}

connections:
  - motor.shaft -> encoder.shaft
  - encoder.speed -> controller.speed
  - reference.setpoint -> controller.setpoint
  - controller.command -> motor.command: {delay: 1 ms}
  - load.load -> motor.load
  - reference.setpoint -> monitor.setpoint
  - motor.shaft -> monitor.shaft

phases:
  - {name: spin_up, until: monitor.settled}
  - {name: loaded}

record: {path: "runs/{name}-{seed}.mcap"}
