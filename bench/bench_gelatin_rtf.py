"""gelatin-6dof-smc's real-time factor in the default mode (services called directly), MCAP
recorded and not: as ``twin run`` reports it (startup included) and of the master loop alone,
best of ``--repeat``. The gelatin rows of ``run_all.py --only rtf`` without the other scenarios:
``.venv/bin/python bench/bench_gelatin_rtf.py --repeat 3``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

BENCH = Path(__file__).resolve().parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

from run_all import GELATIN, _loop_rtf  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    args = parser.parse_args(argv)
    best: dict[bool, tuple[float, float]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-rtf-") as tmp:
        for _ in range(args.repeat):
            for record in (True, False):  # interleaved: drift hits both alike
                rtf, loop = _loop_rtf(GELATIN, "inprocess", record, Path(tmp))
                old = best.get(record, (0.0, 0.0))
                best[record] = (max(old[0], rtf), max(old[1], loop))
    print(f"gelatin-6dof-smc, services called directly, best of {args.repeat}")
    print(f"  {'':<14}{'RTF':>8}{'loop RTF':>10}")
    for record, (rtf, loop) in best.items():
        label = "recorded" if record else "not recorded"
        print(f"  {label:<14}{rtf:>8.1f}{loop:>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
