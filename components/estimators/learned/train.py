"""Training of AxangNet (ensemble) and QuatNet3D on a twin-made dataset (seed sections 3.5,
3.7.2, 3.8.1): Adam, dropout, early stopping on the validation split, deterministic for a seed.

Everything is CPU-friendly: the networks are small (about 6k parameters each), every steer of a
batch is padded to the longest and the loss is masked (eq 3.3 / 3.12: the mean over each steer's
steps, then over the steers).
"""

from __future__ import annotations

import hashlib
import math
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from components.estimators.baselines import FiniteDifferenceAxis, RigidRollEstimator
from components.estimators.learned import features as feat
from components.estimators.learned.dataset import Split, load_split, read_manifest
from components.estimators.learned.models import (
    KINDS,
    ModelError,
    build_network,
    chordal_loss,
    save_model,
)
from components.estimators.learned.replay import estimator_inputs, replay, true_poses
from components.rotations import quat_angle_between

Progress = Callable[[str], None]
"""``progress(line)``: one line per epoch (and per ensemble member)."""


@dataclass(frozen=True)
class TrainOptions:
    """Hyper-parameters. ``members`` > 1 trains an ensemble on subsampled partitions (each member
    a random ``subsample`` share of the training steers, its own seed)."""

    seed: int = 1
    epochs: int = 40
    patience: int = 5
    batch_size: int = 16
    learning_rate: float = 5e-3
    dropout: float = 0.1
    hidden: int = 30
    fc: int = 30
    members: int = 1
    subsample: float = 0.8
    threads: int = 1


