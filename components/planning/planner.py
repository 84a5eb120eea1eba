"""Needle-stage planning: curvature-bounded arcs from the launch pose to the target.

Geometry. A needle whose radius of curvature is at least ``r`` (curvature ``kappa <= 1/r``)
leaves the launch pose along its ``z`` axis. The circle tangent to the unit direction ``t`` at
``p`` that passes through a point ``q`` is unique (the plane holding ``t`` and ``q - p``); with
``a = (q - p) . t`` (axial) and ``b = |q - p - a t|`` (lateral)::

    kappa = 2 b / (a^2 + b^2)          curvature of that circle
    phi   = 2 atan2(b, a)              angle turned (tangent-chord angle is half of it)
    s     = phi / kappa                arc length (s = a when b = 0, a > 0)

The *trumpet* (seed section 2.2.3) is the set of points with ``kappa <= 1/r`` and ``s <= L``
(maximum insertion ``L``): :func:`in_trumpet`, the generalisation to any launch pose of
:func:`components.planning.workspace.in_reachable_workspace` (``kappa <= 1/r`` is
``b <= r - sqrt(r^2 - a^2)``). With roll changes (several arcs) the curvature condition stays
necessary while ``L < pi r`` (no path can loop back into the circles of radius r tangent at the
start); the length condition is then sufficient, not necessary.
:func:`reachable_with_aiming` combines it with the aiming device.

Planner (:class:`NeedlePlanner`). The path is a sequence of constant-curvature arcs joined with
a continuous tangent; at each joint the needle rolls (about its axis) so that its bending
direction ``-y_tip`` (every needle model kind curves toward ``-y``) points where the next arc
turns, as the piece-wise sliding-mode controller does between its 10 mm segments. Steps:

1. Greedy waypoint following (:meth:`NeedlePlanner.follow_waypoints`): from the current pose,
   the arc to the farthest waypoint that is curvature-feasible and collision-free; the target
   is the last waypoint. With no waypoints it is the single-arc plan; in replanning the
   previous trajectory's joints are the waypoints, so a small launch error usually costs
   a few arc checks.
2. Otherwise an RRT over arcs of at most ``step_mm`` (10 mm: the piece-wise SMC's segment):
   the nearest node is the one with the shortest feasible tangent arc to the sample (else, with
   none feasible, the one best aligned with it, steered at full curvature); every new node tries
   the single arc to the target.
3. The RRT path is shortened by step 1 with its nodes as waypoints.

Collision checking. The obstacle field ``clearance(points)`` must be a signed distance bound
that is 1-Lipschitz (as :class:`components.planning.anatomy.Capsules`). Arcs are sampled at most
``check_step_mm`` (``h``) apart and every sample must clear ``needle_radius + margin + h/2``:
a point between two samples is within ``h/2`` of one of them, so the whole arc clears
``needle_radius + margin``. Each returned trajectory is checked again, densely, by
:func:`check_trajectory` before it is returned.

Randomness comes only from the ``rng`` passed in; no time limit cuts the search (the iteration
limit does), so a plan repeats exactly; the wall time is measured and reported, not used.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from components.planning.aiming import AimCommand, AimingDevice, aim_at_point, launch_pose
from components.rotations import (
    join_pose,
    point_in_frame,
    quat_about_z,
    quat_conjugate,
    quat_from_z_axis,
    quat_multiply,
    quat_z_axis,
    rotate_vector,
    split_pose,
)

ClearanceFn = Callable[[np.ndarray], np.ndarray]
"""Signed distance (mm) of points (shape ``(n, 3)``) to the nearest obstacle, shape ``(n,)``."""


@dataclass(frozen=True)
class NeedleLimits:
    """What the needle can do and how far it must stay from obstacles.

    Parameters
    ----------
    min_radius_mm : float
        Smallest radius of curvature, mm (default 110: the flexure prototype's kinked-tip fit,
        seed chapter 4; the gelatin workspace of section 3.8.1 uses 200).
    max_insertion_mm : float
        Largest insertion (arc length) from the launch pose, mm (default 100).
    needle_radius_mm : float
        Outer radius of the needle, mm (default 0.6).
    margin_mm : float
        Extra clearance kept from every obstacle's surface, mm (default 1).
    """

    min_radius_mm: float = 110.0
    max_insertion_mm: float = 100.0
    needle_radius_mm: float = 0.6
    margin_mm: float = 1.0

    def __post_init__(self) -> None:
        for name in ("min_radius_mm", "max_insertion_mm"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"Expected {name} > 0, got {getattr(self, name)!r}")
        for name in ("needle_radius_mm", "margin_mm"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"Expected {name} >= 0, got {getattr(self, name)!r}")

    @property
    def max_curvature_per_mm(self) -> float:
        return 1.0 / self.min_radius_mm

    @property
    def required_clearance_mm(self) -> float:
        return self.needle_radius_mm + self.margin_mm


@dataclass(frozen=True)
class TangentArcs:
    """Circles tangent to ``t`` at ``p`` through points ``q`` (module docstring), shape ``(n,)``.

    Attributes
    ----------
    curvature_per_mm, length_mm, axial_mm : ndarray, shape (n,)
        ``kappa``, ``s`` and ``a``; ``s`` is ``inf`` for a point straight behind.
    normal : ndarray, shape (n, 3)
        Unit direction from ``p`` toward the circle's centre (zero for a straight arc).
    """

    curvature_per_mm: np.ndarray
    length_mm: np.ndarray
    axial_mm: np.ndarray
    normal: np.ndarray


def tangent_arcs(position_mm: ArrayLike, tangent: ArrayLike, point_mm: ArrayLike) -> TangentArcs:
    """The arcs from poses (``position``, unit ``tangent``) to points; all broadcast to (n, 3)."""
    p, t, q = np.broadcast_arrays(
        np.atleast_2d(np.asarray(position_mm, dtype=float)),
        np.atleast_2d(np.asarray(tangent, dtype=float)),
        np.atleast_2d(np.asarray(point_mm, dtype=float)),
    )
    d = q - p
    axial = np.einsum("ij,ij->i", d, t)
    lateral_vec = d - axial[:, None] * t
    lateral = np.linalg.norm(lateral_vec, axis=1)
    straight = lateral <= 1e-9 * np.maximum(1.0, np.abs(axial))
    chord2 = axial**2 + lateral**2
    curvature = np.where(straight, 0.0, 2.0 * lateral / np.where(chord2 > 0.0, chord2, 1.0))
    angle = 2.0 * np.arctan2(lateral, axial)
    with np.errstate(divide="ignore", invalid="ignore"):
        length = np.where(straight, np.where(axial >= 0.0, axial, np.inf), angle / curvature)
    normal = np.where(
        straight[:, None], 0.0, lateral_vec / np.where(straight, 1.0, lateral)[:, None]
    )
    return TangentArcs(curvature, length, axial, normal)


def in_trumpet(
    launch2world: ArrayLike,
    points_mm: ArrayLike,
    min_radius_mm: float,
    max_insertion_mm: float,
) -> np.ndarray:
    """Whether points (shape ``(..., 3)``) lie in the trumpet of a needle at a launch pose.

    A point is reachable when the circular arc tangent to the launch axis through it has radius
    ``>= min_radius_mm`` and arc length ``<= max_insertion_mm`` (module docstring).

    Parameters
    ----------
    launch2world : array_like, shape (7,)
        Launch pose; its ``z`` axis is the launch direction.
    points_mm : array_like, shape (..., 3)
        Points in the world frame, mm.

    Returns
    -------
    ndarray of bool, shape (...)
    """
    position, quat = split_pose(launch2world)
    points = np.asarray(points_mm, dtype=float)
    arcs = tangent_arcs(position, quat_z_axis(quat), points.reshape(-1, 3))
    ok = (arcs.curvature_per_mm <= 1.0 / min_radius_mm * (1.0 + 1e-12)) & (
        arcs.length_mm <= max_insertion_mm
    )
    return ok.reshape(points.shape[:-1])


def arc_samples(
    position_mm: np.ndarray,
    tangent: np.ndarray,
    normal: np.ndarray,
    curvature_per_mm: float,
    arc_length_mm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and tangents (shapes ``(n, 3)``) at arc lengths ``s`` (shape ``(n,)``) of an arc.

    ``p(s) = p + sin(k s)/k t + (1 - cos(k s))/k n``, the straight line when ``k = 0``.
    """
    s = np.asarray(arc_length_mm, dtype=float)[:, None]
    k = float(curvature_per_mm)
    if k == 0.0:
        return position_mm + s * tangent, np.broadcast_to(tangent, (len(s), 3)).copy()
    angle = k * s
    positions = position_mm + np.sin(angle) / k * tangent + (1.0 - np.cos(angle)) / k * normal
    tangents = np.cos(angle) * tangent + np.sin(angle) * normal
    return positions, tangents


