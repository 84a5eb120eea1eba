"""The campaign's table: one row per run (``results.csv``), and the summary per parameter point."""

from __future__ import annotations

import csv
import math
import os
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.campaigns.campaign import _canonical

RESULT_COLUMNS = (
    "scenario",
    "status",
    "reason",
    "targeting_error_mm",
    "sim_time_s",
    "wall_time_s",
    "mcap",
    "run_id",
    "real_time_factor",
    "steps",
)
"""Scalar keys of ``RunResult.to_json()`` that every row has, in table order; any other scalar
key a run reports (``mean_angular_error_deg``) follows them."""
VOLATILE_COLUMNS = ("wall_time_s", "real_time_factor", "run_id")
"""Columns that differ between two runs of the same spec; every other column repeats exactly."""
FAILED = "failed"
"""Status of a run that raised instead of returning a result."""


@dataclass(frozen=True)
class PointSummary:
    """Targeting error over the runs of one parameter combination (mm; ``None`` without data)."""

    point: tuple[tuple[str, Any], ...]
    n: int
    n_completed: int
    mean_mm: float | None
    std_mm: float | None
    max_mm: float | None


# ----------------------------------------------------------------------------------- the table


def _row(entry: Mapping[str, Any], parameters: Sequence[str]) -> dict[str, Any]:
    """A table row from one progress entry."""
    row: dict[str, Any] = {"run_key": entry["run_key"], "seed": entry["seed"]}
    values = entry.get("parameters") or {}
    row.update({p: values.get(p) for p in parameters})
    result = entry.get("result")
    if result is None:
        row.update(dict.fromkeys(RESULT_COLUMNS))
        row["status"] = FAILED
        row["reason"] = entry.get("error")
    else:
        for key, value in result.items():
            if key != "seed" and not isinstance(value, dict | list):
                row[key] = value
        if result.get("oracle_connections"):  # an ablation says so in every row (twin.core.truth)
            row["oracle_connections"] = "; ".join(result["oracle_connections"])
        for key in RESULT_COLUMNS:
            row.setdefault(key, None)
        for key, value in (result.get("metrics") or {}).items():
            row[f"metrics.{key}"] = value
    row["error"] = entry.get("error")
    return row


def table_columns(rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> list[str]:
    """Key, seed, parameters, the fixed result columns, other scalars, metrics, error."""
    head = ["run_key", "seed", *parameters, *RESULT_COLUMNS]
    extra: list[str] = []
    metrics: list[str] = []
    for row in rows:
        for key in row:
            if key in head or key == "error":
                continue
            target = metrics if key.startswith("metrics.") else extra
            if key not in target:
                target.append(key)
    return [*head, *extra, *metrics, "error"]


def write_table(path: Path, rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> None:
    """``results.csv`` (written to a temporary name, then moved into place); empty cell = None."""
    columns = table_columns(rows, parameters)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow(["" if row.get(c) is None else row[c] for c in columns])
    os.replace(tmp, path)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or value in (None, ""):
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def summarize(
    rows: Sequence[Mapping[str, Any]], parameters: Sequence[str] | None = None
) -> list[PointSummary]:
    """Targeting error per parameter combination, in the order combinations first appear.

    ``parameters`` defaults to the rows' ``component.parameter`` columns (names with a dot that
    are not ``metrics.*``). Rows may come from :class:`CampaignResult` or from ``results.csv``.
    The standard deviation is the sample one (``None`` for a single value).
    """
    if parameters is None:
        parameters = [
            k for k in (rows[0] if rows else {}) if "." in k and not k.startswith("metrics.")
        ]
    groups: dict[tuple[str, ...], tuple[tuple[tuple[str, Any], ...], list[Mapping]]] = {}
    for row in rows:
        point = tuple((p, row.get(p)) for p in parameters)
        key = tuple(_canonical(v) for _, v in point)
        groups.setdefault(key, (point, []))[1].append(row)
    out = []
    for point, members in groups.values():
        errors = [
            e for e in (_number(r.get("targeting_error_mm")) for r in members) if e is not None
        ]
        out.append(
            PointSummary(
                point=point,
                n=len(members),
                n_completed=sum(1 for r in members if r.get("status") == "completed"),
                mean_mm=statistics.fmean(errors) if errors else None,
                std_mm=statistics.stdev(errors) if len(errors) > 1 else None,
                max_mm=max(errors) if errors else None,
            )
        )
    return out
