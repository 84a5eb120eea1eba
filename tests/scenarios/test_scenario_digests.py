"""The messages every shipped scenario records are those of the committed digests.

``tests/data/scenario_digests.json`` holds, per scenario, a digest of every recorded message
(topic, log time, payload with floats rounded) over the first seconds of the run, past homing
into the steer. A change that alters a scenario's behaviour on purpose regenerates the file in
the same commit (``python tools/scenario_digests.py --write``) and says why; any other
difference is a regression. See ``tools/scenario_digests.py``.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location(
        "scenario_digests", ROOT / "tools" / "scenario_digests.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_shipped_scenario_records_the_committed_digests(tmp_path):
    tool = _tool()
    expected = json.loads(tool.DIGESTS.read_text())
    paths = tool.scenario_paths()
    assert {p.stem for p in paths} == set(expected), "regenerate: tools/scenario_digests.py --write"
    found = tool.compute(paths, tmp_path)
    for name, digest in found.items():
        assert any(p.endswith(" steer") for p in digest["phases"]), f"{name} never steered"
    problems = tool.differences(expected, found)
    assert not problems, "\n".join(problems)


def test_digest_rounds_away_an_ulp_and_names_the_first_differing_window():
    tool = _tool()
    a = [("x/y", 0, '{"v":1.0}'), ("x/y", 1_500_000_000, '{"v":2.0}')]
    assert tool.round_floats(0.1 + 0.2, 9) == tool.round_floats(0.3, 9)
    assert tool.round_floats(1e-17, 9) == tool.round_floats(-3e-18, 9) == 0.0
    base = {"s": {"sim_time_s": 3.0, "digits": 9, "phases": [], "channels": None}}
    want = {"s": {**base["s"], "channels": tool.digest_messages(a)}}
    b = [a[0], ("x/y", 1_500_000_000, '{"v":2.5}')]
    got = {"s": {**base["s"], "channels": tool.digest_messages(b)}}
    assert tool.differences(want, want) == []
    (line,) = tool.differences(want, got)
    assert "'x/y' first differs in [1.000 s, 2.000 s)" in line
