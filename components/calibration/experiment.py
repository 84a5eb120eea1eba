"""The seed's Table 4.1 experiment through MCAP files, with O_G, the negative control and Table 4.4.

Per noise seed: the offset test and the 15 steers are sensed with fresh noise, written to MCAP,
read back, the offsets calibrated (eqs 4.31-4.32) and the model calibrated from the
pre-calibration values. The steers' design (depths, flips, speed changes, pauses) is one fixed
dataset, as the seed's; only the noise changes between seeds.
"""

from __future__ import annotations

import multiprocessing
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from components.calibration.flexure import (
    CALIBRATED,
    GROUND_TRUTH,
    CalibrationOptions,
    CalibrationResult,
    calibrate,
    predict,
    prepare_steer,
)
from components.calibration.identifiability import (
    cohens_d,
    design_inputs_at_samples,
    stacked_observability,
)
from components.calibration.recorded import read_steer, write_steer
from components.calibration.steers import (
    SensorOffsets,
    SteerRecord,
    calibrate_offsets,
    design_steers,
    sense,
    simulate_deflection_test,
    simulate_steer,
)
from components.needle.model import FLEXURE_DEFAULTS, FLEXURE_PARAMS, NeedleModel

SEED_TABLE_4_1 = {
    "k_x": (1.0, 5.0, 0.98472),
    "k_y": (10.0, 3.0, 10.319),
    "c_n": (100.0, 10.0, 101.01),
    "c_b": (200.0, 10.0, 199.10),
    "c_t": (150.0, 110.0, 178.80),
    "c_p": (0.40, 0.50, 0.39917),
}
"""The seed's Table 4.1: ground truth, pre-calibration, post-calibration."""

ABLATION_VALUE = 0.0
"""An ablated parameter's value: its term is removed from the model."""


@dataclass(frozen=True)
class Dataset:
    """The fixed steer designs and their ground-truth states at the samples."""

    names: tuple[str, ...]
    states: tuple[np.ndarray, ...]
    inputs: tuple[np.ndarray, ...]


def build_dataset(count: int = 15, constant_speed: bool = False) -> Dataset:
    """Design and simulate the steers with the Table 4.1 ground truth."""
    model = NeedleModel("flexure", **GROUND_TRUTH)
    designs = design_steers(count, constant_speed=constant_speed)
    states = tuple(simulate_steer(d, model) for d in designs)
    inputs = tuple(
        design_inputs_at_samples(d, len(s)) for d, s in zip(designs, states, strict=True)
    )
    return Dataset(tuple(d.name for d in designs), states, inputs)