@dataclass(frozen=True)
class ArcSegment:
    """One constant-curvature piece of a trajectory, for the controller.

    Attributes
    ----------
    start_pose : ndarray, shape (7,)
        Tip frame at the segment's start (world frame): ``z`` the tangent, ``-y`` the bending
        direction (toward the centre of curvature).
    length_mm : float
        Arc length of the segment, mm.
    curvature_per_mm : float
        Curvature, 1/mm (0: straight).
    roll_rad : float
        Roll about the tangent from the previous segment's end frame (the launch frame for the
        first) to this segment's start frame, rad, in ``(-pi, pi]``.
    start_arc_length_mm : float
        Arc length from the launch pose to the segment's start, mm.
    """

    start_pose: np.ndarray
    length_mm: float
    curvature_per_mm: float
    roll_rad: float
    start_arc_length_mm: float

    def pose_at(self, arc_length_mm: ArrayLike) -> np.ndarray:
        """Tip pose(s) (shape ``(n, 7)``) at arc length(s) measured from the segment's start.

        ``q(s) = q_0 (x) R_x(k s)`` (rotating about ``+x`` turns ``z`` toward ``-y``) and
        ``p(s) = p_0 + R(q_0) [0, -(1 - cos(k s))/k, sin(k s)/k]``.
        """
        s = np.atleast_1d(np.asarray(arc_length_mm, dtype=float))
        p0, q0 = split_pose(self.start_pose)
        k = self.curvature_per_mm
        half = 0.5 * k * s
        q_bend = np.stack([np.sin(half), 0 * s, 0 * s, np.cos(half)], axis=-1)
        quats = quat_multiply(q0, q_bend)
        if k == 0.0:
            local = np.stack([0 * s, 0 * s, s], axis=-1)
        else:
            local = np.stack([0 * s, -(1.0 - np.cos(k * s)) / k, np.sin(k * s) / k], axis=-1)
        return join_pose(p0 + rotate_vector(q0, local), quats)


