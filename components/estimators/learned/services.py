"""The learned estimators as bus services (seed Fig 3.13): AxangNet (5DOF, or 3DOF through
eq 3.4's axis) and QuatNet3D (3DOF). Same input ports and the same ``estimated_tip2em`` output as
:class:`~components.estimators.TipEKF`, so the controller and the monitors do not change.

Inference is streaming: one LSTM step per 40 Hz tick, the state carried from tick to tick, fed
only in ``active_phases`` (the warm-up at rest and the steer, as the dataset's rows). A service's
``step`` runs in :class:`twin.bus.service_host.ServiceHost`'s own loop, never in a zenoh callback
(the callbacks only queue), so torch never runs on a zenoh thread.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from components.estimators.baselines import (
    AXIS_PARAMETERS,
    INPUTS,
    _AxisRollEstimator,
    pose_from_axis_and_roll,
)
from components.estimators.learned.features import axangnet_features, quatnet3d_features
from components.estimators.learned.models import LoadedModel, load_model
from components.rotations import POSE_FIELDS, POSE_IDENTITY, join_pose, split_pose
from components.tracking.aurora import AXIS_FIELDS
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

ACTIVE = ParamSpec(
    "active_phases", ["warmup", "steer"], "names", "", "phases in which the network is fed"
)


def _load(name: str, path: str, kind: str) -> LoadedModel:
    import torch

    # One intra-op thread: a step is a few tiny matmuls, and extra OpenMP threads only spin
    # against the master and the other services on a small machine (a 5 s deadline was missed
    # with the default two on a loaded 2-core host).
    torch.set_num_threads(1)
    model = load_model(path)
    if model.kind != kind:
        raise ValueError(f"{name}.model: expected a {kind} model, got {model.kind} ({path})")
    return model


def _model_parameter(default: str) -> ParamSpec:
    return ParamSpec(
        "model", default, "str", "", f"shipped model name ({default}) or a .pt path (cwd-relative)"
    )


class AxangNetEstimator(_AxisRollEstimator):
    """AxangNet (section 3.5): the tip roll from the axis, the position and the base roll.

    Orientation ``quat_from_z_axis(axis) (x) rot_z(theta)`` with ``theta`` the network's roll
    (the ensemble's circular mean), the axis measured (5DOF) or eq 3.4's chord (3DOF, ``axis_source:
    finite_difference``, the seed's FD method), the position the latest measurement.

    Inputs
    ------
    measured_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Tracker measurement (its axis for ``measured``, its positions for eq 3.4).
    status : TrackerStatus (rms_mm, visible, dof)
        Samples with ``visible == 0`` are skipped (position and axis held).
    insertion_mm : Scalar (insertion_mm,)
        Commanded cumulative insertion, mm (gates the FD axis).
    base_roll_rad : Scalar (roll_rad,)
        Commanded cumulative base roll alpha, rad.

    Outputs
    -------
    estimated_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The estimated tip pose, EM frame.
    axis : Axis (x, y, z)
        The axis used, EM frame.
    uncertainty : RollUncertainty (roll_deg, roll_std_deg)
        The estimated roll theta and its std: the spread of the ensemble members (or of the
        MC-dropout passes); the 2-sigma band is ``roll_deg +- 2 roll_std_deg``. 0 std for a
        single network without MC-dropout.

    Rate
    ----
    40 Hz (25 ms, set by the scenario), the rate the network was trained at.

    Parameters
    ----------
    model : str
        ``axangnet`` (the shipped ensemble) or the path of a ``twin train`` model.
    uncertainty : str
        ``ensemble`` (every member, default) or ``mc_dropout`` (the first member, dropout kept
        on, ``mc_samples`` passes).
    mc_samples : int
        MC-dropout passes per step (default 20).
    active_phases : list of str
        Phases in which the network is fed (default warmup, steer: the dataset's rows).
    axis_source, window, min_window_insertion_mm, initial_axis
        As :class:`~components.estimators.FiniteDifferenceAxis`.
    """

    OUTPUTS = (
        PortSpec("estimated_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "estimated tip pose"),
        PortSpec("axis", AXIS_FIELDS, "Axis", (0.0, 0.0, 1.0), "axis used, EM frame"),
        PortSpec(
            "uncertainty",
            ("roll_deg", "roll_std_deg"),
            "RollUncertainty",
            None,
            "estimated roll and its std, deg",
        ),
    )
    PARAMETERS = (
        _model_parameter("axangnet"),
        ParamSpec(
            "uncertainty",
            "ensemble",
            "str",
            "",
            "ensemble or mc_dropout",
            choices=("ensemble", "mc_dropout"),
        ),
        ParamSpec("mc_samples", 20, "int", "", "MC-dropout passes per step", minimum=2),
        ACTIVE,
        *(p for p in AXIS_PARAMETERS if p.name != "roll_offset_deg"),
    )

    STATIC = ("model", "_mc_rng")  # the network; its LSTM state and the MC generator apart

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.model = _load(name, self.params["model"], "axangnet")
        self._mc_rng = None

    def save_state(self) -> dict[str, Any]:
        """The attributes, the LSTM state and the MC-dropout generator's state."""
        from twin.core.state import encode

        mc = self._mc_rng.get_state().numpy() if self._mc_rng is not None else None
        return {
            "attributes": super().save_state(),
            "lstm": encode(self.model.stream_state(), f"{self.name} lstm"),
            "mc_rng": encode(mc, f"{self.name} mc_rng"),
        }

    def restore_state(self, state: Mapping[str, Any]) -> None:
        import torch

        from twin.core.state import decode, parts

        attributes, lstm, mc = parts(state, ("attributes", "lstm", "mc_rng"), self.name)
        super().restore_state(attributes)
        self.model.restore_stream_state(decode(lstm, f"{self.name} lstm"))
        mc_state = decode(mc, f"{self.name} mc_rng")
        if mc_state is not None:
            self._mc_rng = torch.Generator()
            self._mc_rng.set_state(torch.from_numpy(np.asarray(mc_state, dtype=np.uint8)))

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self._reset()
        self.model.reset()
        import torch

        self._mc_rng = torch.Generator().manual_seed(int(self.ctx.rng.integers(2**31)))
        return {}

    def _roll(self, features: np.ndarray) -> tuple[float, float]:
        if self.params["uncertainty"] == "ensemble":
            out = self.model.step(features)
            return float(out["theta_rad"][0]), float(out["theta_std_rad"][0])
        out = self.model.mc_dropout_step(features, self.params["mc_samples"], self._mc_rng)
        return float(out["theta_rad"][0]), float(out["theta_std_rad"][0])

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        base_roll = float(np.asarray(inputs["base_roll_rad"]).reshape(-1)[0])
        insertion = float(np.asarray(inputs["insertion_mm"]).reshape(-1)[0])
        if np.asarray(inputs["status"])[1] != 0.0:
            position, quat = split_pose(np.asarray(inputs["measured_tip2em"], dtype=float))
            self.position = position.copy()
            self._update_axis(position, quat, insertion)
        theta, std = 0.0, 0.0
        if self.ctx.phase in self.params["active_phases"]:
            theta, std = self._roll(axangnet_features(self.position, self.axis, base_roll))
        pose = pose_from_axis_and_roll(self.position, self.axis, theta)
        return {
            "estimated_tip2em": pose,
            "axis": self.axis,
            "uncertainty": [math.degrees(theta), math.degrees(std)],
        }


class QuatNet3DEstimator(Component):
    """QuatNet3D (section 3.7): the whole tip orientation from 3DOF positions and the base roll.

    Inputs
    ------
    measured_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Tracker measurement; only its position is read (a 3DOF sensor).
    status : TrackerStatus (rms_mm, visible, dof)
        Samples with ``visible == 0`` are skipped (position held).
    insertion_mm : Scalar (insertion_mm,)
        Not used (the common estimator interface).
    base_roll_rad : Scalar (roll_rad,)
        Commanded cumulative base roll alpha, rad.

    Outputs
    -------
    estimated_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        Latest measured position and the network's quaternion (``qw >= 0``), EM frame.
    confidence : EigenGap (eigen_gap,)
        ``lambda_2 - lambda_1`` of ``A(theta)`` (section 5.2): small when the network is unsure
        (out of distribution); 0 before the network is fed.

    Rate
    ----
    40 Hz (25 ms, set by the scenario).

    Parameters
    ----------
    model : str
        ``quatnet3d`` (the shipped model) or the path of a ``twin train`` model.
    active_phases : list of str
        Phases in which the network is fed (default warmup, steer; the warm-up of 50 steps at
        rest lets the estimate converge before the controller moves, section 3.7.1).
    """

    INPUTS = INPUTS
    OUTPUTS = (
        PortSpec("estimated_tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "estimated tip pose"),
        PortSpec("confidence", ("eigen_gap",), "EigenGap", None, "eigen-gap of A(theta)"),
    )
    PARAMETERS = (_model_parameter("quatnet3d"), ACTIVE)

    STATIC = ("model",)  # the network; its LSTM state is saved apart

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.model = _load(name, self.params["model"], "quatnet3d")
        self.position = np.zeros(3)
        self.quat = np.array(POSE_IDENTITY[3:])

    def save_state(self) -> dict[str, Any]:
        """The attributes and the LSTM state."""
        from twin.core.state import encode

        lstm = encode(self.model.stream_state(), f"{self.name} lstm")
        return {"attributes": super().save_state(), "lstm": lstm}

    def restore_state(self, state: Mapping[str, Any]) -> None:
        from twin.core.state import decode, parts

        attributes, lstm = parts(state, ("attributes", "lstm"), self.name)
        super().restore_state(attributes)
        self.model.restore_stream_state(decode(lstm, f"{self.name} lstm"))

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.model.reset()
        self.position = np.zeros(3)
        self.quat = np.array(POSE_IDENTITY[3:])
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        if np.asarray(inputs["status"])[1] != 0.0:
            self.position = np.asarray(inputs["measured_tip2em"], dtype=float)[:3].copy()
        gap = 0.0
        if self.ctx.phase in self.params["active_phases"]:
            base_roll = float(np.asarray(inputs["base_roll_rad"]).reshape(-1)[0])
            out = self.model.step(quatnet3d_features(self.position, base_roll))
            self.quat, gap = out["quat"][0], float(out["eigen_gap"][0])
        return {"estimated_tip2em": join_pose(self.position, self.quat), "confidence": [gap]}
