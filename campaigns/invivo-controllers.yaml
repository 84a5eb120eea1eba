# The in vivo breath-hold steer under four controllers, ten seeds each (40 runs). The homing, the
# registration and the planning in the first (plan) hold do not depend on the controller: every
# controller is gated off by the breath-hold gate until the first steer window opens
# (gate.steer#1, about 13.3 s). So each seed's prefix runs once and the four runs fork from it;
# the table is the one of the same campaign run whole (`--no-fork`), wall-time columns aside:
#   twin sweep campaigns/invivo-controllers.yaml --out runs/invivo-controllers --jobs 2
#   twin sweep campaigns/invivo-controllers.yaml --out runs/invivo-controllers-whole --jobs 2 \
#       --no-fork
#   python tools/compare_campaign_tables.py runs/invivo-controllers/results.csv \
#       runs/invivo-controllers-whole/results.csv --ignore-wall-clock-metrics
name: invivo-controllers
description: In vivo breath-hold steer, four controllers x 10 seeds, forked after the plan hold
scenario: ../scenarios/invivo-lung-breathhold.yaml
seeds: {start: 1, count: 10}
services: inprocess
record: false
swap:
  controller:
    - PiecewiseSlidingModeController
    - {class: PiecewiseSlidingModeController, parameters: {max_corrections: 0}}
    - SlidingModeController
    - MPCController
fork: {at: "gate.steer#1"}
