"""The networks (seed sections 3.5, 3.7): AxangNet and its ensemble, QuatNet3D with its
eigenvector layer, their streaming and whole-sequence inference, and the model files.

A model is two files side by side: ``NAME.pt`` (the weights, ``torch.save`` of plain tensors,
read with ``weights_only=True``) and ``NAME.json`` (its metadata: kind, feature layout, feature
scaling, architecture, dataset hash, training record, code version). :func:`load_model` checks
that the metadata's feature layout is the one this code computes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from components.estimators.learned.features import (
    AXANGNET_FEATURES,
    QUATNET3D_FEATURES,
    Scaling,
)
from twin.core.errors import TwinError

MODEL_FORMAT = "needle-twin.learned-model/1"
KINDS: tuple[str, ...] = ("axangnet", "quatnet3d")
FEATURES = {"axangnet": AXANGNET_FEATURES, "quatnet3d": QUATNET3D_FEATURES}
OUTPUTS = {"axangnet": ("sin_theta", "cos_theta"), "quatnet3d": ("qx", "qy", "qz", "qw")}
MODELS_DIR = Path(__file__).resolve().parent / "models"
"""The shipped default models: ``axangnet.pt/.json``, ``quatnet3d.pt/.json``."""


class ModelError(TwinError):
    """A model file is missing, malformed, or does not fit this code's feature layout."""


class AxangNet(nn.Module):
    """Fig 3.8: LSTM (30 units) -> fully connected (30, ReLU, dropout) -> [sin theta, cos theta].

    ``forward(x, state)``: ``x`` of shape (B, T, 8) scaled features; returns the outputs
    (B, T, 2) and the LSTM state.
    """

    def __init__(self, n_features: int = 8, hidden: int = 30, fc: int = 30, dropout: float = 0.1):
        super().__init__()
        self.lstm = nn.LSTM(n_features, hidden, batch_first=True)
        self.fc = nn.Linear(hidden, fc)
        self.dropout = nn.Dropout(dropout)
        self.out = nn.Linear(fc, 2)

    def forward(self, x: torch.Tensor, state: Any = None) -> tuple[torch.Tensor, Any]:
        h, state = self.lstm(x, state)
        return self.out(self.dropout(torch.relu(self.fc(h)))), state


def symmetric_from_theta(theta: torch.Tensor) -> torch.Tensor:
    """Eq 3.7: the symmetric 4x4 ``A(theta)`` from the 10-vector ``theta`` (upper triangle, row
    by row); shape (..., 10) -> (..., 4, 4)."""
    rows, cols = torch.triu_indices(4, 4)
    a = theta.new_zeros((*theta.shape[:-1], 4, 4))
    a[..., rows, cols] = theta
    a[..., cols, rows] = theta
    return a


