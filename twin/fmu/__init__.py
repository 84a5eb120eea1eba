"""FMUs: building ours from C sources, atomically (:mod:`.build`), and any FMI 2.0
co-simulation FMU as a component through fmpy (:mod:`.wrapper`).
"""