@dataclass(frozen=True)
class Trajectory:
    """A planned needle path from the launch pose to the target.

    Attributes
    ----------
    poses : ndarray, shape (N, 7)
        Tip poses, densely sampled (at most ``output_step_mm`` apart, and at every joint).
    arc_length_mm : ndarray, shape (N,)
        Arc length of each pose from the launch pose, mm (starts at 0).
    segments : tuple of ArcSegment
        The constant-curvature pieces, in order.
    min_clearance_mm : float
        Smallest obstacle clearance of the sampled positions, mm.
    """

    poses: np.ndarray
    arc_length_mm: np.ndarray
    segments: tuple[ArcSegment, ...]
    min_clearance_mm: float

    @property
    def length_mm(self) -> float:
        return float(self.arc_length_mm[-1])

    @property
    def positions_mm(self) -> np.ndarray:
        return self.poses[:, :3]

    @property
    def max_curvature_per_mm(self) -> float:
        return max((seg.curvature_per_mm for seg in self.segments), default=0.0)


@dataclass(frozen=True)
class PlanResult:
    """The outcome of one planning query.

    Attributes
    ----------
    success : bool
    trajectory : Trajectory or None
        The plan (None on failure).
    reason : str
        Why it failed ("" on success).
    planning_time_s : float
        Wall time of the query, s (measured, never used to decide anything).
    iterations : int
        RRT iterations (0 when greedy waypoint following succeeded).
    method : str
        ``"direct"`` (greedy without RRT), ``"rrt"``, or ``""`` on failure.
    """

    success: bool
    trajectory: Trajectory | None
    reason: str
    planning_time_s: float
    iterations: int = 0
    method: str = ""


