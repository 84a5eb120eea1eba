"""Offline evaluation (seed sections 3.8.2-3.8.3): a learned estimator and every baseline on the
same dataset steers, eq 3.13's angle at every steer-phase step (the rows the closed loop's
:class:`~components.estimators.AngularErrorMonitor` scores), with histograms like Fig 3.16 right.

The baselines are the very components of the closed-loop scenarios, built with those scenarios'
parameters and stepped row by row over the recorded inputs (:mod:`.replay`):

===============  ========================================================================
rigid            tip roll = base roll on the measured 5DOF axis (gelatin-5dof-ekf ``rigid``)
lookup           deadband lookup on the measured axis (gelatin-5dof-ekf ``lookup``)
ekf              the deadband EKF, 5DOF (gelatin-5dof-ekf ``ekf``)
fd10, fd20       the seed's FD method: AxangNet's roll on eq 3.4's 3DOF axis, n = 10 / 20
fd10_rigid ...   eq 3.4's axis with the rigid roll (gelatin-3dof-ekf ``fd10`` / ``rigid``)
ekf_3dof         the deadband EKF on 3DOF positions (gelatin-3dof-ekf ``ekf``)
===============  ========================================================================
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from components.estimators.baselines import pose_from_axis_and_roll
from components.estimators.learned.dataset import load_split, read_manifest
from components.estimators.learned.features import roll_about_axis
from components.estimators.learned.models import LoadedModel, load_model
from components.estimators.learned.replay import replay, steer_mask, true_poses
from components.estimators.learned.train import axangnet_arrays, quatnet3d_arrays
from components.rotations import quat_angle_between
from twin.core.component import load_class
from twin.scenario.load import load_scenario

SCENARIOS_DIR = Path(__file__).resolve().parents[3] / "scenarios"
BASELINES: tuple[tuple[str, str, str, str], ...] = (
    ("rigid", "gelatin-5dof-ekf.yaml", "rigid", "5dof"),
    ("lookup", "gelatin-5dof-ekf.yaml", "lookup", "5dof"),
    ("ekf", "gelatin-5dof-ekf.yaml", "ekf", "5dof"),
    ("fd10_rigid", "gelatin-3dof-ekf.yaml", "fd10", "3dof"),
    ("fd20_rigid", "gelatin-3dof-ekf.yaml", "rigid", "3dof"),
    ("ekf_3dof", "gelatin-3dof-ekf.yaml", "ekf", "3dof"),
)
"""(method, scenario, service in it, sensor) of each model-based baseline."""
FD_WINDOWS = (10, 20)

Progress = Callable[[str], None]


def _errors_deg(estimated: np.ndarray, rows: np.ndarray) -> np.ndarray:
    mask = steer_mask(rows)
    return np.degrees(quat_angle_between(true_poses(rows)[mask, 3:], estimated[mask, 3:]))


def axangnet_poses(model: LoadedModel, rows: np.ndarray, axis_source: str, window: int = 10):
    """Whole-steer AxangNet estimate: poses (T, 7), roll and its std (T,), rad."""
    x, _ = axangnet_arrays(rows, axis_source, window)
    out = model.predict_sequence(x)
    poses = pose_from_axis_and_roll(x[:, :3], x[:, 3:6], out["theta_rad"])
    return poses, out


def quatnet3d_poses(model: LoadedModel, rows: np.ndarray):
    x, _ = quatnet3d_arrays(rows)
    out = model.predict_sequence(x)
    return np.concatenate([x[:, :3], out["quat"]], axis=-1), out


def _summary(errors: Sequence[np.ndarray]) -> dict[str, Any]:
    every = np.concatenate(errors)
    return {
        "mean_angular_error_deg": float(np.mean(every)),
        "median_angular_error_deg": float(np.median(every)),
        "p90_angular_error_deg": float(np.percentile(every, 90)),
        "steer_mean_angular_error_deg": [float(np.mean(e)) for e in errors],
        "steps": int(every.size),
    }


def evaluate(
    model_path: str | Path,
    dataset_dir: str | Path,
    split: str = "test",
    *,
    axangnet_for_fd: str | Path = "axangnet",
    baselines: bool = True,
    mc_dropout_samples: int = 0,
    progress: Progress | None = None,
    baseline_scenario: str | None = None,
) -> dict[str, Any]:
    """Score a model and the baselines on one split.

    ``baseline_scenario`` (a file in ``scenarios/``) takes the 5DOF baselines (``rigid``,
    ``lookup``, ``ekf``) from that scenario's services instead, and leaves out the 3DOF ones:
    the baselines of a realistic dataset are the realistic scenario's, with its calibrations.

    Returns ``{"model", "kind", "split", "n_steers", "mean_angular_error_deg" (the model's),
    "methods": {name: summary}, "errors_deg": {name: per-step errors over every steer}}`` and,
    for AxangNet, ``"uncertainty"``: the share of steer steps whose true roll lies inside the
    ensemble's (and, with ``mc_dropout_samples``, MC-dropout's) 2-sigma band.
    """
    model = load_model(model_path)
    manifest = read_manifest(dataset_dir)
    data = load_split(dataset_dir, split)
    steers = data.steers()
    say = progress or (lambda line: None)
    errors: dict[str, list[np.ndarray]] = {}
    inside: dict[str, list[np.ndarray]] = {"ensemble": [], "mc_dropout": []}
    widths: dict[str, list[np.ndarray]] = {"ensemble": [], "mc_dropout": []}
    fd_model = model if model.kind == "axangnet" else None
    if baselines and fd_model is None:
        fd_model = load_model(axangnet_for_fd)
    for i, rows in enumerate(steers):
        mask = steer_mask(rows)
        if model.kind == "axangnet":
            poses, out = axangnet_poses(model, rows, "measured")
            truth = roll_about_axis(true_poses(rows)[:, 3:])
            miss = np.abs(np.angle(np.exp(1j * (out["theta_rad"] - truth))))[mask]
            inside["ensemble"].append(miss <= 2.0 * out["theta_std_rad"][mask])
            widths["ensemble"].append(np.degrees(out["theta_std_rad"][mask]))
            if mc_dropout_samples:
                x, _ = axangnet_arrays(rows, "measured")
                mc = model.mc_dropout(x, mc_dropout_samples, seed=i)
                miss_mc = np.abs(np.angle(np.exp(1j * (mc["theta_rad"] - truth))))[mask]
                inside["mc_dropout"].append(miss_mc <= 2.0 * mc["theta_std_rad"][mask])
                widths["mc_dropout"].append(np.degrees(mc["theta_std_rad"][mask]))
        else:
            poses, out = quatnet3d_poses(model, rows)
        errors.setdefault(model.kind, []).append(_errors_deg(poses, rows))
        if baselines:
            for name, scenario, service, sensor in _baselines(baseline_scenario):
                decl = _service_decl(scenario, service)
                out_b = replay(load_class(decl.source), decl.params, rows, sensor, service)
                errors.setdefault(name, []).append(_errors_deg(out_b["estimated_tip2em"], rows))
            assert fd_model is not None
            for window in FD_WINDOWS:
                fd_poses, _ = axangnet_poses(fd_model, rows, "finite_difference", window)
                errors.setdefault(f"fd{window}", []).append(_errors_deg(fd_poses, rows))
        say(
            f"steer {i + 1}/{len(steers)} (seed {int(data.seeds[i])}): {model.kind} "
            f"{float(np.mean(errors[model.kind][-1])):.2f} deg"
        )
    methods = {name: _summary(e) for name, e in errors.items()}
    report: dict[str, Any] = {
        "model": str(model.path),
        "kind": model.kind,
        "dataset": str(dataset_dir),
        "dataset_hash": manifest["dataset_hash"],
        "model_dataset_hash": model.metadata.get("dataset", {}).get("hash"),
        "split": split,
        "n_steers": len(steers),
        "mean_angular_error_deg": methods[model.kind]["mean_angular_error_deg"],
        "methods": methods,
        "errors_deg": {name: np.concatenate(e) for name, e in errors.items()},
    }
    if model.kind == "axangnet":
        report["uncertainty"] = {
            kind: {
                "coverage_2sigma": float(np.mean(np.concatenate(inside[kind]))),
                "mean_std_deg": float(np.mean(np.concatenate(widths[kind]))),
            }
            for kind in inside
            if inside[kind]
        }
    return report


_DECLS: dict[tuple[str, str], Any] = {}


def _baselines(scenario: str | None) -> tuple[tuple[str, str, str, str], ...]:
    if scenario is None:
        return BASELINES
    return tuple(
        (name, scenario, service, "5dof")
        for name, _, service, sensor in BASELINES
        if sensor == "5dof"
    )


def calibrate_uncertainty(
    model_path: str | Path,
    dataset_dir: str | Path,
    split: str = "val",
    target_coverage: float = 0.95,
) -> dict[str, Any]:
    """Scale AxangNet's ensemble spread so that its 2-sigma band covers ``target_coverage`` of
    the steer steps of ``split``, and write the scale into the model's metadata.

    The scale is the ``target_coverage`` quantile of ``|miss| / (2 std)`` over every steer-phase
    step of the split (``std`` the members' raw spread): with it, exactly that share of the
    split's steps lies inside the band. Calibrate on the validation split, check on the test.

    Returns ``{"std_scale", "split", "target_coverage", "raw_coverage_2sigma", "steps"}``, also
    stored as the metadata's ``uncertainty``.
    """
    model = load_model(model_path)
    if model.kind != "axangnet":
        raise ValueError(f"Expected an AxangNet ensemble, got a {model.kind} model")
    if not 0.0 < target_coverage < 1.0:
        raise ValueError(f"Expected a coverage in (0, 1), got {target_coverage!r}")
    model.metadata.pop("uncertainty", None)
    ratios = []
    for rows in load_split(dataset_dir, split).steers():
        mask = steer_mask(rows)
        _, out = axangnet_poses(model, rows, "measured")
        truth = roll_about_axis(true_poses(rows)[:, 3:])
        miss = np.abs(np.angle(np.exp(1j * (out["theta_rad"] - truth))))[mask]
        ratios.append(miss / np.maximum(2.0 * out["theta_std_rad"][mask], 1e-12))
    ratio = np.concatenate(ratios)
    calibration = {
        "std_scale": float(np.quantile(ratio, target_coverage)),
        "split": split,
        "target_coverage": target_coverage,
        "raw_coverage_2sigma": float(np.mean(ratio <= 1.0)),
        "steps": int(ratio.size),
    }
    meta_path = model.path.with_suffix(".json")
    metadata = json.loads(meta_path.read_text(encoding="utf-8"))
    metadata["uncertainty"] = calibration
    meta_path.write_text(json.dumps(metadata, indent=1) + "\n", encoding="utf-8")
    return calibration


def _service_decl(scenario: str, service: str) -> Any:
    key = (scenario, service)
    if key not in _DECLS:
        loaded = load_scenario(SCENARIOS_DIR / scenario)
        _DECLS[key] = next(d for d in loaded.components if d.name == service)
    return _DECLS[key]


ORDER = (
    "axangnet",
    "quatnet3d",
    "rigid",
    "lookup",
    "ekf",
    "fd10",
    "fd20",
    "fd10_rigid",
    "fd20_rigid",
    "ekf_3dof",
)
LABELS = {
    "axangnet": "AxangNet (5DOF)",
    "quatnet3d": "QuatNet3D (3DOF)",
    "rigid": "rigid (5DOF)",
    "lookup": "deadband lookup (5DOF)",
    "ekf": "deadband EKF (5DOF)",
    "fd10": "FD n=10 + AxangNet (3DOF)",
    "fd20": "FD n=20 + AxangNet (3DOF)",
    "fd10_rigid": "FD n=10, rigid roll (3DOF)",
    "fd20_rigid": "FD n=20, rigid roll (3DOF)",
    "ekf_3dof": "deadband EKF (3DOF)",
}


def plot_histograms(reports: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """Fig 3.16 right: one histogram of per-step angular error per method (learned ones first),
    the mean marked; several reports (AxangNet's and QuatNet3D's) share the baselines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    errors: dict[str, np.ndarray] = {}
    for report in reports:
        for name, values in report["errors_deg"].items():
            errors.setdefault(name, values)
    names = [n for n in ORDER if n in errors] + sorted(set(errors) - set(ORDER))
    cols = 2
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.1 * rows), sharex=True, squeeze=False)
    bins = np.linspace(0.0, 90.0, 46)
    for ax, name in zip(axes.flat, names, strict=False):
        values = errors[name]
        learned = name in ("axangnet", "quatnet3d")
        ax.hist(
            np.clip(values, 0, 90),
            bins=bins,
            color="tab:blue" if learned else "tab:gray",
            density=True,
        )
        mean = float(np.mean(values))
        ax.axvline(mean, color="tab:red", lw=1.2)
        ax.set_title(f"{LABELS.get(name, name)}: mean {mean:.1f} deg", fontsize=9)
        ax.set_ylabel("density", fontsize=8)
    for ax in list(axes.flat)[len(names) :]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("angular error (eq 3.13), deg (>90 in the last bin)")
    n = reports[0]["n_steers"]
    fig.suptitle(title or f"Angular error per step, {n} held-out steers ({reports[0]['split']})")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
