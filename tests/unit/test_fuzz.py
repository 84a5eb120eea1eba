"""A seeded, time-bounded slice of tools/fuzz.py: malformed scenarios, campaigns, recordings and
bags through every verb, with no traceback and no hang (the full counts: bench/README.md)."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
VERBS = {
    ("scenario", "validate"),
    ("scenario", "run"),
    ("campaign", "sweep"),
    ("recording", "info"),
    ("recording", "replay"),
    ("recording", "swap"),
    ("recording", "resimulate"),
    ("recording", "report"),
    ("recording", "calibrate"),
    ("bag", "import"),
    ("bag", "info"),
}


def _fuzz_tool():
    """tools/fuzz.py, importable by name (its worker processes import it again)."""
    tools = str(ROOT / "tools")
    if tools not in sys.path:
        sys.path.insert(0, tools)
    return importlib.import_module("fuzz")


def test_a_seeded_fuzz_slice_through_every_verb_has_no_traceback_and_no_hang(built_fmus, tmp_path):
    fuzz = _fuzz_tool()
    summary = fuzz.fuzz(
        tmp_path,
        seed=15,
        counts={"scenario": 60, "campaign": 3, "recording": 2, "bag": 3},
        budget_s=60.0,  # a safety net: the kinds are interleaved, every verb runs in round 0
        timeout_s=60.0,
    )
    failures = [
        f"{'hang' if o.hang else 'traceback'} {o.case.ident} {' '.join(o.case.argv)}\n"
        f"{o.output[-1500:]}"
        for o in summary.tracebacks + summary.hangs
    ]
    assert not failures, "\n".join(failures)
    verbs = {(o.case.kind, o.case.verb) for o in summary.outcomes}
    assert verbs == VERBS, summary.table()
    # the malformed inputs are refused (exit 1), and some still make a valid run
    codes = {(o.case.kind, o.case.verb, o.rc) for o in summary.outcomes}
    assert ("scenario", "validate", 1) in codes and ("scenario", "validate", 0) in codes
    assert ("recording", "info", 0) in codes and ("recording", "swap", 1) in codes
    assert summary.inputs["scenario"] >= 20, summary.table()
