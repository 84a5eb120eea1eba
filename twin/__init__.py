"""needle-twin framework: time, ports, components, FMU wrapper, master, bus, recorder, runner.

This package knows nothing about needles; the needle system lives in ``components``.
"""

__version__ = "0.1.0"