@dataclass(frozen=True)
class PlannerConfig:
    """Search settings of :class:`NeedlePlanner` (module docstring).

    Parameters
    ----------
    step_mm : float
        Longest RRT extension, mm (default 10, the piece-wise SMC's segment).
    check_step_mm : float
        Largest spacing of collision-check samples along an arc, mm (default 0.5).
    output_step_mm : float
        Largest spacing of the returned poses, mm (default 0.5).
    goal_bias : float
        Probability of sampling the target itself (default 0.2).
    max_iterations : int
        RRT iterations before giving up (default 4000).
    """

    step_mm: float = 10.0
    check_step_mm: float = 0.5
    output_step_mm: float = 0.5
    goal_bias: float = 0.2
    max_iterations: int = 4000


@dataclass
class _Move:
    position: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    curvature: float
    length: float

    def end(self) -> tuple[np.ndarray, np.ndarray]:
        p, t = arc_samples(
            self.position, self.tangent, self.normal, self.curvature, np.array([self.length])
        )
        return p[0], t[0] / np.linalg.norm(t[0])


@dataclass
class _Tree:
    capacity: int
    positions: np.ndarray = field(init=False)
    tangents: np.ndarray = field(init=False)
    costs: np.ndarray = field(init=False)
    parents: list[int] = field(default_factory=list)
    moves: list[_Move | None] = field(default_factory=list)
    size: int = 0

    def __post_init__(self) -> None:
        self.positions = np.zeros((self.capacity, 3))
        self.tangents = np.zeros((self.capacity, 3))
        self.costs = np.zeros(self.capacity)

    def add(self, position, tangent, cost, parent, move) -> int:
        i = self.size
        self.positions[i], self.tangents[i], self.costs[i] = position, tangent, cost
        self.parents.append(parent)
        self.moves.append(move)
        self.size += 1
        return i

    def path_moves(self, node: int) -> list[_Move]:
        moves = []
        while node > 0:
            moves.append(self.moves[node])
            node = self.parents[node]
        return moves[::-1]