def quaternion_layer(theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq 3.8: the unit quaternion minimizing ``q^T A(theta) q``, the eigenvector of A's
    smallest eigenvalue (``torch.linalg.eigh``), and the eigen-gap ``lambda_2 - lambda_1``.

    Returns quaternions (..., 4), scalar-last ``[x, y, z, w]``, and gaps (...,). The sign of an
    eigenvector is arbitrary: the loss and every use are sign-invariant.
    """
    eigenvalues, eigenvectors = torch.linalg.eigh(symmetric_from_theta(theta))
    return eigenvectors[..., :, 0], eigenvalues[..., 1] - eigenvalues[..., 0]


class QuatNet3D(nn.Module):
    """Fig 3.10: LSTM (30 cells) -> fully connected (10: theta) -> A(theta) -> quaternion.

    ``forward(x, state)``: ``x`` (B, T, 5) scaled features; returns quaternions (B, T, 4), the
    eigen-gaps (B, T) and the LSTM state.
    """

    def __init__(self, n_features: int = 5, hidden: int = 30, dropout: float = 0.1):
        super().__init__()
        self.lstm = nn.LSTM(n_features, hidden, batch_first=True)
        self.dropout = nn.Dropout(dropout)
        self.fc = nn.Linear(hidden, 10)

    def forward(self, x: torch.Tensor, state: Any = None):
        h, state = self.lstm(x, state)
        quat, gap = quaternion_layer(self.fc(self.dropout(h)))
        return quat, gap, state


def chordal_loss(quat: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """Eqs 3.10-3.11 per step: ``e = 2 d^2 (4 - d^2)``, ``d = min(|q_gt - q|, |q_gt + q|)``
    (sign-invariant); shape (...)."""
    d2 = torch.minimum(((truth - quat) ** 2).sum(-1), ((truth + quat) ** 2).sum(-1))
    return 2.0 * d2 * (4.0 - d2)


def circular_stats(thetas: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean angle (atan2 of the mean sin and cos) and the std of the wrapped deviations, rad."""
    mean = np.arctan2(np.sin(thetas).mean(axis), np.cos(thetas).mean(axis))
    deviation = np.angle(np.exp(1j * (thetas - np.expand_dims(mean, axis))))
    return mean, np.sqrt((deviation**2).mean(axis))


@dataclass
class LoadedModel:
    """A model file read back: its kind, metadata, scaling and networks (ensemble members)."""

    kind: str
    metadata: dict[str, Any]
    scaling: Scaling
    networks: list[nn.Module]
    path: Path
    state: list[Any] = field(default_factory=list)
    _stack: dict[str, Any] | None = None

    @property
    def features(self) -> tuple[str, ...]:
        return FEATURES[self.kind]

    @property
    def std_scale(self) -> float:
        """The factor on the ensemble's spread that calibrates its band (1 until calibrated).

        Written by :func:`components.estimators.learned.evaluate.calibrate_uncertainty` into
        the metadata's ``uncertainty.std_scale``: the members agree more than their error
        warrants, so their raw 2-sigma band covers too few steps."""
        return float(self.metadata.get("uncertainty", {}).get("std_scale", 1.0))

    def reset(self) -> None:
        """Forget the LSTM state: the next :meth:`step` starts a sequence."""
        self.state = []

    def stream_state(self) -> list[np.ndarray]:
        """The LSTM state of streaming inference (hidden and cell, float32), for checkpoints."""
        return [t.numpy().copy() for t in self.state]

    def restore_stream_state(self, arrays: list[np.ndarray]) -> None:
        """Put back a :meth:`stream_state` (an empty list: no sequence started)."""
        self.state = [torch.from_numpy(np.asarray(a, dtype=np.float32).copy()) for a in arrays]

    def _input(self, features: np.ndarray) -> torch.Tensor:
        scaled = self.scaling.apply(features)
        return torch.as_tensor(scaled, dtype=torch.float32).reshape(1, -1, len(self.features))

    @torch.no_grad()
    def predict_sequence(self, features: np.ndarray) -> dict[str, np.ndarray]:
        """Whole-sequence inference from unscaled features (T, F); see :meth:`_outputs`."""
        x = self._input(features)
        return self._outputs([net(x)[:-1] for net in self.networks])

    @torch.no_grad()
    def _lstm_step(self, features: np.ndarray) -> torch.Tensor:
        """Every member's LSTM cell one step on, as a few batched torch ops (the streaming path:
        a loop over ten ``nn.LSTM`` calls costs ten times the per-call overhead at 40 Hz).
        Returns the hidden states (M, 1, H)."""
        if self._stack is None:
            self._stack = _stack(self.networks)
        w_ih, w_hh, bias = self._stack["lstm"]
        x = self._input(features).reshape(-1)
        if not self.state:
            zeros = torch.zeros((len(self.networks), w_hh.shape[-1]))
            self.state = [zeros, zeros.clone()]
        h, c = self.state
        gates = w_ih @ x + (w_hh @ h.unsqueeze(-1)).squeeze(-1) + bias
        i, f, g, o = gates.chunk(4, dim=-1)  # nn.LSTM's gate order
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        self.state = [h, c]
        return h.unsqueeze(1)

    @torch.no_grad()
    def step(self, features: np.ndarray) -> dict[str, np.ndarray]:
        """One step of streaming inference (the LSTM state carries over); values of shape (1,).

        The same numbers as :meth:`predict_sequence` over the steps so far (to float32
        rounding; tested)."""
        h = self._lstm_step(features)
        if self.kind == "axangnet":
            fc_w, fc_b, out_w, out_b = self._stack["heads"]
            hidden = torch.relu(torch.baddbmm(fc_b, h, fc_w.transpose(1, 2)))
            out = torch.baddbmm(out_b, hidden, out_w.transpose(1, 2))  # (M, 1, 2)
            return self._outputs([(out[m : m + 1],) for m in range(out.shape[0])])
        fc_w, fc_b = self._stack["heads"]
        theta = torch.baddbmm(fc_b, h, fc_w.transpose(1, 2))[0:1]
        quat, gap = quaternion_layer(theta)
        return self._outputs([(quat, gap)])

    def _outputs(self, results: list[Any]) -> dict[str, np.ndarray]:
        if self.kind == "axangnet":
            sincos = np.stack([r[0][0].numpy().astype(float) for r in results])  # (M, T, 2)
            thetas = np.arctan2(sincos[..., 0], sincos[..., 1])
            theta, std = circular_stats(thetas, axis=0)
            return {
                "theta_rad": theta,
                "theta_std_rad": std * self.std_scale,
                "member_theta_rad": thetas,
            }
        quat = results[0][0][0].numpy().astype(float)
        gap = results[0][1][0].numpy().astype(float)
        quat = quat * np.where(quat[:, 3:4] < 0.0, -1.0, 1.0)
        return {"quat": quat, "eigen_gap": gap}

    def _mc_heads(self, h: torch.Tensor, samples: int, generator: torch.Generator):
        net = self.networks[0]
        hidden = torch.relu(net.fc(h))
        p = net.dropout.p
        thetas = []
        for _ in range(samples):
            mask = (torch.rand(hidden.shape, generator=generator) >= p).float() / (1.0 - p)
            out = net.out(hidden * mask)[0].numpy().astype(float)
            thetas.append(np.arctan2(out[:, 0], out[:, 1]))
        theta, std = circular_stats(np.stack(thetas), axis=0)
        return {"theta_rad": theta, "theta_std_rad": std}

    @torch.no_grad()
    def mc_dropout(self, features: np.ndarray, samples: int, seed: int) -> dict[str, np.ndarray]:
        """AxangNet's alternative uncertainty (section 3.5.2): dropout left on at inference,
        ``samples`` passes of the first member (its LSTM is deterministic; the masks fall on the
        fully connected layer); the same mean/std as the ensemble's, over the passes."""
        self._check_mc()
        h, _ = self.networks[0].lstm(self._input(features))
        return self._mc_heads(h, samples, torch.Generator().manual_seed(int(seed)))

    @torch.no_grad()
    def mc_dropout_step(
        self, features: np.ndarray, samples: int, generator: torch.Generator
    ) -> dict[str, np.ndarray]:
        """One streaming step of :meth:`mc_dropout` (the first member's LSTM state carries)."""
        self._check_mc()
        return self._mc_heads(self._lstm_step(features)[0:1], samples, generator)

    def _check_mc(self) -> None:
        if self.kind != "axangnet":
            raise ModelError(f"{self.path}: MC-dropout is AxangNet's; this model is {self.kind}")


def _stack(networks: list[nn.Module]) -> dict[str, Any]:
    """The members' weights stacked along a first axis, for :meth:`LoadedModel._lstm_step`."""

    def stacked(get: Any) -> torch.Tensor:
        return torch.stack([get(n).detach() for n in networks])

    lstm = (
        stacked(lambda n: n.lstm.weight_ih_l0),
        stacked(lambda n: n.lstm.weight_hh_l0),
        stacked(lambda n: n.lstm.bias_ih_l0 + n.lstm.bias_hh_l0),
    )
    if isinstance(networks[0], AxangNet):
        heads = (
            stacked(lambda n: n.fc.weight),
            stacked(lambda n: n.fc.bias).unsqueeze(1),
            stacked(lambda n: n.out.weight),
            stacked(lambda n: n.out.bias).unsqueeze(1),
        )
    else:
        heads = (stacked(lambda n: n.fc.weight), stacked(lambda n: n.fc.bias).unsqueeze(1))
    return {"lstm": lstm, "heads": heads}


def build_network(kind: str, architecture: Mapping[str, Any]) -> nn.Module:
    if kind == "axangnet":
        return AxangNet(
            len(AXANGNET_FEATURES),
            int(architecture["hidden"]),
            int(architecture["fc"]),
            float(architecture["dropout"]),
        )
    return QuatNet3D(
        len(QUATNET3D_FEATURES), int(architecture["hidden"]), float(architecture["dropout"])
    )


def save_model(
    path: str | Path, kind: str, networks: list[nn.Module], metadata: Mapping[str, Any]
) -> tuple[Path, Path]:
    """Write ``path`` (``.pt``) and its ``.json`` metadata; returns both paths."""
    path = Path(path).with_suffix(".pt")
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"members": [net.state_dict() for net in networks]}, path)
    meta = {"format": MODEL_FORMAT, "kind": kind, **dict(metadata)}
    meta["features"] = list(FEATURES[kind])
    meta["outputs"] = list(OUTPUTS[kind])
    meta["members"] = len(networks)
    meta_path = path.with_suffix(".json")
    meta_path.write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    return path, meta_path


