"""Generate the C of the needle model's RK4 step and output functions for the needle FMU.

Writes ``fmus/needle/sources/needle_model.c`` and ``needle_model.h`` from
:func:`components.needle.model.step_functions`: ``needle_<kind>_step`` and
``needle_<kind>_outputs`` for every kind in ``KINDS`` (unicycle, bicycle, kinked, flexure). The
output is
committed; ``tests/unit/test_needle_model.py`` fails when it is stale. Run after any change to
``components/needle/model.py``::

    python tools/gen_needle_c.py
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import casadi as ca

from components.needle.model import KINDS, step_functions

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT_DIR = ROOT / "fmus" / "needle" / "sources"
BASENAME = "needle_model"


def generate(out_dir: Path = DEFAULT_OUT_DIR) -> list[Path]:
    """Write ``needle_model.c`` and ``needle_model.h`` into ``out_dir``; return their paths.

    The output depends only on the model and the CasADi version (no dates, no paths).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(
        f"{BASENAME}.c", {"with_header": True, "casadi_real": "double", "casadi_int": "long long"}
    )
    for kind in KINDS:
        functions = step_functions(kind)
        gen.add(functions.step)
        gen.add(functions.outputs)
    # CodeGenerator writes into the working directory: generate in a private one, then move.
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)
        try:
            gen.generate()
        finally:
            os.chdir(cwd)
        paths = []
        for suffix in (".c", ".h"):
            target = out_dir / f"{BASENAME}{suffix}"
            os.replace(Path(tmp) / f"{BASENAME}{suffix}", target)
            paths.append(target)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=DEFAULT_OUT_DIR)
    args = parser.parse_args(argv)
    for path in generate(args.out_dir):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
