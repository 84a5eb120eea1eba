# Seed Fig 3.6 (section 3.1.4): targeting error of the 3DOF EKF under continuous sliding-mode
# control vs injected unmodeled torsional lag. N = 40 simulated steers per lag level, every steer
# to the same point with the same controller (scenarios/gelatin-3dof-ekf-lag.yaml: fixed target,
# static-deadband truth torsion, EKF with no deadband model, 3DOF 0.5 mm noise of section 3.7.1).
# The lag is the truth deadband's full width 2C (deg): 0 (rigid, what the EKF assumes), then 30
# (the seed's solid-shaft needle, section 2.3.2) up to 150 (Fig 3.4's deadband at the final
# insertion; 80-150 deg over the steer). The seeds change only the tracker noise.
# 6 levels x 40 seeds = 240 runs. Run it with
#   twin sweep campaigns/fig-3-6.yaml --out runs/fig-3-6 --jobs 2
# and the baseline campaigns/fig-3-6-6dof-baseline.yaml; plot with tools/plot_fig_3_6.py.
name: fig-3-6
description: 3DOF EKF + SMC targeting error vs unmodeled torsional lag (truth deadband 2C), N=40 per level
scenario: ../scenarios/gelatin-3dof-ekf-lag.yaml
seeds: {start: 1, count: 40}
services: inprocess
record: false
fixed:
  torsion.model: deadband
  target.mode: point
  target.point_mm: [6.0, 3.0, 65.0]
grid:
  torsion.deadband_deg: [0.0, 30.0, 60.0, 90.0, 120.0, 150.0]
