"""The error budget's variants: which sources each experiment holds, and that every source-off
variant is a campaign the scenario accepts (no run: the campaigns are only loaded)."""

import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import error_budget as b  # noqa: E402
import validate_against_seed as v  # noqa: E402

from components.truth.setting import off_overrides  # noqa: E402
from twin.campaigns.campaign import load_campaign  # noqa: E402


def experiment(name):
    return next(e for e in v.EXPERIMENTS if e.name == name)


def test_the_lung_experiments_hold_their_sources():
    invivo = b.experiment_sources((ROOT / experiment("invivo-5dof-piecewise").scenario).read_text())
    exvivo = b.experiment_sources((ROOT / experiment("exvivo-6dof-planner").scenario).read_text())
    assert {"torsion", "needle", "tracker_field", "ct_shift", "launch"} <= set(exvivo)
    assert {"cardiac", "scope", "ct_volume"} <= set(invivo)
    assert not {"cardiac", "scope", "ct_volume"} & set(exvivo)  # in vivo only


@pytest.mark.parametrize("name", ["invivo-5dof-piecewise", "exvivo-6dof-planner"])
def test_every_source_off_variant_is_a_campaign_the_scenario_accepts(name, tmp_path):
    e = experiment(name)
    text = (ROOT / e.scenario).read_text()
    needle = b.needle_of(text)
    for key in b.experiment_sources(text):
        overrides = off_overrides(key, needle, 75.0)
        label = v.Experiment(**{**e.__dict__, "name": f"{name}--{key}_off"})
        campaign = load_campaign(v.campaign_file(tmp_path, label, 2, overrides))
        for dotted, value in overrides.items():
            comp, _, param = dotted.partition(".")
            assert campaign.fixed[comp][param] == pytest.approx(value), dotted


def test_seeds_are_one_count_or_one_per_experiment():
    names = ["a", "b"]
    assert b.seeds_per_experiment("4", names) == {"a": 4, "b": 4}
    assert b.seeds_per_experiment("a=5", names) == {"a": 5, "b": 10}
    for bad in ("0", "x", "c=3", "a=0"):
        with pytest.raises(ValueError, match="--seeds"):
            b.seeds_per_experiment(bad, names)


def test_a_source_costs_the_mean_of_completed_runs_only():
    rows = [
        {"status": "completed", v.ERROR_METRIC: 1.0},
        {"status": "completed", v.ERROR_METRIC: 2.0},
        {"status": "aborted", "reason": "planner: no path", v.ERROR_METRIC: 63.0},
        {"status": "completed", v.ERROR_METRIC: float("nan")},
    ]
    assert b._mean(rows, v.ERROR_METRIC) == pytest.approx(1.5)
    assert math.isnan(b._mean(rows[2:3], v.ERROR_METRIC))