def noisy_records(
    dataset: Dataset, seed: int, offsets: SensorOffsets, folder: Path
) -> tuple[SensorOffsets, list[SteerRecord]]:
    """Sense with noise ``seed``, write every steer and the offset test to MCAP, read them back,
    calibrate the offsets; returns the calibrated offsets and the steers as read."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 41]))
    deflection = write_steer(
        folder / f"seed{seed}-deflection.mcap", simulate_deflection_test(offsets, rng), seed=seed
    )
    paths = [
        write_steer(folder / f"seed{seed}-{name}.mcap", sense(s, offsets, rng, name), seed=seed)
        for name, s in zip(dataset.names, dataset.states, strict=True)
    ]
    calibrated = calibrate_offsets(read_steer(deflection))
    return calibrated, [read_steer(p) for p in paths]


_DATASET: Dataset | None = None


def _calibrate_seed(args: tuple[int, str]) -> dict[str, Any]:
    seed, folder = args
    assert _DATASET is not None
    offsets, records = noisy_records(_DATASET, seed, SensorOffsets(), Path(folder))
    result = calibrate(records, offsets)
    return {"seed": seed, "offsets": offsets, "result": result}


def run_seeds(
    dataset: Dataset,
    seeds: int,
    jobs: int = 2,
    progress: Callable[[str], None] | None = None,
    first_seed: int = 0,
) -> list[dict[str, Any]]:
    """Calibrate once per noise seed ``first_seed .. first_seed + seeds - 1``, ``jobs`` processes
    at a time (fork: the dataset is shared)."""
    global _DATASET
    _DATASET = dataset
    out: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="table41-") as folder:
        tasks = [(s, folder) for s in range(first_seed, first_seed + seeds)]
        if jobs > 1:
            context = multiprocessing.get_context("fork")
            with context.Pool(jobs) as pool:
                for item in pool.imap_unordered(_calibrate_seed, tasks):
                    out.append(item)
                    _tell(progress, item)
        else:
            for task in tasks:
                item = _calibrate_seed(task)
                out.append(item)
                _tell(progress, item)
    return sorted(out, key=lambda item: item["seed"])


def _tell(progress: Callable[[str], None] | None, item: dict[str, Any]) -> None:
    if progress is not None:
        errors = item["result"].relative_errors(GROUND_TRUTH)
        text = ", ".join(f"{n} {100 * e:.2f}%" for n, e in errors.items())
        progress(f"seed {item['seed']}: {text} ({item['result'].nfev} evaluations)")


def observability(dataset: Dataset) -> dict[str, Any]:
    """O_G of eq 4.48 along the ground-truth trajectories."""
    report = stacked_observability(
        list(zip(dataset.states, dataset.inputs, strict=True)), FLEXURE_DEFAULTS, SensorOffsets()
    )
    return {
        "singular_values": report.singular_values,
        "rank": report.rank,
        "size": len(report.columns),
        "threshold": report.threshold,
        "null_vectors": report.null_vectors,
        "parameter_singular_values": report.parameter_singular_values,
    }


def prediction_errors(
    result: CalibrationResult,
    records: list[SteerRecord],
    offsets: SensorOffsets,
) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop errors of a calibrated model on steers: hinge position (mm), hinge angle (deg)."""
    options = CalibrationOptions()
    params = np.array([result.params[n] for n in FLEXURE_PARAMS])
    position, angle = [], []
    for record in records:
        steer = prepare_steer(record, offsets, options)
        p, a, _, _ = predict(steer, params, result.free)
        position.append(np.linalg.norm(p - steer.hinge_mm, axis=1))
        angle.append(np.degrees(np.abs(a - steer.hinge_angle_rad)))
    return np.concatenate(position), np.concatenate(angle)


def _ablate(args: tuple[str, list[SteerRecord], SensorOffsets]) -> CalibrationResult:
    name, records, offsets = args
    base = CalibrationOptions()
    free = tuple(n for n in CALIBRATED if n != name)
    params = {**base.params, name: ABLATION_VALUE}
    options = replace(base, free=free, params=params, start={n: base.start[n] for n in free})
    return calibrate(records, offsets, options)


def ablation(
    dataset: Dataset,
    full: CalibrationResult,
    seed: int = 0,
    jobs: int = 2,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Table 4.4: each parameter's term removed in turn, the rest recalibrated on the steers of
    noise ``seed``, all models predicting the steers of another noise draw (``seed + 1000``);
    Cohen's d (eq 4.49) and mean difference against the full model."""
    with tempfile.TemporaryDirectory(prefix="ablation-") as folder:
        offsets, fit_records = noisy_records(dataset, seed, SensorOffsets(), Path(folder))
        eval_offsets, eval_records = noisy_records(
            dataset, seed + 1000, SensorOffsets(), Path(folder)
        )
    tasks = [(name, fit_records, offsets) for name in CALIBRATED]
    if jobs > 1:
        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            results = pool.map(_ablate, tasks)
    else:
        results = [_ablate(t) for t in tasks]
    ref_position, ref_angle = prediction_errors(full, eval_records, eval_offsets)
    rows = []
    for name, result in zip(CALIBRATED, results, strict=True):
        position, angle = prediction_errors(result, eval_records, eval_offsets)
        rows.append(
            {
                "removed": name,
                "position_d": cohens_d(position, ref_position),
                "position_mean_difference_mm": abs(float(position.mean() - ref_position.mean())),
                "angle_d": cohens_d(angle, ref_angle),
                "angle_mean_difference_deg": abs(float(angle.mean() - ref_angle.mean())),
                "position_mean_mm": float(position.mean()),
                "angle_mean_deg": float(angle.mean()),
            }
        )
        if progress is not None:
            progress(f"ablation without {name}: position d {rows[-1]['position_d']:.3f}, "
                     f"angle d {rows[-1]['angle_d']:.3f}")  # fmt: skip
    rows.append(
        {
            "removed": "none (full model)",
            "position_mean_mm": float(ref_position.mean()),
            "angle_mean_deg": float(ref_angle.mean()),
        }
    )
    return rows
