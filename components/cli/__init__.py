"""The needle system's verbs of the ``twin`` command (calibrate, dataset, train, evaluate),
registered through the ``twin.verbs`` entry points in ``pyproject.toml``.
"""