class NeedlePlanner:
    """Plans curvature-bounded, obstacle-clearing needle paths (module docstring).

    Parameters
    ----------
    clearance : callable
        Signed distance (mm) from points (shape ``(n, 3)``, world frame) to the nearest obstacle,
        1-Lipschitz (e.g. ``SyntheticLung.clearance_mm``).
    limits : NeedleLimits, optional
    config : PlannerConfig, optional
    """

    def __init__(
        self,
        clearance: ClearanceFn,
        limits: NeedleLimits | None = None,
        config: PlannerConfig | None = None,
    ):
        self.clearance = clearance
        self.limits = limits or NeedleLimits()
        self.config = config or PlannerConfig()
        self._kmax = self.limits.max_curvature_per_mm

    def plan(
        self,
        launch2world: ArrayLike,
        target_mm: ArrayLike,
        rng: np.random.Generator,
        waypoints_mm: ArrayLike | None = None,
    ) -> PlanResult:
        """Plan from a launch pose to a target (replanning: pass the actual launch pose).

        Parameters
        ----------
        launch2world : array_like, shape (7,)
            The needle's pose at launch; it leaves along its ``z`` axis.
        target_mm : array_like, shape (3,)
            Target point, world frame, mm.
        rng : numpy.random.Generator
            The only source of randomness.
        waypoints_mm : array_like, shape (K, 3), optional
            Points to try to pass through first (e.g. :func:`replan_waypoints` of the previous
            plan); the search falls back to the RRT when they do not give a plan.

        Returns
        -------
        PlanResult
            ``success`` False with a ``reason`` when the launch point or the target lies within
            the required clearance of an obstacle, the target is outside the trumpet, or the
            search finds nothing within ``max_iterations``.
        """
        started = time.perf_counter()
        launch = np.asarray(launch2world, dtype=float)
        target = np.asarray(target_mm, dtype=float)
        if launch.shape != (7,) or target.shape != (3,):
            raise ValueError(
                f"Expected a launch pose of shape (7,) and a target of shape (3,), got "
                f"{launch.shape} and {target.shape}"
            )
        position, quat = split_pose(launch)
        tangent = quat_z_axis(quat)

        def failed(reason: str, iterations: int = 0) -> PlanResult:
            return PlanResult(False, None, reason, time.perf_counter() - started, iterations)

        need = self.limits.required_clearance_mm
        start_clear, target_clear = self.clearance(np.stack([position, target]))
        if start_clear < need:
            return failed(
                f"launch point in collision: clearance {start_clear:.3g} mm < {need:.3g} mm"
            )
        if target_clear < need:
            return failed(f"target in collision: clearance {target_clear:.3g} mm < {need:.3g} mm")
        seen = point_in_frame(launch, target)
        straight_distance = float(np.linalg.norm(seen))
        if straight_distance > self.limits.max_insertion_mm:
            return failed(
                f"target {straight_distance:.4g} mm from the launch point, beyond the maximum "
                f"insertion {self.limits.max_insertion_mm:.4g} mm"
            )
        arc = tangent_arcs(position, tangent, target)
        if arc.curvature_per_mm[0] > self._kmax * (1.0 + 1e-12) or arc.axial_mm[0] <= 0.0:
            return failed(
                "target outside the needle's trumpet workspace: the arc to it needs a radius of "
                f"{1.0 / max(arc.curvature_per_mm[0], 1e-300):.4g} mm < "
                f"{self.limits.min_radius_mm:.4g} mm"
            )

        hints = (
            []
            if waypoints_mm is None
            else list(np.asarray(waypoints_mm, dtype=float).reshape(-1, 3))
        )
        moves = self.follow_waypoints(position, tangent, [*hints, target])
        if moves is None and hints:
            moves = self.follow_waypoints(position, tangent, [target])
        if moves is not None:
            return self._finish(launch, moves, started, 0, "direct")

        moves, iterations = self._rrt(position, tangent, target, rng)
        if moves is None:
            return failed(f"no collision-free path found in {iterations} iterations", iterations)
        waypoints = [m.end()[0] for m in moves]
        shorter = self.follow_waypoints(position, tangent, waypoints)
        if shorter is not None and sum(m.length for m in shorter) <= sum(m.length for m in moves):
            moves = shorter
        return self._finish(launch, moves, started, iterations, "rrt")

    def plan_with_aiming(
        self,
        scope2world: ArrayLike,
        target_mm: ArrayLike,
        rng: np.random.Generator,
        device: AimingDevice | None = None,
        n_planes: int = 16,
        n_flexions: int = 9,
        n_rrt_aims: int = 3,
    ) -> tuple[AimCommand | None, PlanResult]:
        """Choose the aiming device's setting and plan the needle from its launch pose.

        The candidate settings are :func:`aim_at_point` (launch axis at the target) and a grid of
        ``n_planes`` bending planes times ``n_flexions`` flexions in ``(0, max]``; those whose
        launch pose puts the target in the trumpet (:func:`in_trumpet`) are tried in order of the
        curvature of the single arc to the target (straightest first), first as that single
        arc, then, when no single arc is clear, with :meth:`plan` from the first ``n_rrt_aims``
        (each with ``max_iterations / n_rrt_aims``). A launch *from the airway* is thus chosen
        so that a stiff needle (a single arc bends by only its sagitta, an S-curve by far less)
        can pass beside vessels lying across the straight line.

        Returns
        -------
        (AimCommand or None, PlanResult)
            The setting used (None when no candidate reaches the target) and the plan; its
            ``planning_time_s`` covers the whole search.
        """
        started = time.perf_counter()
        device = device or AimingDevice()
        target = np.asarray(target_mm, dtype=float)
        commands = [aim_at_point(scope2world, target, device)]
        for flexion in np.linspace(0.0, device.max_flexion_rad, n_flexions + 1)[1:]:
            for plane in np.linspace(-math.pi, math.pi, n_planes, endpoint=False):
                commands.append(AimCommand(float(plane), float(flexion), False, math.nan))
        ranked = []
        for command in commands:
            pose = launch_pose(scope2world, command.plane_rad, command.flexion_rad, device)
            p, q = split_pose(pose)
            arc = tangent_arcs(p, quat_z_axis(q), target)
            if in_trumpet(pose, target, self.limits.min_radius_mm, self.limits.max_insertion_mm):
                ranked.append((float(arc.curvature_per_mm[0]), len(ranked), command, pose))
        ranked.sort(key=lambda item: item[:2])
        if not ranked:
            return None, PlanResult(
                False,
                None,
                "target outside the trumpet of every launch pose the aiming device reaches",
                time.perf_counter() - started,
            )
        need = self.limits.required_clearance_mm
        for _, _, command, pose in ranked:
            p, q = split_pose(pose)
            if self.clearance(p[None, :])[0] < need:
                continue
            moves = self.follow_waypoints(p, quat_z_axis(q), [target])
            if moves is not None:
                result = self._finish(pose, moves, started, 0, "direct")
                if result.success:
                    return command, result
        per_aim = PlannerConfig(
            self.config.step_mm,
            self.config.check_step_mm,
            self.config.output_step_mm,
            self.config.goal_bias,
            max(1, self.config.max_iterations // max(1, n_rrt_aims)),
        )
        sub = NeedlePlanner(self.clearance, self.limits, per_aim)
        last, chosen = None, None
        for _, _, command, pose in ranked[:n_rrt_aims]:
            last, chosen = sub.plan(pose, target, rng), command
            if last.success:
                break
        assert last is not None
        result = PlanResult(
            last.success,
            last.trajectory,
            last.reason,
            time.perf_counter() - started,
            last.iterations,
            last.method,
        )
        return (chosen if last.success else None), result

    def follow_waypoints(
        self, position: np.ndarray, tangent: np.ndarray, waypoints: Sequence[np.ndarray]
    ) -> list[_Move] | None:
        """Greedy arcs through waypoints to the last one, or None (module docstring, step 1).

        From the current pose the arc goes to the farthest remaining waypoint it can reach
        (curvature, insertion budget and clearance); None when none is reachable.
        """
        moves: list[_Move] = []
        used = 0.0
        i = 0
        p, t = position, tangent
        while i < len(waypoints):
            for k in range(len(waypoints) - 1, i - 1, -1):
                move = self._arc_move(p, t, waypoints[k], self.limits.max_insertion_mm - used)
                if move is not None and self._clear(move):
                    break
            else:
                return None
            moves.append(move)
            used += move.length
            p, t = move.end()
            p = np.asarray(waypoints[k], dtype=float)
            i = k + 1
        return moves

    def _arc_move(self, p, t, q, budget_mm: float) -> _Move | None:
        arc = tangent_arcs(p, t, q)
        k, s = float(arc.curvature_per_mm[0]), float(arc.length_mm[0])
        if k > self._kmax * (1.0 + 1e-12) or not s <= budget_mm or arc.axial_mm[0] <= 0.0:
            return None
        return _Move(np.asarray(p, float), np.asarray(t, float), arc.normal[0], k, s)

    def _clear(self, move: _Move) -> bool:
        h = self.config.check_step_mm
        n = max(1, int(math.ceil(move.length / h)))
        s = np.linspace(0.0, move.length, n + 1)
        points, _ = arc_samples(move.position, move.tangent, move.normal, move.curvature, s)
        return bool(np.all(self.clearance(points) >= self.limits.required_clearance_mm + 0.5 * h))

    def _rrt(self, position, tangent, target, rng) -> tuple[list[_Move] | None, int]:
        cfg, lim = self.config, self.limits
        tree = _Tree(cfg.max_iterations + 1)
        tree.add(position, tangent, 0.0, -1, None)
        q_frame = quat_from_z_axis(tangent)
        reach = lim.min_radius_mm - math.sqrt(
            max(lim.min_radius_mm**2 - lim.max_insertion_mm**2, 0.0)
        )
        reach = min(reach, lim.max_insertion_mm)
        for iteration in range(1, cfg.max_iterations + 1):
            if rng.uniform() < cfg.goal_bias:
                sample = target
            else:
                local = rng.uniform([-reach, -reach, 0.0], [reach, reach, lim.max_insertion_mm])
                sample = position + rotate_vector(q_frame, local)
            n = tree.size
            arcs = tangent_arcs(tree.positions[:n], tree.tangents[:n], sample)
            budget = lim.max_insertion_mm - tree.costs[:n]
            feasible = (
                (arcs.curvature_per_mm <= self._kmax)
                & (arcs.axial_mm > 0.0)
                & (arcs.length_mm <= budget)
            )
            if np.any(feasible):
                node = int(np.argmin(np.where(feasible, arcs.length_mm, np.inf)))
                curvature = float(arcs.curvature_per_mm[node])
                length = min(cfg.step_mm, float(arcs.length_mm[node]))
            else:
                d = sample - tree.positions[:n]
                dist = np.linalg.norm(d, axis=1)
                cos = np.einsum("ij,ij->i", d, tree.tangents[:n]) / np.maximum(dist, 1e-12)
                score = np.where((cos > 0.0) & (budget > 0.0), dist * (2.0 - cos), np.inf)
                node = int(np.argmin(score))
                if not np.isfinite(score[node]):
                    continue
                curvature = self._kmax
                length = min(cfg.step_mm, float(budget[node]))
            if length <= 1e-6:
                continue
            move = _Move(
                tree.positions[node].copy(),
                tree.tangents[node].copy(),
                arcs.normal[node].copy(),
                curvature,
                length,
            )
            if not np.any(move.normal) and curvature > 0.0:
                continue
            if not self._clear(move):
                continue
            end_p, end_t = move.end()
            new = tree.add(end_p, end_t, tree.costs[node] + length, node, move)
            goal = self._arc_move(end_p, end_t, target, lim.max_insertion_mm - tree.costs[new])
            if goal is not None and (goal.length < 1e-9 or self._clear(goal)):
                moves = tree.path_moves(new)
                if goal.length >= 1e-9:
                    moves.append(goal)
                return moves, iteration
        return None, cfg.max_iterations

    def _finish(
        self, launch: np.ndarray, moves: list[_Move], started: float, iterations: int, method: str
    ) -> PlanResult:
        trajectory = build_trajectory(launch, moves, self.config.output_step_mm, self.clearance)
        check = check_trajectory(trajectory, self.clearance, self.limits)
        if not check.ok:
            return PlanResult(
                False,
                None,
                f"internal check failed: {check.problem}",
                time.perf_counter() - started,
                iterations,
            )
        return PlanResult(True, trajectory, "", time.perf_counter() - started, iterations, method)


def build_trajectory(
    launch2world: np.ndarray,
    moves: Sequence[_Move],
    output_step_mm: float,
    clearance: ClearanceFn,
) -> Trajectory:
    """The trajectory of a chain of arcs from the launch pose: segments with rolls, dense poses."""
    _, q_prev = split_pose(launch2world)
    segments = []
    poses = [np.asarray(launch2world, dtype=float)[None, :]]
    lengths = [np.zeros(1)]
    travelled = 0.0
    for move in moves:
        if move.curvature > 0.0:
            n_local = rotate_vector(quat_conjugate(q_prev), move.normal)
            roll = math.atan2(n_local[0], -n_local[1])
        else:
            roll = 0.0
        q_start = quat_multiply(q_prev, quat_about_z(roll))
        segment = ArcSegment(
            join_pose(move.position, q_start), move.length, move.curvature, roll, travelled
        )
        n = max(1, int(math.ceil(move.length / output_step_mm)))
        s = np.linspace(0.0, move.length, n + 1)[1:]
        sampled = segment.pose_at(s)
        poses.append(sampled)
        lengths.append(travelled + s)
        segments.append(segment)
        travelled += move.length
        q_prev = sampled[-1, 3:]
    all_poses = np.concatenate(poses)
    return Trajectory(
        all_poses,
        np.concatenate(lengths),
        tuple(segments),
        float(np.min(clearance(all_poses[:, :3]))),
    )


@dataclass(frozen=True)
class TrajectoryCheck:
    """Result of :func:`check_trajectory`: ``ok``, the measured extremes and the first problem."""

    ok: bool
    max_curvature_per_mm: float
    min_clearance_mm: float
    problem: str


def check_trajectory(
    trajectory: Trajectory,
    clearance: ClearanceFn,
    limits: NeedleLimits,
    check_step_mm: float = 0.25,
) -> TrajectoryCheck:
    """Check a trajectory's curvature and clearance independently of how it was planned.

    Curvature from the sampled tangents, ``angle(z_i, z_{i+1}) / (s_{i+1} - s_i)`` (exact for
    arcs), must stay within ``1/min_radius_mm`` (relative tolerance 1e-6); clearance is
    evaluated on the segments resampled every ``check_step_mm`` and must be at least
    ``needle_radius_mm + margin_mm``. The positions must join up (continuity within 1e-6 mm).
    """
    tangents = quat_z_axis(trajectory.poses[:, 3:])
    ds = np.diff(trajectory.arc_length_mm)
    cross = np.linalg.norm(np.cross(tangents[:-1], tangents[1:]), axis=1)
    dot = np.einsum("ij,ij->i", tangents[:-1], tangents[1:])
    turn = np.arctan2(cross, dot)
    curvature = float(np.max(turn / np.maximum(ds, 1e-12))) if len(ds) else 0.0
    points = []
    for seg in trajectory.segments:
        n = max(1, int(math.ceil(seg.length_mm / check_step_mm)))
        points.append(seg.pose_at(np.linspace(0.0, seg.length_mm, n + 1))[:, :3])
    dense = np.concatenate(points) if points else trajectory.poses[:, :3]
    min_clear = float(np.min(clearance(dense)))
    step = np.linalg.norm(np.diff(trajectory.positions_mm, axis=0), axis=1)
    problems = []
    if curvature > limits.max_curvature_per_mm * (1.0 + 1e-6):
        problems.append(f"curvature {curvature:.6g}/mm > {limits.max_curvature_per_mm:.6g}/mm")
    if min_clear < limits.required_clearance_mm:
        problems.append(f"clearance {min_clear:.4g} mm < {limits.required_clearance_mm:.4g} mm")
    if np.any(step > ds + 1e-6):
        problems.append("positions further apart than their arc length")
    return TrajectoryCheck(not problems, curvature, min_clear, "; ".join(problems))


def replan_waypoints(trajectory: Trajectory) -> np.ndarray:
    """The joints of a plan (segment ends but the last), shape ``(K, 3)``: hints to replan."""
    ends = [seg.pose_at(seg.length_mm)[0, :3] for seg in trajectory.segments[:-1]]
    return np.array(ends).reshape(-1, 3)


@dataclass(frozen=True)
class AimReach:
    """Result of :func:`reachable_with_aiming`.

    Attributes
    ----------
    reachable : bool
        Whether some aim within the flexion limit puts the target in the needle's trumpet.
    command : AimCommand
        The chosen setting (the straightest arc: least curvature; ties to less flexion).
    launch2world : ndarray, shape (7,)
        Launch pose of that setting.
    curvature_per_mm, arc_length_mm : float
        The single arc from that launch pose to the target.
    """

    reachable: bool
    command: AimCommand
    launch2world: np.ndarray
    curvature_per_mm: float
    arc_length_mm: float


def reachable_with_aiming(
    scope2world: ArrayLike,
    target_mm: ArrayLike,
    device: AimingDevice | None = None,
    limits: NeedleLimits | None = None,
    n_flexion: int = 51,
) -> AimReach:
    """Whether a target is reachable by aiming (within the flexion limit) and one needle arc.

    Candidates: :func:`aim_at_point` (the launch axis at the target) and ``n_flexion`` signed
    flexions over ``[-max, max]`` in the bending plane that holds the target (a negative flexion
    is the opposite plane): aiming out of that plane only moves the axis away from the target.
    Each is tested with :func:`in_trumpet`; the reachable one with the least curvature wins.
    """
    device = device or AimingDevice()
    limits = limits or NeedleLimits()
    target = np.asarray(target_mm, dtype=float)
    seen = point_in_frame(scope2world, target)
    plane = math.atan2(seen[1], seen[0])
    candidates = [aim_at_point(scope2world, target, device)]
    for signed in np.linspace(-device.max_flexion_rad, device.max_flexion_rad, n_flexion):
        flex = abs(float(signed))
        candidates.append(
            AimCommand(
                math.remainder(plane + (math.pi if signed < 0 else 0.0), 2 * math.pi),
                flex,
                False,
                math.nan,
            )
        )
    best = None
    for command in candidates:
        pose = launch_pose(scope2world, command.plane_rad, command.flexion_rad, device)
        p, q = split_pose(pose)
        arc = tangent_arcs(p, quat_z_axis(q), target)
        k, s = float(arc.curvature_per_mm[0]), float(arc.length_mm[0])
        ok = k <= limits.max_curvature_per_mm * (1.0 + 1e-12) and s <= limits.max_insertion_mm
        key = (not ok, k, command.flexion_rad)
        if best is None or key < best[0]:
            best = (key, AimReach(ok, command, pose, k, s))
    return best[1]
