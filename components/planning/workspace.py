"""The reachable workspace of a bevel-tip needle, and a source of targets sampled in it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from components.rotations import POINT_FIELDS
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec


def lateral_reach_mm(depth_mm: ArrayLike, bounding_radius_mm: float) -> np.ndarray:
    """Lateral distance reached at a depth by a circular arc tangent to +z at the origin.

    ``rho(z) = R - sqrt(R^2 - z^2)`` for ``0 <= z <= R``: the boundary of the workspace of a needle
    whose radius of curvature is at least ``R`` (the seed's "cone with bounding curvature of
    200 mm", section 3.8.1).
    """
    depth = np.asarray(depth_mm, dtype=float)
    radius = float(bounding_radius_mm)
    return radius - np.sqrt(radius**2 - depth**2)


def in_reachable_workspace(
    points_mm: ArrayLike,
    insertion_range_mm: Sequence[float] = (40.0, 75.0),
    bounding_radius_mm: float = 200.0,
) -> np.ndarray:
    """Whether point(s) (shape ``(..., 3)``, mm) lie in the trumpet-shaped reachable workspace."""
    points = np.asarray(points_mm, dtype=float)
    z = points[..., 2]
    rho = np.hypot(points[..., 0], points[..., 1])
    z_min, z_max = _checked_range(insertion_range_mm, bounding_radius_mm)
    inside_depth = (z >= z_min) & (z <= z_max)
    reach = lateral_reach_mm(np.clip(z, 0.0, z_max), bounding_radius_mm)
    return inside_depth & (rho <= reach)


def sample_reachable_target(
    rng: np.random.Generator,
    insertion_range_mm: Sequence[float] = (40.0, 75.0),
    bounding_radius_mm: float = 200.0,
) -> np.ndarray:
    """A target uniform in volume over the reachable workspace of a needle at the origin along +z.

    The workspace holds the points with depth ``z`` in ``insertion_range_mm`` and lateral distance
    ``rho <= R - sqrt(R^2 - z^2)`` (:func:`lateral_reach_mm`), a trumpet widening with depth.
    Rejection sampling from its bounding box keeps the density uniform in volume.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness (a component's ``ctx.rng``).
    insertion_range_mm : sequence of 2 floats
        Depth interval ``[z_min, z_max]``, mm, with ``0 <= z_min < z_max <= R``.
    bounding_radius_mm : float
        Bounding radius of curvature ``R``, mm.

    Returns
    -------
    ndarray, shape (3,)
        The target ``(x, y, z)`` in the needle's start frame, mm.

    Raises
    ------
    ValueError
        If the range or the radius are not as above.
    """
    z_min, z_max = _checked_range(insertion_range_mm, bounding_radius_mm)
    half_width = float(lateral_reach_mm(z_max, bounding_radius_mm))
    low = np.array([-half_width, -half_width, z_min])
    high = np.array([half_width, half_width, z_max])
    while True:
        point = rng.uniform(low, high)
        if in_reachable_workspace(point, (z_min, z_max), bounding_radius_mm):
            return point


def workspace_parameter_problems(params: Mapping[str, Any]) -> list[str]:
    """Problems of a component's ``insertion_mm`` and ``bounding_radius_mm`` parameters."""
    try:
        _checked_range(params["insertion_mm"], params["bounding_radius_mm"])
    except (TypeError, ValueError) as exc:
        return [f"insertion_mm: {exc}"]
    return []


def _checked_range(
    insertion_range_mm: Sequence[float], bounding_radius_mm: float
) -> tuple[float, float]:
    if len(insertion_range_mm) != 2:
        raise ValueError(
            f"Expected an insertion range [min, max] in mm, got {insertion_range_mm!r}"
        )
    z_min, z_max = (float(v) for v in insertion_range_mm)
    radius = float(bounding_radius_mm)
    if not radius > 0.0:
        raise ValueError(f"Expected a bounding radius > 0 mm, got {bounding_radius_mm!r}")
    if not 0.0 <= z_min < z_max <= radius:
        raise ValueError(
            f"Expected 0 <= min < max <= bounding radius ({radius} mm) for the insertion range, "
            f"got {list(insertion_range_mm)!r}"
        )
    return z_min, z_max


class TargetSource(Component):
    """The steer's target: a fixed point, or one sampled in the reachable workspace.

    The target is chosen once, in :meth:`initialize` (from ``ctx.rng`` in ``reachable_cone``
    mode), returned as the initial output so that it is known from the first instant, and
    repeated by every step.

    Outputs
    -------
    target : Point (x_mm, y_mm, z_mm)
        Target in the needle's start frame (the tracker frame of the plant), mm.

    Rate
    ----
    Any; the scenario sets 25 ms.

    Parameters
    ----------
    mode : str
        ``"point"`` (use ``point_mm``) or ``"reachable_cone"`` (sample uniformly in volume in the
        reachable workspace, :func:`sample_reachable_target`). Default ``"reachable_cone"``.
    point_mm : list of 3 floats
        The target in point mode, mm (default [0, 0, 60]).
    insertion_mm : list of 2 floats
        Depth interval of the workspace, mm (default [40, 75], seed section 3.8.1).
    bounding_radius_mm : float
        Bounding radius of curvature of the workspace, mm (default 200, seed section 3.8.1).
    """

    OUTPUTS = (PortSpec("target", POINT_FIELDS, "Point", None, "target point, mm"),)
    PARAMETERS = (
        ParamSpec(
            "mode",
            "reachable_cone",
            "str",
            "",
            "target choice",
            choices=("point", "reachable_cone"),
        ),
        ParamSpec("point_mm", [0.0, 0.0, 60.0], "list", "mm", "target in point mode", size=3),
        ParamSpec("insertion_mm", [40.0, 75.0], "list", "mm", "workspace depth interval", size=2),
        ParamSpec("bounding_radius_mm", 200.0, "float", "mm", "workspace bounding radius"),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.target_mm = np.asarray(self.params["point_mm"], dtype=float)

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        return workspace_parameter_problems(params)

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        if self.params["mode"] == "reachable_cone":
            self.target_mm = sample_reachable_target(
                self.ctx.rng, self.params["insertion_mm"], self.params["bounding_radius_mm"]
            )
        else:
            self.target_mm = np.asarray(self.params["point_mm"], dtype=float)
        return {"target": self.target_mm.copy()}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        return {"target": self.target_mm.copy()}

    def scene_shapes(self, frame: str) -> list[Any]:
        """The reachable workspace's boundary for 3D views (:mod:`twin.recording.foxglove`): rings
        at depths through the insertion range and eight meridians, in ``frame`` (the needle's
        start frame), mm."""
        from twin.recording.foxglove import Lines

        radius = float(self.params["bounding_radius_mm"])
        z_min, z_max = _checked_range(self.params["insertion_mm"], radius)
        depths = np.linspace(z_min, z_max, 5)
        angles = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
        color = (0.3, 0.7, 0.9, 0.6)
        shapes: list[Any] = []
        for i, z in enumerate(depths):
            rho = float(lateral_reach_mm(z, radius))
            ring = [[rho * np.cos(a), rho * np.sin(a), float(z)] for a in angles]
            shapes.append(Lines(f"workspace-ring-{i}", frame, ring, color, 0.3, loop=True))
        along = np.linspace(0.0, z_max, 30)
        for k, a in enumerate(angles[::6]):
            rho = lateral_reach_mm(along, radius)
            meridian = [
                [r * np.cos(a), r * np.sin(a), float(z)] for r, z in zip(rho, along, strict=True)
            ]
            shapes.append(Lines(f"workspace-meridian-{k}", frame, meridian, color, 0.2))
        return shapes

    def metrics(self) -> dict[str, float]:
        x, y, z = self.target_mm.tolist()
        return {"target_x_mm": x, "target_y_mm": y, "target_z_mm": z}
