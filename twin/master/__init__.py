"""The master: the multi-rate scheduler that steps components at exact instants and ticks services
in lock-step (:mod:`.scheduler`), and the services called in its own process without the bus
(:mod:`.direct`), the master's part of a checkpoint (:mod:`.checkpoints`).
"""
