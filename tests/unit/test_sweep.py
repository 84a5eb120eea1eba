"""Campaigns: validation with lines, deterministic expansion, real runs of the gelatin scenario on
worker processes, the results table, resume after an interrupt, and failed runs."""

from __future__ import annotations

import csv
import json
import os
import statistics
from pathlib import Path

import pytest

from twin.campaigns.campaign import CampaignError, campaign_hash, expand, load_campaign
from twin.campaigns.sweep import run_campaign
from twin.campaigns.table import VOLATILE_COLUMNS, summarize
from twin.core.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
GELATIN = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"
TESTS = ROOT / "tests"

TINY = """\
name: tiny
scenario: {scenario}
seeds: [1, 2]
record: true
fixed:
  tracker.noise_std_deg: 0.2
grid:
  tracker.noise_std_mm: [0.0, 0.3]
"""


def write_campaign(folder: Path, text: str, name: str = "campaign.yaml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text.format(scenario=os.path.relpath(GELATIN, folder)), encoding="utf-8")
    return path


def read_table(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def comparable(rows: list[dict[str, str]], out_dir: Path) -> list[dict[str, str]]:
    """Rows without the columns that differ between two executions of the same runs."""
    out = []
    for row in rows:
        kept = {k: v for k, v in row.items() if k not in VOLATILE_COLUMNS}
        kept["mcap"] = str(Path(row["mcap"]).relative_to(out_dir))
        out.append(kept)
    return out


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """The tiny campaign (2 seeds x 2 noise levels), run uninterrupted with 2 workers."""
    folder = tmp_path_factory.mktemp("baseline")
    campaign = load_campaign(write_campaign(folder / "campaigns", TINY))
    result = run_campaign(campaign, folder / "out", jobs=2)
    return campaign, result


def test_table_has_one_row_per_run_in_run_order(baseline):
    campaign, result = baseline
    specs = expand(campaign)
    rows = read_table(result.table)
    assert result.table == result.out_dir / "results.csv"
    assert (result.n_runs, result.n_failed, result.n_executed) == (4, 0, 4)
    assert [r["run_key"] for r in rows] == [s.key for s in specs]
    assert [(r["seed"], r["tracker.noise_std_mm"]) for r in rows] == [
        ("1", "0.0"),
        ("2", "0.0"),
        ("1", "0.3"),
        ("2", "0.3"),
    ]
    columns = list(rows[0])
    assert columns[:3] == ["run_key", "seed", "tracker.noise_std_mm"]
    assert columns[-1] == "error"
    for name in ("status", "reason", "targeting_error_mm", "sim_time_s", "wall_time_s", "mcap"):
        assert name in columns
    for name in ("run_id", "real_time_factor", "steps", "metrics.monitor.targeting_error_mm"):
        assert name in columns
    assert "tracker.noise_std_deg" not in columns  # fixed, not varied
    for row, spec in zip(rows, specs, strict=True):
        assert row["status"] == "completed" and row["error"] == ""
        assert float(row["targeting_error_mm"]) < 1.0
        assert row["targeting_error_mm"] == row["metrics.monitor.targeting_error_mm"]
        assert Path(row["mcap"]).parent == result.out_dir / "runs" / spec.key
        assert Path(row["mcap"]).is_file()
    noisy = [float(r["targeting_error_mm"]) for r in rows[2:]]
    exact = [float(r["targeting_error_mm"]) for r in rows[:2]]
    assert statistics.fmean(noisy) > statistics.fmean(exact)


def test_summary_per_parameter_combination(baseline):
    _, result = baseline
    summary = summarize(result.rows)
    assert [s.point for s in summary] == [
        (("tracker.noise_std_mm", 0.0),),
        (("tracker.noise_std_mm", 0.3),),
    ]
    for s, rows in zip(summary, (result.rows[:2], result.rows[2:]), strict=True):
        errors = [r["targeting_error_mm"] for r in rows]
        assert (s.n, s.n_completed) == (2, 2)
        assert s.mean_mm == pytest.approx(statistics.fmean(errors))
        assert s.std_mm == pytest.approx(statistics.stdev(errors))
        assert s.max_mm == max(errors)
    from_csv = summarize(read_table(result.table))
    assert [s.mean_mm for s in from_csv] == pytest.approx([s.mean_mm for s in summary])


def test_resume_after_interrupt_runs_only_the_missing_runs(baseline, tmp_path):
    campaign, reference = baseline
    out = tmp_path / "out"

    def interrupt_after_first(n_done, n_total, row):
        if row is not None:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(campaign, out, jobs=2, progress=interrupt_after_first)
    lines = (out / "progress.jsonl").read_text(encoding="utf-8").splitlines()
    assert len(lines) == 1
    first = json.loads(lines[0])
    assert not (out / "results.csv").exists()
    first_mcap = Path(first["result"]["mcap"])
    first_mtime = first_mcap.stat().st_mtime_ns

    seen = []
    result = run_campaign(
        campaign, out, jobs=2, progress=lambda n, total, row: seen.append((n, total, row))
    )
    assert (result.n_runs, result.n_executed, result.n_skipped, result.n_failed) == (4, 3, 1, 0)
    assert seen[0] == (1, 4, None)
    executed = {row["run_key"] for _, _, row in seen[1:]}
    assert executed == {s.key for s in expand(campaign)} - {first["run_key"]}
    rows = read_table(result.table)
    resumed = next(r for r in rows if r["run_key"] == first["run_key"])
    assert resumed["run_id"] == first["result"]["run_id"]
    assert first_mcap.stat().st_mtime_ns == first_mtime
    assert len((out / "progress.jsonl").read_text(encoding="utf-8").splitlines()) == 4
    assert comparable(rows, out) == comparable(read_table(reference.table), reference.out_dir)


def test_finished_campaign_resumes_without_running_and_cli_prints_json(baseline, capsys):
    from twin.cli import main

    campaign, result = baseline
    before = result.table.read_text(encoding="utf-8")
    code = main(["sweep", str(campaign.path), "--out", str(result.out_dir), "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0
    assert (out["n_runs"], out["n_failed"], out["n_executed"]) == (4, 0, 0)
    assert out["table"] == str(result.table)
    assert isinstance(out["wall_time_s"], float)
    assert result.table.read_text(encoding="utf-8") == before


def test_a_changed_campaign_is_refused_in_the_same_directory(baseline):
    campaign, result = baseline
    changed = write_campaign(
        campaign.path.parent, TINY.replace("[0.0, 0.3]", "[0.0, 0.4]"), "changed.yaml"
    )
    with pytest.raises(CampaignError) as info:
        run_campaign(load_campaign(changed), result.out_dir, jobs=1)
    assert f"{result.out_dir} holds results of another campaign" in str(info.value)
    assert "--restart" in str(info.value)


def test_expansion_is_deterministic_and_comments_do_not_change_it(tmp_path):
    text = """\
scenario: {scenario}
seed: 11
seeds: {{start: 3, count: 2}}
grid:
  tracker.noise_std_mm: [0.0, 0.1]
random:
  draws: 3
  parameters:
    controller.insertion_speed_mm_per_s: {{uniform: [4.0, 6.0]}}
    tracker.noise_std_deg: {{normal: [0.2, 0.01]}}
    tracker.sensor: {{choice: [5dof, 6dof]}}
"""
    a = load_campaign(write_campaign(tmp_path / "a", text))
    b = load_campaign(write_campaign(tmp_path / "b", "# same campaign, other layout\n" + text))
    other = load_campaign(write_campaign(tmp_path / "c", text.replace("seed: 11", "seed: 12")))
    specs = expand(a)
    assert len(specs) == 2 * 3 * 2
    assert specs == expand(b) == expand(load_campaign(a.path))
    assert campaign_hash(a) == campaign_hash(b) != campaign_hash(other)
    assert [s.seed for s in specs[:4]] == [3, 4, 3, 4]
    assert len({s.key for s in specs}) == len(specs)
    speeds = [s.parameters["controller.insertion_speed_mm_per_s"] for s in specs]
    assert all(4.0 <= v <= 6.0 for v in speeds)
    assert len(set(speeds)) == 3  # one value per draw, shared by every grid point and seed
    assert {s.parameters["tracker.sensor"] for s in specs} <= {"5dof", "6dof"}
    assert [s.point for s in expand(other)] != [s.point for s in specs]
    assert specs[0].overrides["controller"] == {"insertion_speed_mm_per_s": speeds[0]}


def test_validation_names_every_problem_with_its_line(tmp_path):
    text = """\
scenario: {scenario}
seeds: [1, 1]
colour: red
grid:
  tracker.noise: [1, 2]
  tracktor.noise_std_mm: [0.1]
  tracker.noise_std_mm: [0.1, "a lot"]
  needle.radius_mm: 100
random:
  draws: 0
  parameters:
    controller.insertion_speed_mm_per_s: {{uniform: [6, 4]}}
    tracker.noise_std_deg: {{poisson: 3}}
"""
    with pytest.raises(ScenarioError) as info:
        load_campaign(write_campaign(tmp_path, text))
    rendered = sorted(p.render() for p in info.value.problems)
    assert rendered == sorted(
        [
            "line 3: unknown key 'colour' (expected one of: name, description, scenario, seed, "
            "seeds, services, record, fixed, grid, random, swap, fork)",
            "line 2: seeds: seed 1 is listed twice",
            "line 5: tracker.noise: tracker has no parameter 'noise' (parameters: sensor, "
            "preset, noise_std_mm, noise_std_deg, offset_mm, offset_roll_deg, volume, "
            "volume_center_mm, volume_side_mm, edge_margin_mm, edge_noise_gain, "
            "dropout_probability)",
            "line 6: tracktor.noise_std_mm: the scenario has no component 'tracktor' "
            "(components: target, setpoint, transmission, torsion, needle, tracker, stop, "
            "monitor, controller)",
            "line 7: tracker.noise_std_mm: expected a number (mm), got 'a lot'",
            "line 8: grid: needle.radius_mm: expected a non-empty list of values, got 100",
            "line 10: random.draws: expected a positive integer, got 0",
            "line 12: random: controller.insertion_speed_mm_per_s: uniform expects low < high, "
            "got [6, 4]",
            "line 13: random: tracker.noise_std_deg: expected {uniform: [low, high]}, "
            "{normal: [mean, std]} or {choice: [a, b, ...]}, got {'poisson': 3}",
        ]
    )
    assert str(info.value).startswith(f"{tmp_path / 'campaign.yaml'} has 9 problems:")


def test_validation_runs_the_components_own_checks_on_each_grid_value(tmp_path):
    text = """\
scenario: {scenario}
grid:
  target.insertion_mm:
    - [40, 75]
    - [75, 40]
"""
    with pytest.raises(ScenarioError) as info:
        load_campaign(write_campaign(tmp_path, text))
    (problem,) = info.value.problems
    assert problem.line == 5
    assert problem.message.startswith(
        "with target.insertion_mm=[75.0, 40.0], the scenario rejects the overrides: "
        "target.insertion_mm: Expected 0 <= min < max"
    )


def test_missing_scenario_and_fixed_conflicts_are_reported(tmp_path):
    (tmp_path / "c.yaml").write_text("scenario: nowhere.yaml\nfixed: {a.b: 1}\n", encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_campaign(tmp_path / "c.yaml")
    messages = [p.render() for p in info.value.problems]
    assert messages[0].startswith("line 1: scenario ")
    assert "cannot read the scenario" in messages[0]
    text = (
        "scenario: {scenario}\nfixed:\n  tracker.noise_std_mm: 0.1\n"
        "grid:\n  tracker.noise_std_mm: [0.2]\n"
    )
    with pytest.raises(ScenarioError) as info:
        load_campaign(write_campaign(tmp_path / "d", text))
    assert [p.render() for p in info.value.problems] == [
        "line 3: tracker.noise_std_mm is both fixed and varied by grid"
    ]


TOY_SCENARIO = """\
name: toy-broken-component
duration: 20 ms
components:
  counter: {class: "toys:Counter", period: 1 ms}
  finish: {class: "toys:Raises", period: 1 ms}
connections:
  - counter.count -> finish.x
"""


def test_a_run_that_raises_is_recorded_as_failed_and_the_campaign_goes_on(tmp_path):
    (tmp_path / "toy.yaml").write_text(TOY_SCENARIO, encoding="utf-8")
    (tmp_path / "c.yaml").write_text(
        "scenario: toy.yaml\nseeds: [1]\ngrid:\n  finish.threshold: [3, 5]\n", encoding="utf-8"
    )
    result = run_campaign(load_campaign(tmp_path / "c.yaml"), tmp_path / "out", jobs=2)
    assert (result.n_runs, result.n_failed) == (2, 2)
    rows = read_table(result.table)
    assert [r["finish.threshold"] for r in rows] == ["3.0", "5.0"]
    for row in rows:
        assert row["status"] == "failed"
        assert row["error"].startswith("ValueError: a bug in the component (threshold ")
        assert row["reason"] == row["error"]
        assert "\n" not in row["error"]


CRASHER = '''\
import os

from twin.core.component import Component, ParamSpec


class Crasher(Component):
    """Kills its own process at its first step when ``crash`` is set (as an FMU segfault)."""

    PARAMETERS = (ParamSpec("crash", False, kind="bool"),)

    def step(self, t_ns, inputs):
        if self.params["crash"]:
            os._exit(3)
        return {}
'''

CRASH_SCENARIO = """\
name: toy-crash
duration: 10 ms
components:
  crasher: {class: "sweep_crasher:Crasher", period: 1 ms}
"""


def test_a_worker_that_dies_fails_only_its_run(tmp_path, monkeypatch):
    (tmp_path / "sweep_crasher.py").write_text(CRASHER, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))  # spawned workers inherit sys.path
    (tmp_path / "toy.yaml").write_text(CRASH_SCENARIO, encoding="utf-8")
    (tmp_path / "c.yaml").write_text(
        "scenario: toy.yaml\nrecord: false\nseeds: [1, 2]\ngrid:\n  crasher.crash: [true, false]\n",
        encoding="utf-8",
    )
    result = run_campaign(load_campaign(tmp_path / "c.yaml"), tmp_path / "out", jobs=1)
    assert [(r["crasher.crash"], r["status"]) for r in result.rows] == [
        (True, "failed"),
        (True, "failed"),
        (False, "completed"),
        (False, "completed"),
    ]
    assert result.rows[0]["error"] == "the worker process died during this run"


def test_a_campaign_sets_an_fmu_parameter_with_a_dotted_name(tmp_path):
    # the component is up to the first dot, as for --set: torsion.asymmetric.left_deg
    text = "scenario: {scenario}\nfixed:\n  torsion.asymmetric.left_deg: 100.0\n"
    scenario = ROOT / "scenarios" / "realistic-exvivo-6dof-planner.yaml"
    folder = tmp_path / "c"
    folder.mkdir()
    path = folder / "campaign.yaml"
    path.write_text(text.format(scenario=os.path.relpath(scenario, folder)), encoding="utf-8")
    campaign = load_campaign(path)
    assert campaign.fixed["torsion"]["asymmetric.left_deg"] == 100.0
