"""The validation tool's statistics: the bootstrap prediction interval, the summary of a
campaign's rows and the JSON object other tools read."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import validate_against_seed as v  # noqa: E402


def test_the_interval_of_one_run_is_the_spread_of_the_runs():
    values = np.arange(1.0, 101.0)
    lo, hi = v.bootstrap_interval(values, 1)
    assert lo == pytest.approx(np.percentile(values, 2.5), abs=1.5)
    assert hi == pytest.approx(np.percentile(values, 97.5), abs=1.5)


def test_the_interval_of_a_mean_narrows_as_one_over_root_n():
    values = np.random.default_rng(0).normal(2.0, 1.0, 400)
    widths = {n: np.diff(v.bootstrap_interval(values, n))[0] for n in (1, 4, 16)}
    assert widths[4] == pytest.approx(widths[1] / 2.0, rel=0.1)
    assert widths[16] == pytest.approx(widths[1] / 4.0, rel=0.1)
    lo, hi = v.bootstrap_interval(values, 16)
    assert lo < 2.0 < hi


def row(seed, error, status="completed", angle=None):
    return {
        "seed": seed,
        "status": status,
        v.ERROR_METRIC: error,
        v.ANGLE_METRIC: angle,
    }


def test_a_summary_leaves_out_failed_runs_and_says_whether_the_figure_is_inside():
    experiment = v.Experiment("x", "s.yaml", 2.0, 3, 4, "a section", 10.0)
    rows = [row(1, 1.0, angle=8.0), row(2, 3.0, angle=12.0), row(3, 50.0, "aborted"), row(4, 2.0)]
    entry = v.summarize(experiment, rows)
    assert (entry["runs"], entry["failed"]) == (3, 1)
    assert entry["twin_mean"] == pytest.approx(2.0)
    lo, hi = entry["interval"]
    assert lo <= 2.0 <= hi and entry["inside"] is True
    assert entry["twin_angle_deg"] == pytest.approx(10.0)
    outside = v.summarize(v.Experiment("y", "s.yaml", 9.0, 3, 4, "b"), rows)
    assert outside["inside"] is False
    bound = v.summarize(v.Experiment("z", "s.yaml", 9.0, 3, 4, "c", validated=False), rows)
    assert bound["inside"] is None and bound["interval"] is not None  # a bound, not a mean


def test_the_json_object_has_the_keys_other_tools_rely_on():
    experiment = v.Experiment("x", "s.yaml", 2.0, 3, 4, "a section")
    entry = v.summarize(experiment, [row(1, 1.0), row(2, 3.0)])
    out = json.loads(json.dumps(v.payload([entry], v.central_finding({}))))
    assert set(out) == {"experiments", "central_finding"}
    first = out["experiments"][0]
    assert {"name", "seed_figure", "twin_mean", "interval", "inside", "n"} <= set(first)
    assert {"continuous_smc_mm", "piecewise_smc_mm"} <= set(out["central_finding"])
    assert math.isfinite(first["twin_mean"])


def test_partial_counts_the_finished_runs_of_this_campaign_only(tmp_path):
    from twin.campaigns.campaign import campaign_hash, expand, load_campaign

    experiment = v.Experiment("g", "scenarios/gelatin-6dof-smc.yaml", 1.0, 1, 3, "a scenario")
    campaign = load_campaign(v.campaign_file(tmp_path, experiment, 3, {}))
    specs = expand(campaign)
    digest = campaign_hash(campaign, specs)
    sweep = tmp_path / "g" / "sweep"
    sweep.mkdir()
    lines = [
        {
            "campaign_hash": digest,
            "run_key": s.key,
            "seed": s.seed,
            "error": None,
            "result": {
                "status": "completed",
                "metrics": {"scorer.measured_error_mm": 0.5 * s.seed},
            },
        }
        for s in specs[:2]
    ]
    lines.append({**lines[0], "campaign_hash": "another", "run_key": specs[2].key})
    text = "\n".join(json.dumps(line) for line in lines) + "\n{torn"
    (sweep / "progress.jsonl").write_text(text)
    rows = v.finished_rows(tmp_path, experiment, 3)
    assert [r["seed"] for r in rows] == [1, 2]  # the third is another campaign's, the last torn
    assert [r[v.ERROR_METRIC] for r in rows] == [0.5, 1.0]
    assert v.finished_rows(tmp_path, experiment, 2) == []  # 2 seeds: another campaign
    assert "count: 3" in (tmp_path / "g" / "campaign.yaml").read_text()  # left as it was


def test_the_diagnostics_are_means_of_the_completed_runs_and_count_why_others_failed():
    rows = [
        {"status": "completed", "targeting_error_mm": 1.0, "metrics.monitor.stop_depth_mm": -0.2},
        {"status": "completed", "targeting_error_mm": 3.0, "metrics.monitor.stop_depth_mm": 0.4},
        {
            "status": "aborted",
            "reason": "planner: no plan from the launch pose",
            "targeting_error_mm": 50.0,
        },
    ]
    d = v.diagnostics(rows)
    assert d["true_tip_mm"] == pytest.approx(2.0)
    assert d["stop_depth_mm"] == pytest.approx(0.1)
    assert d["ct_frame_mm"] is None  # no CT frame in gelatin
    assert d["failed_reasons"] == {"planner": 1}


def test_the_central_finding_leaves_out_aborted_runs():
    rows = {
        "gelatin-5dof-continuous": [row(1, 3.0), row(2, 78.0, "aborted")],
        "gelatin-5dof-piecewise": [row(1, 2.0), row(2, 50.0, "aborted"), row(3, 1.0)],
    }
    finding = v.central_finding(rows)
    assert finding["continuous_smc_mm"] == pytest.approx(3.0)
    assert finding["piecewise_smc_mm"] == pytest.approx(1.5)
    assert finding["ratio"] == pytest.approx(2.0)
    assert finding["learned_5dof_mm"] is None


def test_the_prediction_interval_covers_about_95_percent_of_new_means():
    # A seeded synthetic population: the twin's N runs and the n real trials are both drawn
    # from it; the interval from the N runs must hold the mean of the n trials about 95 % of
    # the time (measured over 1,500 repeats a case: 0.935-0.942; the one-level bootstrap, n
    # drawn from the N runs as if they were the population, gave 0.81-0.85).
    rng = np.random.default_rng(14)
    hits = total = 0
    for twin_runs, trials in [(9, 3), (16, 14), (16, 3), (20, 10)]:
        for r in range(250):
            population = rng.normal(1.0, 0.5, twin_runs + trials)
            lo, hi = v.bootstrap_interval(population[:twin_runs], trials, draws=1000, seed=r)
            hits += lo <= population[twin_runs:].mean() <= hi
            total += 1
    assert 0.915 <= hits / total <= 0.975


def test_fewer_runs_than_trials_warn(capsys):
    experiment = v.Experiment("few", "s.yaml", 2.0, 10, 4, "a section")
    v.summarize(experiment, [row(1, 1.0), row(2, 3.0), row(3, 2.0)])
    assert "few: 3 completed runs, fewer than the 10 trials" in capsys.readouterr().err
