"""Vessels as signals: the true ones in tissue, the clearance the steered needle kept from them.

A set of vessels (capsules, :class:`~components.planning.anatomy.Capsules`) travels on a port of
:data:`VESSEL_SLOTS` slots, 7 values each (the segment's ends and the radius, mm); an unused slot
has a NaN radius. The truth places the vessels in tissue (:class:`VesselAnatomy`), the tissue
carries them (``components.lung.tissue.TissueCoupling.vessels2em``), the CT sees them
(``components.registration.stage.RegistrationMeasurements``), the registration maps them into EM
for the planner, and :class:`ClearanceMonitor` scores the steered tip against the true, moving
ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from components.planning.anatomy import Capsules
from components.planning.planner import NeedleLimits, NeedlePlanner, PlannerConfig
from components.rotations import POINT_FIELDS, POSE_FIELDS, POSE_IDENTITY
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec

VESSEL_SLOTS = 4
"""Vessels a vessel port carries at most."""
VESSEL_FIELDS: tuple[str, ...] = tuple(
    f"v{i}_{name}"
    for i in range(VESSEL_SLOTS)
    for name in ("ax_mm", "ay_mm", "az_mm", "bx_mm", "by_mm", "bz_mm", "r_mm")
)
NO_VESSELS: tuple[float, ...] = tuple(math.nan for _ in range(VESSEL_SLOTS) for _ in range(7))
EMPTY = Capsules(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), ())


def vessels_to_vector(capsules: Capsules) -> np.ndarray:
    """A vessel port's value (``7 * VESSEL_SLOTS``,) from at most :data:`VESSEL_SLOTS` capsules."""
    if len(capsules) > VESSEL_SLOTS:
        raise ValueError(f"Expected at most {VESSEL_SLOTS} vessels, got {len(capsules)}")
    out = np.full((VESSEL_SLOTS, 7), np.nan)
    for i in range(len(capsules)):
        out[i, 0:3] = capsules.starts[i]
        out[i, 3:6] = capsules.ends[i]
        out[i, 6] = capsules.radii[i]
    return out.reshape(-1)


def vessels_from_vector(value: Sequence[float]) -> Capsules:
    """The capsules of a vessel port's value (slots with a NaN radius are empty)."""
    rows = np.asarray(value, dtype=float).reshape(VESSEL_SLOTS, 7)
    used = rows[np.isfinite(rows[:, 6])]
    return Capsules(
        used[:, 0:3].copy(), used[:, 3:6].copy(), used[:, 6].copy(), ("vessel",) * len(used)
    )