def axangnet_arrays(
    rows: np.ndarray, axis_source: str = "measured", window: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Eq 3.1 features (T, 8) and targets ``[sin theta, cos theta]`` (T, 2) of one steer.

    The position and axis are those the AxangNet service computes: a 5DOF coil's (the
    baselines' measured-axis machinery) or eq 3.4's chord over ``window`` 3DOF samples.
    """
    if axis_source == "measured":
        out = replay(RigidRollEstimator, {"axis_source": "measured"}, rows, "5dof", "axis")
    else:
        params = {"window": window}
        out = replay(FiniteDifferenceAxis, params, rows, "3dof", "axis")
    base_roll = estimator_inputs(rows, "5dof")["base_roll_rad"][:, 0]
    x = feat.axangnet_features(out["estimated_tip2em"][:, :3], out["axis"], base_roll)
    theta = feat.roll_about_axis(true_poses(rows)[:, 3:])
    return x, np.stack([np.sin(theta), np.cos(theta)], axis=-1)


def quatnet3d_arrays(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq 3.5 features (T, 5) from the 3DOF sensor (held while not visible) and the true
    quaternions (T, 4) of one steer."""
    inputs = estimator_inputs(rows, "3dof")
    position = inputs["measured_tip2em"][:, :3].copy()
    visible = inputs["status"][:, 1] != 0.0
    last = np.zeros(3)
    for k in range(len(position)):
        if visible[k]:
            last = position[k]
        position[k] = last
    x = feat.quatnet3d_features(position, inputs["base_roll_rad"][:, 0])
    return x, true_poses(rows)[:, 3:]


def arrays(kind: str, split: Split) -> tuple[list[np.ndarray], list[np.ndarray]]:
    make = axangnet_arrays if kind == "axangnet" else quatnet3d_arrays
    pairs = [make(rows) for rows in split.steers()]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def _padded(xs: Sequence[np.ndarray], ys: Sequence[np.ndarray]):
    n, t_max = len(xs), max(len(x) for x in xs)
    x = np.zeros((n, t_max, xs[0].shape[1]), dtype=np.float32)
    y = np.zeros((n, t_max, ys[0].shape[1]), dtype=np.float32)
    mask = np.zeros((n, t_max), dtype=np.float32)
    for i, (xi, yi) in enumerate(zip(xs, ys, strict=True)):
        x[i, : len(xi)], y[i, : len(yi)], mask[i, : len(xi)] = xi, yi, 1.0
    return torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(mask)


def _step_loss(kind: str, net: torch.nn.Module, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-step loss (B, T): MSE of [sin, cos] (eq 3.3) or the chordal loss (eq 3.10)."""
    if kind == "axangnet":
        out, _ = net(x)
        return ((out - y) ** 2).sum(-1)
    quat, _, _ = net(x)
    return chordal_loss(quat, y)


def _sequence_loss(step_loss: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Eq 3.12: the mean over each sequence's steps, then over the sequences."""
    return ((step_loss * mask).sum(1) / mask.sum(1)).mean()


@torch.no_grad()
def _validation_error_deg(kind: str, nets: Sequence[torch.nn.Module], x, y, mask) -> float:
    """Mean angular error over every valid validation step, deg: the roll error of the
    ensemble's circular mean (AxangNet) or eq 3.13's angle (QuatNet3D)."""
    valid = mask.numpy() > 0
    if kind == "axangnet":
        thetas = np.stack([n(x)[0].numpy() for n in nets])
        theta = np.arctan2(
            np.sin(np.arctan2(thetas[..., 0], thetas[..., 1])).mean(0),
            np.cos(np.arctan2(thetas[..., 0], thetas[..., 1])).mean(0),
        )
        truth = np.arctan2(y[..., 0].numpy(), y[..., 1].numpy())
        error = np.abs(np.angle(np.exp(1j * (theta - truth))))
    else:
        quat = nets[0](x)[0].numpy().astype(float)
        error = quat_angle_between(quat, y.numpy().astype(float))
    return math.degrees(float(np.mean(error[valid])))


def _fit_one(
    kind: str,
    options: TrainOptions,
    member: int,
    train: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    val: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    progress: Progress | None,
) -> tuple[torch.nn.Module, dict[str, Any]]:
    seed = options.seed * 1000 + member
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    architecture = {"hidden": options.hidden, "fc": options.fc, "dropout": options.dropout}
    net = build_network(kind, architecture)
    optimizer = torch.optim.Adam(net.parameters(), lr=options.learning_rate)
    x, y, mask = train
    n = x.shape[0]
    if options.members > 1:
        keep = max(1, int(round(options.subsample * n)))
        chosen = torch.randperm(n, generator=generator)[:keep].sort().values
        x, y, mask = x[chosen], y[chosen], mask[chosen]
        n = keep
    best = (math.inf, None, 0)
    history = []
    for epoch in range(1, options.epochs + 1):
        net.train()
        order = torch.randperm(n, generator=generator)
        total = 0.0
        for start in range(0, n, options.batch_size):
            index = order[start : start + options.batch_size]
            bx, by, bm = x[index], y[index], mask[index]
            t_max = int(bm.sum(1).max())
            loss = _sequence_loss(
                _step_loss(kind, net, bx[:, :t_max], by[:, :t_max]), bm[:, :t_max]
            )
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            optimizer.step()
            total += float(loss.detach()) * len(index)
        net.eval()
        with torch.no_grad():
            val_loss = float(_sequence_loss(_step_loss(kind, net, val[0], val[1]), val[2]))
        val_deg = _validation_error_deg(kind, [net], *val)
        history.append(
            {
                "epoch": epoch,
                "train_loss": total / n,
                "val_loss": val_loss,
                "val_error_deg": val_deg,
            }
        )
        if progress is not None:
            progress(
                f"{kind} member {member + 1}/{options.members} epoch {epoch}/{options.epochs}: "
                f"train {total / n:.4f}, val {val_loss:.4f} ({val_deg:.2f} deg)"
            )
        if val_loss < best[0]:
            best = (val_loss, {k: v.clone() for k, v in net.state_dict().items()}, epoch)
        elif epoch - best[2] >= options.patience:
            break
    net.load_state_dict(best[1])
    net.eval()
    return net, {"best_epoch": best[2], "epochs_run": len(history), "history": history}


def code_version() -> str:
    """``git describe`` of the source tree when it is a checkout, else ``unknown``; with the
    sha256 of this package's feature and model code (what decides whether a model still fits)."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in ("features.py", "models.py", "probe.py"):
        digest.update((here / name).read_bytes())
    try:
        described = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        described = "unknown"
    return f"{described} (learned code sha256 {digest.hexdigest()[:12]})"


def train_model(
    kind: str,
    dataset_dir: str | Path,
    out_path: str | Path,
    options: TrainOptions = TrainOptions(),
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Train ``kind`` on ``dataset_dir``'s train split, early-stopped on val; save the model and
    return its metadata (training wall time, final validation loss and error)."""
    if kind not in KINDS:
        raise ModelError(f"expected a model kind among {', '.join(KINDS)}, got {kind!r}")
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(options.threads)
    started = time.perf_counter()
    manifest = read_manifest(dataset_dir)
    xs, ys = arrays(kind, load_split(dataset_dir, "train"))
    vxs, vys = arrays(kind, load_split(dataset_dir, "val"))
    n_features = len(feat.AXANGNET_FEATURES if kind == "axangnet" else feat.QUATNET3D_FEATURES)
    scaling = feat.Scaling.fit(np.concatenate(xs), n_features)
    train = _padded([scaling.apply(x) for x in xs], ys)
    val = _padded([scaling.apply(x) for x in vxs], vys)
    prepared = time.perf_counter() - started
    nets, records = [], []
    members = options.members if kind == "axangnet" else 1
    opts = TrainOptions(**{**asdict(options), "members": members})
    for member in range(members):
        net, record = _fit_one(kind, opts, member, train, val, progress)
        nets.append(net)
        records.append(record)
    val_loss = float(np.mean([min(h["val_loss"] for h in r["history"]) for r in records]))
    metadata = {
        "architecture": {"hidden": opts.hidden, "fc": opts.fc, "dropout": opts.dropout},
        "scaling": {"offset": list(scaling.offset), "scale": list(scaling.scale)},
        "dataset": {
            "hash": manifest["dataset_hash"],
            "seed": manifest["seed"],
            "sizes": manifest["sizes"],
            "overrides": manifest["overrides"],
            "path": str(dataset_dir),
        },
        "training": {
            **asdict(opts),
            "wall_time_s": time.perf_counter() - started,
            "preparation_s": prepared,
            "final_val_loss": val_loss,
            "final_val_error_deg": _validation_error_deg(kind, nets, *val),
            "member_records": records,
        },
        "code_version": code_version(),
        "torch_version": torch.__version__,
    }
    save_model(out_path, kind, nets, metadata)
    return {"kind": kind, "path": str(Path(out_path).with_suffix(".pt")), **metadata}
