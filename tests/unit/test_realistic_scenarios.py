"""The realistic scenarios share one truth setting: they are generated from it, and validate."""

import sys
from pathlib import Path

import pytest

from twin.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import gen_realistic_scenarios  # noqa: E402

SCENARIOS = sorted(
    [
        *(ROOT / "scenarios").glob("realistic-*.yaml"),
        *(ROOT / "scenarios").glob("calibration/realistic-*.yaml"),
    ]
)


def test_the_realistic_scenarios_are_what_the_setting_generates(tmp_path):
    generated = gen_realistic_scenarios.generate(tmp_path)
    relative = [p.relative_to(tmp_path) for p in generated]
    assert relative == [p.relative_to(ROOT / "scenarios") for p in SCENARIOS]
    for name in relative:
        assert (tmp_path / name).read_text() == (ROOT / "scenarios" / name).read_text(), (
            f"scenarios/{name} is stale: run python tools/gen_realistic_scenarios.py"
        )


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_each_realistic_scenario_validates_with_no_truth_in_a_decision(path):
    assert load_scenario(path).oracle_connections == ()
