"""Campaigns over swapped controllers, run as they are and forked from a shared prefix: the same
table (wall-time columns aside)."""

import csv
from pathlib import Path

import pytest

from twin.campaigns.campaign import expand, load_campaign
from twin.campaigns.sweep import run_campaign
from twin.campaigns.table import VOLATILE_COLUMNS
from twin.core.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = f"""
name: smc-speeds
scenario: {ROOT / "scenarios" / "gelatin-6dof-smc.yaml"}
seeds: [3]
services: inprocess
record: false
fixed:
  target.mode: point
  target.point_mm: [2.0, 1.0, 25.0]
swap:
  controller:
    - {{class: SlidingModeController, parameters: {{insertion_speed_mm_per_s: 4.0}}}}
    - {{class: SlidingModeController, parameters: {{insertion_speed_mm_per_s: 6.0}}}}
"""


def rows(table):
    with open(table, newline="") as f:
        return [
            {k: v for k, v in r.items() if k not in VOLATILE_COLUMNS} for r in csv.DictReader(f)
        ]


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campaigns")
    out = {}
    for name, extra in (("plain", ""), ("forked", "fork: {at: steer}\n")):
        path = folder / f"{name}.yaml"
        path.write_text(CAMPAIGN + extra)
        result = run_campaign(load_campaign(path), folder / name, jobs=1)
        assert result.n_failed == 0, [r["error"] for r in result.rows]
        out[name] = result
    return out


def test_a_forked_campaign_gives_the_table_of_the_campaign_run_as_it_is(tables):
    plain, forked = rows(tables["plain"].table), rows(tables["forked"].table)
    assert [r["swap.controller"] for r in forked] == [
        "SlidingModeController(insertion_speed_mm_per_s=4.0)",
        "SlidingModeController(insertion_speed_mm_per_s=6.0)",
    ]
    assert forked == plain
    errors = [float(r["targeting_error_mm"]) for r in forked]
    assert errors[0] != errors[1]  # the swap took effect
    prefix = Path(tables["forked"].out_dir) / "runs" / "prefix-3"
    assert len(list(prefix.glob("*.mcap"))) == 1  # one prefix for the seed


def test_swap_and_fork_keys_are_checked_with_their_lines(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(
        CAMPAIGN.replace("SlidingModeController, parameters", "NoSuchController, parameters", 1)
        + "fork: {at: homing}\ngrid:\n  tracker.noise_std_mm: [0.1, 0.2]\n"
    )
    with pytest.raises(ScenarioError) as info:
        load_campaign(path)
    rendered = [p.render() for p in info.value.problems]
    assert any("swap: controller: --swap ...=NoSuchController: expected" in p for p in rendered)
    assert any("fork.at: 'homing' is the first phase (it starts the run)" in p for p in rendered)
    assert any(
        "with fork:, grid and random may only vary the swapped components' parameters" in p
        and "tracker.noise_std_mm" in p
        for p in rendered
    )


def test_swap_choices_expand_as_the_slowest_axis_with_their_own_keys(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text(CAMPAIGN.replace("seeds: [3]", "seeds: [1, 2]"))
    specs = expand(load_campaign(path))
    assert [(s.seed, s.parameters["swap.controller"][-4:-1]) for s in specs] == [
        (1, "4.0"),
        (2, "4.0"),
        (1, "6.0"),
        (2, "6.0"),
    ]
    assert len({s.key for s in specs}) == 4
