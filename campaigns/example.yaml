# A small Monte Carlo campaign over the gelatin steer: how does the targeting error of continuous
# sliding-mode control grow with the EM tracker's position noise? Three noise levels (grid) times
# two draws of the insertion speed (random, from the campaign seed) times three scenario seeds:
# 18 runs. Run it with
#   twin sweep campaigns/example.yaml --out runs/sweep-example
name: gelatin-noise-example
description: Tracker position noise vs targeting error, continuous SMC in gelatin
scenario: ../scenarios/gelatin-6dof-smc.yaml
seed: 2024                      # campaign seed: the random draws come from it
seeds: {start: 1, count: 3}     # scenario seeds each point runs with (or a list: [1, 7, 9])
services: inprocess
record: true
fixed:
  tracker.noise_std_deg: 0.2
grid:
  tracker.noise_std_mm: [0.0, 0.1, 0.5]
random:
  draws: 2
  parameters:
    controller.insertion_speed_mm_per_s: {uniform: [4.0, 6.0]}
