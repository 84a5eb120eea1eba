"""The co-simulation framework of needle-twin, by concern, in layers (each subpackage imports
only from those below it; ``tests/unit/test_layers.py`` checks it):

- :mod:`twin.cli`: the ``twin`` command (plug-in verbs through ``twin.verbs`` entry points);
- :mod:`twin.campaigns` and :mod:`twin.replay`: campaigns; recorded sessions (bus replay,
  counterfactuals, reports);
- :mod:`twin.runner`: a scenario in, a recording and a result out;
- :mod:`twin.master`: the multi-rate scheduler;
- :mod:`twin.scenario`: scenario files and their validation;
- :mod:`twin.hardware`: sources, real time, device emulators;
- :mod:`twin.recording`: MCAP, Foxglove views, ROS import;
- :mod:`twin.bus` and :mod:`twin.fmu`: the zenoh bus and services; FMUs;
- :mod:`twin.core`: time, errors, ports, components, messages.

This package knows nothing about needles; the needle system lives in ``components``.
"""

__version__ = "0.1.0"
