"""Campaigns on a real local Dask cluster (2 worker processes, 1 thread each): the same table as
the local executor, recordings shipped back, resume, and files that reach workers as bytes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from test_sweep import TINY, comparable, read_table, write_campaign

from twin.campaigns.campaign import expand, load_campaign
from twin.campaigns.dask_executor import DaskError, make_bundle, materialize
from twin.campaigns.sweep import run_campaign
from twin.recording.reader import open_recording

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as local:
        yield local


@pytest.fixture(scope="module")
def local_and_dask(tmp_path_factory, cluster):
    folder = tmp_path_factory.mktemp("dask")
    campaign = load_campaign(write_campaign(folder / "campaigns", TINY))
    local = run_campaign(campaign, folder / "local", jobs=2)
    dask = run_campaign(campaign, folder / "dask", scheduler=cluster.scheduler_address)
    return campaign, local, dask


def test_dask_table_equals_the_local_one_with_recordings_shipped_back(local_and_dask):
    campaign, local, dask = local_and_dask
    assert (dask.n_runs, dask.n_executed, dask.n_failed) == (4, 4, 0)
    rows = read_table(dask.table)
    assert [r["run_key"] for r in rows] == [s.key for s in expand(campaign)]
    assert comparable(rows, dask.out_dir) == comparable(read_table(local.table), local.out_dir)
    for row, local_row in zip(rows, read_table(local.table), strict=True):
        assert Path(row["mcap"]).is_relative_to(dask.out_dir)
        ours, theirs = open_recording(row["mcap"]), open_recording(local_row["mcap"])
        assert ours.complete
        assert list(ours.messages()) == list(theirs.messages())
        # The worker ran the shipped copy of the scenario, not the file in this checkout.
        shipped = ours.metadata["twin.run"]["scenario_path"]
        assert shipped != str(campaign.scenario_path)
        assert "twin-bundle-" in shipped


def test_dask_resume_after_interrupt_runs_only_the_missing_runs(local_and_dask, cluster, tmp_path):
    campaign, local, _ = local_and_dask
    out = tmp_path / "out"

    def interrupt_after_first(n_done, n_total, row):
        if row is not None:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(
            campaign, out, scheduler=cluster.scheduler_address, progress=interrupt_after_first
        )
    lines = (out / "progress.jsonl").read_text(encoding="utf-8").splitlines()
    assert len(lines) == 1 and not (out / "results.csv").exists()
    first = json.loads(lines[0])
    result = run_campaign(campaign, out, scheduler=cluster.scheduler_address)
    assert (result.n_executed, result.n_skipped, result.n_failed) == (3, 1, 0)
    rows = read_table(result.table)
    resumed = next(r for r in rows if r["run_key"] == first["run_key"])
    assert resumed["run_id"] == first["result"]["run_id"]
    assert comparable(rows, out) == comparable(read_table(local.table), local.out_dir)


def test_bundle_runs_where_the_original_files_are_gone(tmp_path):
    from twin.runner.run import RunOptions, run_scenario

    gelatin = Path(__file__).resolve().parents[2] / "scenarios" / "gelatin-6dof-smc.yaml"
    bundle = make_bundle(gelatin)
    names = sorted(rel for rel, _ in bundle.files)
    assert names == [
        "fmus/build/needle.fmu",
        "fmus/build/torsion.fmu",
        "fmus/build/transmission.fmu",
        "scenarios/gelatin-6dof-smc.yaml",
    ]
    # A copy of the checkout's files, bundled, then deleted: the run needs only the bytes.
    copy = tmp_path / "copy"
    for rel, data in bundle.files:
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (copy / rel).write_bytes(data)
    copied = make_bundle(copy / "scenarios" / "gelatin-6dof-smc.yaml")
    assert copied.digest == bundle.digest
    shutil.rmtree(copy)
    scenario = materialize(copied, parent=tmp_path)
    assert scenario.is_file() and scenario.is_relative_to(tmp_path)
    result = run_scenario(scenario, RunOptions(seed=2, record=False))
    reference = run_scenario(gelatin, RunOptions(seed=2, record=False))
    assert result.status == "completed"
    assert result.targeting_error_mm == reference.targeting_error_mm


def test_a_bundle_carries_the_calibration_files_its_scenario_reads():
    scenario = Path(__file__).resolve().parents[2] / "scenarios" / "gelatin-5dof-ekf.yaml"
    names = {rel for rel, _ in make_bundle(scenario).files}
    assert {
        "calibration/needle-radius.json",
        "calibration/torsion-stick-slip.json",
        "calibration/tracker-noise.json",
    } <= names


def test_a_bundle_carries_the_calibration_files_a_set_names():
    scenario = Path(__file__).resolve().parents[2] / "scenarios" / "gelatin-5dof-ekf.yaml"
    other = "calibration/realistic-ch3-tracker-noise.json"
    assert other not in {rel for rel, _ in make_bundle(scenario).files}
    reference = {"calibrated": f"../{other}", "key": "measurement_std_mm_5dof"}
    override = {"ekf": {"measurement_std_mm": reference}}
    names = {rel for rel, _ in make_bundle(scenario, [override, override, {}]).files}
    assert other in names and "calibration/tracker-noise.json" in names


def test_a_bad_scheduler_address_is_named(tmp_path):
    campaign = load_campaign(write_campaign(tmp_path / "campaigns", TINY))
    with pytest.raises(DaskError, match=r"expected local-dask or a scheduler address"):
        run_campaign(campaign, tmp_path / "out", scheduler="localhost:8786")


def test_cli_local_dask_starts_and_stops_its_own_cluster(tmp_path, capsys):
    from twin.cli import main

    one = TINY.replace("seeds: [1, 2]", "seeds: [2]").replace("[0.0, 0.3]", "[0.3]")
    path = write_campaign(tmp_path / "campaigns", one.replace("record: true", "record: false"))
    code = main(
        ["sweep", str(path), "--out", str(tmp_path / "out"), "--scheduler", "local-dask"]
        + ["--jobs", "1", "--json"]
    )
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0
    assert (summary["n_runs"], summary["n_executed"], summary["n_failed"]) == (1, 1, 0)
    (row,) = read_table(tmp_path / "out" / "results.csv")
    assert row["status"] == "completed" and row["mcap"] == ""
    assert float(row["targeting_error_mm"]) < 1.0
