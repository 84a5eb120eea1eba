# The 6DOF reference of Fig 3.6: the same steer under the same continuous sliding-mode controller
# with a 6DOF EM tracker (0.1 mm / 0.2 deg, scenarios/gelatin-6dof-smc.yaml) fed straight to the
# controller, torsionally rigid needle, to the SAME fixed target as campaigns/fig-3-6.yaml, over
# the same 40 seeds. The 3DOF EKF at zero lag should match this within its spread.
#   twin sweep campaigns/fig-3-6-6dof-baseline.yaml --out runs/fig-3-6-6dof --jobs 2
name: fig-3-6-6dof-baseline
description: 6DOF SMC baseline for Fig 3.6, fixed target, N=40
scenario: ../scenarios/gelatin-6dof-smc.yaml
seeds: {start: 1, count: 40}
services: inprocess
record: false
fixed:
  target.mode: point
  target.point_mm: [6.0, 3.0, 65.0]