def map_vessels(
    value: Sequence[float], points_map: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """A vessel port's value with every segment end mapped by ``points_map`` ((N, 3) -> (N, 3))."""
    rows = np.asarray(value, dtype=float).reshape(VESSEL_SLOTS, 7).copy()
    used = np.isfinite(rows[:, 6])
    if np.any(used):
        ends = np.vstack([rows[used, 0:3], rows[used, 3:6]])
        mapped = np.asarray(points_map(ends), dtype=float)
        n = int(np.sum(used))
        rows[used, 0:3] = mapped[:n]
        rows[used, 3:6] = mapped[n:]
    return rows.reshape(-1)


def _perpendicular_pair(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def crossing_vessels(
    rng: np.random.Generator,
    start_mm: np.ndarray,
    target_mm: np.ndarray,
    n: int,
    radius_range_mm: Sequence[float],
    crossing_gap_mm: float,
    keep_clear_mm: float,
    length_mm: float = 40.0,
) -> Capsules:
    """``n`` straight vessels across the segment ``start -> target``.

    Each crosses at a random depth, perpendicular to the segment, its surface ``0 -
    crossing_gap_mm`` from it, so a straight needle aimed at the target would not keep a plan's
    clearance from it; none comes within ``keep_clear_mm`` of the start or the target.
    """
    chord = np.asarray(target_mm, dtype=float) - np.asarray(start_mm, dtype=float)
    distance = float(np.linalg.norm(chord))
    axis = chord / distance
    u, v = _perpendicular_pair(axis)
    starts, ends, radii = [], [], []
    for _ in range(n):
        radius = float(rng.uniform(*radius_range_mm))
        lo = keep_clear_mm + radius
        hi = distance - keep_clear_mm - radius
        if hi <= lo:
            break
        depth = float(rng.uniform(lo, hi))
        side = float(rng.uniform(0.0, 2.0 * math.pi))
        offset_dir = math.cos(side) * u + math.sin(side) * v
        # the vessel runs perpendicular to both the segment and its offset direction
        run = np.cross(axis, offset_dir)
        centre = start_mm + depth * axis + (radius + rng.uniform(0.0, crossing_gap_mm)) * offset_dir
        starts.append(centre - 0.5 * length_mm * run)
        ends.append(centre + 0.5 * length_mm * run)
        radii.append(radius)
    return Capsules(
        np.array(starts).reshape(-1, 3),
        np.array(ends).reshape(-1, 3),
        np.array(radii),
        ("vessel",) * len(radii),
    )


SCENES_PER_COUNT = 4
"""Scenes drawn with one number of vessels before trying one vessel fewer."""


class VesselAnatomy(Component):
    """The true vessels near the target, fixed in tissue (a truth model).

    At initialize, with ``ctx.rng`` only, it places ``n_vessels`` vessels (capsules of radius
    ``vessel_radius_mm``) across the straight segment from the needle's nominal launch point to
    the target (:func:`crossing_vessels`), in the tissue frame. This is the experiment's design
    (the seed's targets were chosen so that a plan exists): a scene is kept only if
    :class:`~components.planning.planner.NeedlePlanner` finds a plan in it from the nominal launch
    pose; otherwise another is drawn, with one vessel fewer after every 4 such scenes (a short or
    nearly straight path has no room to pass some vessels). The robot never reads this
    component: the CT sees the vessels, the registration maps them, the planner plans around
    what it was told.

    Inputs
    ------
    target : Point (x_mm, y_mm, z_mm), optional
        The target in tissue, mm (a seeded ``TargetSource``), read at initialize from the
        producer's initial value; unconnected or NaN: ``target_mm``.

    Outputs
    -------
    vessels : Vessels (VESSEL_FIELDS)
        The vessels in the tissue frame (their positions at the CT's volume), mm. Truth.

    Rate
    ----
    Any (the output is constant); the scenario sets 25 ms.

    Parameters
    ----------
    n_vessels : int
        Vessels crossing the straight path (default 2, at most 4).
    vessel_radius_mm : list of 2 floats
        Range of vessel radii, mm (default [1, 2]).
    crossing_gap_mm : float
        Largest distance of a vessel's surface from the straight segment, mm (default 1.5).
    keep_clear_mm : float
        No vessel within this distance of the launch point or the target, mm (default 8).
    launch_pose : list of 7 floats
        The needle's nominal launch pose in tissue (default: the origin along +z, the needle
        FMU's start).
    target_mm : list of 3 floats
        The target when the input is unconnected, mm.
    min_radius_mm, max_insertion_mm, needle_radius_mm, margin_mm, max_iterations :
        The feasibility check's needle and planner (defaults 100 mm, 100 mm, 0.6 mm, 2 mm,
        1500 iterations).
    """

    ROLE = "model"
    INPUTS = (
        PortSpec(
            "target",
            POINT_FIELDS,
            "Point",
            (math.nan,) * 3,
            "target in tissue (NaN: target_mm)",
            nan_means_unknown=True,
        ),
    )
    OUTPUTS = (
        PortSpec(
            "vessels",
            VESSEL_FIELDS,
            "Vessels",
            NO_VESSELS,
            "true vessels, tissue frame",
            nan_means_unknown=True,
        ),
    )
    PARAMETERS = (
        ParamSpec("n_vessels", 2, "int", "", "crossing vessels", minimum=0),
        ParamSpec("vessel_radius_mm", [1.0, 2.0], "list", "mm", "vessel radius range", size=2),
        ParamSpec("crossing_gap_mm", 1.5, "float", "mm", "vessel surface to the chord", minimum=0),
        ParamSpec("keep_clear_mm", 8.0, "float", "mm", "clear of launch and target", minimum=0),
        ParamSpec("launch_pose", list(POSE_IDENTITY), "list", "mm", "nominal launch pose", size=7),
        ParamSpec("target_mm", [5.0, -4.0, 60.0], "list", "mm", "target if unconnected", size=3),
        ParamSpec("min_radius_mm", 100.0, "float", "mm", "needle radius of curvature"),
        ParamSpec("max_insertion_mm", 100.0, "float", "mm", "longest plan"),
        ParamSpec("needle_radius_mm", 0.6, "float", "mm", "needle radius", minimum=0.0),
        ParamSpec("margin_mm", 2.0, "float", "mm", "clearance margin", minimum=0.0),
        ParamSpec("max_iterations", 1500, "int", "", "RRT iterations per scene", minimum=1),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.capsules = EMPTY
        self.scenes_drawn = 0
        self._target = np.asarray(self.params["target_mm"], dtype=float)

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        problems = []
        lo, hi = params["vessel_radius_mm"]
        if not 0.0 < lo <= hi:
            problems.append(
                f"vessel_radius_mm: expected 0 < low <= high, got {params['vessel_radius_mm']!r}"
            )
        if params["n_vessels"] > VESSEL_SLOTS:
            problems.append(
                f"n_vessels: expected at most {VESSEL_SLOTS}, got {params['n_vessels']}"
            )
        return problems

    def set_initial_inputs(self, inputs: Mapping[str, np.ndarray]) -> None:
        target = np.asarray(inputs.get("target", ()), dtype=float)
        if target.shape == (3,) and np.all(np.isfinite(target)):
            self._target = target

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        p = self.params
        rng = self.ctx.rng
        launch = np.asarray(p["launch_pose"], dtype=float)
        limits = NeedleLimits(
            min_radius_mm=p["min_radius_mm"],
            max_insertion_mm=p["max_insertion_mm"],
            needle_radius_mm=p["needle_radius_mm"],
            margin_mm=p["margin_mm"],
        )
        n_vessels = p["n_vessels"]
        self.scenes_drawn = 0
        scene = EMPTY
        while n_vessels > 0:
            self.scenes_drawn += 1
            scene = crossing_vessels(
                rng,
                launch[:3],
                self._target,
                n_vessels,
                p["vessel_radius_mm"],
                p["crossing_gap_mm"],
                p["keep_clear_mm"],
            )
            planner = NeedlePlanner(
                scene.signed_distance, limits, PlannerConfig(max_iterations=p["max_iterations"])
            )
            if planner.plan(launch, self._target, rng).success:
                break
            if self.scenes_drawn % SCENES_PER_COUNT == 0:
                n_vessels -= 1
            scene = EMPTY
        self.capsules = scene
        return {"vessels": vessels_to_vector(scene)}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        return {}

    def metrics(self) -> dict[str, float]:
        """Vessels placed and scenes drawn to find one with a plan."""
        return {"vessels": float(len(self.capsules)), "scenes_drawn": float(self.scenes_drawn)}


class ClearanceMonitor(Component):
    """Scores the clearance the steered needle kept from the TRUE vessels (a scorer).

    Each step in ``active_phases``, the signed distance of the true tip from the nearest true
    vessel surface (the vessels as the tissue carries them now) minus the needle's radius; the
    steer's figure is the smallest over the run. Negative: the needle touched a vessel.

    Inputs
    ------
    tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        True tip pose, EM frame.
    vessels : Vessels (VESSEL_FIELDS)
        True vessels, EM frame (``tissue.vessels2em``).

    Outputs
    -------
    clearance_mm : Scalar (clearance_mm,)
        The tip's clearance now, mm (NaN without vessels).

    Rate
    ----
    That of the plant (4 ms), set by the scenario.

    Parameters
    ----------
    needle_radius_mm : float
        The needle's radius, mm (default 0.6).
    active_phases : list of str
        Phases scored (empty, the default: every phase).
    """

    ROLE = "scorer"
    INPUTS = (
        PortSpec("tip2em", POSE_FIELDS, "Pose", POSE_IDENTITY, "true tip pose, EM frame"),
        PortSpec(
            "vessels",
            VESSEL_FIELDS,
            "Vessels",
            NO_VESSELS,
            "true vessels, EM frame",
            nan_means_unknown=True,
        ),
    )
    OUTPUTS = (
        PortSpec(
            "clearance_mm",
            ("clearance_mm",),
            "Scalar",
            None,
            "tip clearance, mm",
            nan_means_unknown=True,
        ),
    )
    PARAMETERS = (
        ParamSpec("needle_radius_mm", 0.6, "float", "mm", "needle radius", minimum=0.0),
        ParamSpec("active_phases", [], "names", "", "phases scored"),
    )

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.min_clearance_mm = math.inf

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.min_clearance_mm = math.inf
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        capsules = vessels_from_vector(inputs["vessels"])
        if not len(capsules):
            return {"clearance_mm": [math.nan]}
        tip = np.asarray(inputs["tip2em"], dtype=float)[:3]
        clearance = float(capsules.signed_distance(tip)) - self.params["needle_radius_mm"]
        active = self.params["active_phases"]
        if not active or self.ctx.phase in active:
            self.min_clearance_mm = min(self.min_clearance_mm, clearance)
        return {"clearance_mm": [clearance]}

    def metrics(self) -> dict[str, float]:
        """The smallest clearance from the true vessels over the scored steps, and whether the
        needle touched one (NaN without vessels)."""
        if not math.isfinite(self.min_clearance_mm):
            return {"steered_min_clearance_mm": math.nan, "vessel_touched": math.nan}
        return {
            "steered_min_clearance_mm": self.min_clearance_mm,
            "vessel_touched": 1.0 if self.min_clearance_mm < 0.0 else 0.0,
        }
