"""Smoke test of the Fig 3.5/3.6 campaigns and plot tool (no simulation runs)."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

from twin.campaigns.campaign import expand, load_campaign

ROOT = Path(__file__).resolve().parents[2]
LAGS = [0.0, 30.0, 60.0, 90.0, 120.0, 150.0]
TARGET = [6.0, 3.0, 65.0]


def _tool():
    spec = importlib.util.spec_from_file_location("plot_fig_3_6", ROOT / "tools/plot_fig_3_6.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_campaigns_validate_and_share_the_target_and_seeds():
    lag = load_campaign(ROOT / "campaigns/fig-3-6.yaml")
    base = load_campaign(ROOT / "campaigns/fig-3-6-6dof-baseline.yaml")
    lag_specs, base_specs = expand(lag), expand(base)
    assert len(lag_specs) == 6 * 40 and len(base_specs) == 40
    assert sorted({s.overrides["torsion"]["deadband_deg"] for s in lag_specs}) == LAGS
    assert {s.seed for s in lag_specs} == {s.seed for s in base_specs} == set(range(1, 41))
    for s in lag_specs + base_specs:
        assert s.overrides["target"] == {"mode": "point", "point_mm": TARGET}
    for s in lag_specs:
        assert s.overrides["torsion"]["model"] == "deadband"


def _write(path: Path, rows: list[dict]) -> Path:
    keys = list(rows[0])
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    return path


def test_plot_tool_on_synthetic_tables(tmp_path, capsys):
    lag_rows = []
    for lag in (0.0, 60.0, 150.0):
        for seed in (1, 2, 3):
            lag_rows.append(
                {
                    "seed": seed,
                    "torsion.deadband_deg": lag,
                    "status": "completed",
                    "targeting_error_mm": 0.1 + lag / 100 + 0.01 * seed,
                    "mean_angular_error_deg": 5 + lag / 3,
                }
            )
    lag_rows.append(
        {
            "seed": 4,
            "torsion.deadband_deg": 150.0,
            "status": "failed",
            "targeting_error_mm": "",
            "mean_angular_error_deg": "",
        }
    )
    base_rows = [
        {"seed": s, "status": "completed", "targeting_error_mm": 0.1 + 0.02 * s} for s in (1, 2, 3)
    ]
    lag_csv = _write(tmp_path / "lag.csv", lag_rows)
    base_csv = _write(tmp_path / "base.csv", base_rows)
    png = tmp_path / "fig.png"
    assert (
        _tool().main(
            ["--lag", str(lag_csv), "--baseline", str(base_csv), "--out", str(png), "--json"]
        )
        == 0
    )
    assert png.stat().st_size > 1000
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [lv["lag_deg"] for lv in result["levels"]] == [0.0, 60.0, 150.0]
    assert result["levels"][2]["n_failed"] == 1
    assert result["levels"][2]["targeting_error_mm"]["n"] == 3
    assert result["grows_monotonic"] is True
    assert result["zero_lag_within_baseline_band"] is True
    assert result["slope_mm_per_deg"] > 0