def resolve_model_path(name_or_path: str | Path) -> Path:
    """``axangnet`` / ``quatnet3d`` (and any other name of a file in the shipped models' folder,
    such as ``realistic-axangnet``) name the shipped models; anything else is a path."""
    text = str(name_or_path)
    if text in KINDS or ("/" not in text and (MODELS_DIR / f"{text}.pt").is_file()):
        return MODELS_DIR / f"{text}.pt"
    return Path(text).with_suffix(".pt")


def load_model(name_or_path: str | Path) -> LoadedModel:
    """Read a model and its metadata; ModelError when missing or when its layout differs."""
    path = resolve_model_path(name_or_path)
    meta_path = path.with_suffix(".json")
    try:
        metadata = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ModelError(
            f"{meta_path}: expected model metadata written by twin train ({exc})"
        ) from None
    kind = metadata.get("kind")
    if metadata.get("format") != MODEL_FORMAT or kind not in KINDS:
        raise ModelError(
            f"{meta_path}: expected format {MODEL_FORMAT!r} and kind in {', '.join(KINDS)}, "
            f"got {metadata.get('format')!r} / {kind!r}"
        )
    if tuple(metadata.get("features", ())) != FEATURES[kind]:
        raise ModelError(
            f"{meta_path}: its features {metadata.get('features')} are not this code's "
            f"{list(FEATURES[kind])}; retrain with twin train {kind}"
        )
    scaling = Scaling(tuple(metadata["scaling"]["offset"]), tuple(metadata["scaling"]["scale"]))
    if len(scaling.offset) != len(FEATURES[kind]) or len(scaling.scale) != len(FEATURES[kind]):
        raise ModelError(f"{meta_path}: scaling has the wrong length for {kind}")
    try:
        weights = torch.load(path, weights_only=True)
    except (OSError, RuntimeError) as exc:
        raise ModelError(f"{path}: cannot read the weights ({exc})") from None
    networks = []
    for state in weights["members"]:
        net = build_network(kind, metadata["architecture"])
        try:
            net.load_state_dict(state)
        except RuntimeError as exc:
            raise ModelError(f"{path}: weights do not fit the architecture ({exc})") from None
        net.eval()
        networks.append(net)
    return LoadedModel(kind, metadata, scaling, networks, path)
