"""A DC motor speed loop built on the twin framework alone: a second twin, not a needle.

The motor is an FMU (``../fmus/dcmotor``, built from the same C scaffold as the needle twin's
FMUs); a speed reference, a load, an incremental encoder and a monitor are Python components
stepped by the master; the speed controller is a service behind the bus. Nothing here imports
the needle system (``components``).
"""
