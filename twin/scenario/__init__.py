"""Scenario files: YAML in, a validated scenario out or one error listing every problem
(:mod:`.load`), the scenario as data (:mod:`.model`), its connection graph (:mod:`.graph`), the
checks that need the real FMUs (:mod:`.preflight`), when a run stores checkpoints
(:mod:`.checkpoints`), which component and class a swap names (:mod:`.swaps`), the FMU plant
written out as SSP (:mod:`.ssp`).
"""
