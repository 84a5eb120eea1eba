"""Robot-side parameters from recordings the real team could make: the calibration bench.

Every estimator and controller parameter that stands for a property of the robot, the needle or
a sensor is fitted here from a recording, never read from the truth component's parameters:

- ``tracker-noise`` (:func:`fit_tracker_noise`): each tracker's position and angle noise from
  samples at rest (the std per component about the mean), for the estimators' measurement
  noise;
- ``needle-radius`` (:func:`fit_needle_radius`): the needle's radius of curvature from a straight
  insertion tracked by a 6DOF sensor (the axis's turn per commanded insertion), for the
  estimators' unicycle, the MPC model and the planner;
- ``torsion`` (:func:`fit_torsion`): the torsional deadband from base sweeps tracked by a 6DOF
  tip sensor, at a held insertion (the quasi-static plateau the piece-wise controller turns
  through) and while inserting (the loop continuous control turns through), and the roll
  registration and the twist the homing leaves, for the estimators and the controllers.

The recording is a run of ``scenarios/calibration/needle-bench.yaml`` (or any scenario with the
same channels); the scenario moves the needle with :class:`ScriptedMotion` and names each window
of its schedule. The fits read only what the recording's sensors and the robot's own commands
say: tracker channels, the setpoint generator's commanded insertion and base roll, the
schedule's window. Run on another truth (another torsion model, another needle), the same
command gives that truth's parameters.

Roll convention (the estimators', :mod:`components.estimators.deadband`): the tip roll in EM is
the angle about the tip axis from the minimal rotation that takes ``e_z`` onto the axis
(``q = quat_from_z_axis(z) (x) rot_z(roll)``), and ``tip roll = base roll + r + roll_offset``
with ``r`` the hysteresis state in ``[-C_r, +C_l]``. A deadband's two edges and the roll offset
are not separable from roll data (only the two levels ``offset + C_l`` and ``offset - C_r`` are
seen), and the estimators and controllers depend on them only through those levels: the fit
puts the offset at the middle of the quasi-static plateau (a symmetric band of the measured full
width), and states every other edge and the initial state relative to it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from components.rotations import (
    POSE_FIELDS,
    quat_conjugate,
    quat_from_z_axis,
    quat_mean,
    quat_multiply,
    quat_normalize,
    quat_to_rotvec,
    quat_z_axis,
)
from twin.core.component import Component, ComponentContext, ParamSpec, PortSpec
from twin.core.errors import TwinError
from twin.recording.reader import open_recording

FITS = ("tracker-noise", "needle-radius", "torsion")
SCHEDULE_TOPIC = "bench/window"
WINDOW_NAMES = ("rest", "insert", "settle", "sweep", "insert_sweep", "done")
"""Names of the schedule's windows, by the codes ``ScriptedMotion`` publishes."""


class BenchCalibrationError(TwinError):
    """A recording does not hold what a calibration fit needs."""


class ScriptedMotion(Component):
    """A fixed motion for a calibration bench: velocity commands by windows of a schedule.

    A decision (it reads nothing): after the phase ``active_phase`` begins, it commands each
    window of ``schedule`` in turn, holding the window's insertion speed and base rotation rate
    for its duration, and publishes the window's code (``window``, the index in
    :data:`WINDOW_NAMES` of its ``names`` entry) so that a fit can find it in the recording. At
    the end it commands zero and raises ``schedule_done``.

    Outputs
    -------
    command : NeedleCommand (insertion_speed_mm_per_s, rotation_speed_rad_per_s)
        To the setpoint generator.
    window : Scalar (code,)
        The current window's code (-1 before the schedule, ``done`` after it).

    Rate
    ----
    40 Hz (25 ms), the controllers' rate.

    Parameters
    ----------
    schedule : list of floats
        Triples ``duration_s, insertion_speed_mm_per_s, rotation_speed_rad_per_s``, one per
        window.
    names : list of str
        The name of each window, from :data:`WINDOW_NAMES`.
    active_phase : str
        The phase the schedule runs in (default ``calibrate``).
    """

    OUTPUTS = (
        PortSpec(
            "command",
            ("insertion_speed_mm_per_s", "rotation_speed_rad_per_s"),
            "NeedleCommand",
            None,
            "velocity command",
        ),
        PortSpec("window", ("code",), "Scalar", (-1.0,), "schedule window code"),
    )
    PARAMETERS = (
        ParamSpec("schedule", [], "list", "", "triples: duration_s, mm/s, rad/s"),
        ParamSpec("names", [], "names", "", "window names"),
        ParamSpec("active_phase", "calibrate", "str", "", "phase of the schedule"),
    )

    @classmethod
    def check_parameters(cls, params: Mapping[str, Any]) -> list[str]:
        schedule, names = params["schedule"], params["names"]
        problems = []
        if len(schedule) % 3 or not schedule:
            problems.append(
                f"schedule: expected triples (duration_s, mm/s, rad/s), got {len(schedule)} numbers"
            )
        elif len(names) != len(schedule) // 3:
            problems.append(f"names: expected {len(schedule) // 3} names, got {len(names)}")
        unknown = [n for n in names if n not in WINDOW_NAMES]
        if unknown:
            problems.append(f"names: expected names from {', '.join(WINDOW_NAMES)}, got {unknown}")
        return problems

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        triples = np.asarray(self.params["schedule"], dtype=float).reshape(-1, 3)
        self.windows = [(round(d * 1e9), v, w) for d, v, w in triples]
        self.codes = [float(WINDOW_NAMES.index(n)) for n in self.params["names"]]
        self.start_ns: int | None = None
        self.done = False

    def initialize(self, start_ns: int) -> Mapping[str, np.ndarray]:
        self.start_ns = None
        self.done = False
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        if self.ctx.phase != self.params["active_phase"] or self.done:
            code = float(WINDOW_NAMES.index("done")) if self.done else -1.0
            return {"command": [0.0, 0.0], "window": [code]}
        if self.start_ns is None:
            self.start_ns = t_ns
        elapsed = t_ns - self.start_ns
        for (duration_ns, speed, rate), code in zip(self.windows, self.codes, strict=True):
            if elapsed < duration_ns:
                return {"command": [speed, rate], "window": [code]}
            elapsed -= duration_ns
        self.done = True
        self.ctx.raise_event("schedule_done")
        return {"command": [0.0, 0.0], "window": [float(WINDOW_NAMES.index("done"))]}


# ------------------------------------------------------------------------------ reading


@dataclass(frozen=True)
class BenchRecording:
    """What the fits read from a bench recording, on the tracker's 40 Hz stamps."""

    path: Path
    stamps_ns: np.ndarray
    window: np.ndarray  # schedule window code at each stamp
    insertion_mm: np.ndarray  # commanded insertion (setpoint generator)
    base_roll_rad: np.ndarray  # commanded base roll
    poses: Mapping[str, np.ndarray]  # tracker name -> (N, 7) measured poses
    dofs: Mapping[str, int]  # tracker name -> sensor DOF from its status
    metadata: Mapping[str, Mapping[str, str]]


def _held(stamps: np.ndarray, times: list[int], values: list[float]) -> np.ndarray:
    """Sample-and-hold ``values`` (published at ``times``) at ``stamps``."""
    if not times:
        return np.full(len(stamps), np.nan)
    order = np.argsort(times, kind="stable")
    t = np.asarray(times)[order]
    v = np.asarray(values, dtype=float)[order]
    index = np.searchsorted(t, stamps, side="right") - 1
    out = np.where(index >= 0, v[np.clip(index, 0, None)], np.nan)
    return out


def read_bench(
    path: str | Path,
    *,
    trackers: Sequence[str] | None = None,
    setpoint: str = "setpoint",
    window_topic: str = SCHEDULE_TOPIC,
) -> BenchRecording:
    """The tracker samples, commands and schedule windows of a bench recording.

    ``trackers``: the components whose ``measured_tip2em`` and ``status`` to read (default: every
    component with both channels).

    Raises
    ------
    BenchCalibrationError
        No tracker channels, or no commanded insertion / base roll.
    """
    recording = open_recording(path)
    topics = set(recording.topics)
    if trackers is None:
        trackers = sorted(
            t.split("/")[0]
            for t in topics
            if t.endswith("/measured_tip2em") and t.split("/")[0] + "/status" in topics
        )
    if not trackers:
        raise BenchCalibrationError(f"{path}: expected tracker channels <name>/measured_tip2em")
    needed = [f"{setpoint}/insertion_mm", f"{setpoint}/base_roll_rad"]
    missing = [t for t in needed if t not in topics]
    if missing:
        raise BenchCalibrationError(f"{path}: expected the commands' channels {missing}")
    wanted = [*needed, *(f"{t}/measured_tip2em" for t in trackers)]
    wanted += [f"{t}/status" for t in trackers]
    if window_topic in topics:
        wanted.append(window_topic)
    series: dict[str, tuple[list[int], list[Any]]] = {t: ([], []) for t in wanted}
    for topic, log_time_ns, message in recording.decoded_messages(wanted):
        times, values = series[topic]
        times.append(int(message.get("stamp_ns", log_time_ns)))
        values.append(message)
    first = f"{trackers[0]}/measured_tip2em"
    stamps = np.asarray(series[first][0], dtype=np.int64)
    poses, dofs = {}, {}
    for name in trackers:
        times, messages = series[f"{name}/measured_tip2em"]
        pairs = zip(times, messages, strict=True)
        by_stamp = {t: [float(m[f]) for f in POSE_FIELDS] for t, m in pairs}
        poses[name] = np.array([by_stamp.get(int(s), [np.nan] * 7) for s in stamps])
        _, statuses = series[f"{name}/status"]
        dofs[name] = int(round(float(statuses[-1]["dof"]))) if statuses else 6

    def scalar(topic: str, field_name: str) -> np.ndarray:
        times, messages = series.get(topic, ([], []))
        return _held(stamps, times, [float(m[field_name]) for m in messages])

    return BenchRecording(
        path=Path(path),
        stamps_ns=stamps,
        window=scalar(window_topic, "code"),
        insertion_mm=scalar(f"{setpoint}/insertion_mm", "insertion_mm"),
        base_roll_rad=scalar(f"{setpoint}/base_roll_rad", "roll_rad"),
        poses=poses,
        dofs=dofs,
        metadata=recording.metadata,
    )


def _in_window(bench: BenchRecording, name: str) -> np.ndarray:
    mask = bench.window == float(WINDOW_NAMES.index(name))
    if not np.any(mask):
        raise BenchCalibrationError(
            f"{bench.path}: expected samples in the schedule window '{name}' ({SCHEDULE_TOPIC})"
        )
    return mask


# ------------------------------------------------------------------------------ rotations


def roll_in_em(quats: np.ndarray) -> np.ndarray:
    """The estimators' tip roll (rad) of each quaternion: the angle about the tip axis from the
    minimal rotation that takes ``e_z`` onto it, in ``(-pi, pi]``; shape ``(N,)``."""
    q = quat_normalize(np.asarray(quats, dtype=float))
    base = quat_from_z_axis(quat_z_axis(q))
    rel = quat_multiply(quat_conjugate(base), q)
    return 2.0 * np.arctan2(rel[..., 2], rel[..., 3])


def _mean_axis(quats: np.ndarray) -> np.ndarray:
    axes = quat_z_axis(quat_normalize(np.asarray(quats, dtype=float)))
    mean = axes.mean(axis=0)
    return mean / np.linalg.norm(mean)


# ------------------------------------------------------------------------------ fits


def _pooled_std(deviations: np.ndarray) -> float:
    """The per-component std of (N, k) deviations about their mean, pooled over the k."""
    d = deviations - deviations.mean(axis=0)
    return float(np.sqrt(np.sum(d**2) / (d.size - d.shape[1])))


def fit_tracker_noise(bench: BenchRecording, window: str = "rest") -> dict[str, Any]:
    """Each tracker's noise from its samples in a window at rest.

    Position: the std per axis about the mean (pooled over the axes), mm. Angle (6DOF): the std
    of each rotation-vector component of ``q_mean^-1 q`` (the tracker's error model composes its
    noise in the sensor frame); (5DOF): of the two components of each axis's tilt from the mean
    axis, in a frame normal to it; 3DOF sensors report no angle. Parameters
    ``measurement_std_mm_<dof>dof``, ``measurement_std_deg_<dof>dof`` (for the first tracker
    of each kind) and ``<tracker>.measurement_std_mm`` / ``_deg``.
    """
    mask = _in_window(bench, window)
    params: dict[str, float] = {}
    fit: dict[str, Any] = {"window": window, "samples": int(np.sum(mask))}
    for name, poses in bench.poses.items():
        samples = poses[mask]
        samples = samples[np.all(np.isfinite(samples), axis=1)]
        if len(samples) < 10:
            raise BenchCalibrationError(
                f"{bench.path}: expected at least 10 samples of {name} at rest, got {len(samples)}"
            )
        dof = bench.dofs[name]
        std_mm = _pooled_std(samples[:, :3])
        std_deg = math.nan
        if dof == 6:
            mean = quat_mean(samples[:, 3:])
            rel = quat_multiply(quat_conjugate(mean), quat_normalize(samples[:, 3:]))
            std_deg = math.degrees(_pooled_std(quat_to_rotvec(rel)))
        elif dof == 5:
            axis = _mean_axis(samples[:, 3:])
            frame = quat_from_z_axis(axis)
            axes = quat_z_axis(quat_normalize(samples[:, 3:]))
            local = quat_multiply(quat_conjugate(frame), quat_from_z_axis(axes))
            tilt = quat_to_rotvec(local)[:, :2]
            std_deg = math.degrees(_pooled_std(tilt))
        entry = {"measurement_std_mm": round(std_mm, 4)}
        if math.isfinite(std_deg):
            entry["measurement_std_deg"] = round(std_deg, 4)
        for key, value in entry.items():
            params[f"{name}.{key}"] = value
            params.setdefault(f"{key}_{dof}dof", value)
        fit[name] = {"dof": dof, "samples": len(samples)}
    return {"parameters": params, "fit": fit}


def fit_needle_radius(
    bench: BenchRecording,
    tracker: str | None = None,
    window: str = "insert",
    skip_mm: float = 10.0,
    average_samples: int = 20,
) -> dict[str, Any]:
    """The needle's radius of curvature from a straight insertion (no base rotation).

    Over the window, after the first ``skip_mm`` of commanded insertion (the twist the homing
    left releases there, turning the bending plane), the tip axis is averaged over
    ``average_samples`` at each end; the radius is the commanded insertion between the two ends
    divided by the angle the axis turned (``radius_mm``: what the estimators' unicycle and the
    planner take, per commanded insertion), and, beside it, the radius of the circle through the
    two averaged positions with that turn (``chord_radius_mm``, a check).
    """
    name = _six_dof(bench, tracker)
    mask = _in_window(bench, window)
    insertion = bench.insertion_mm
    start = float(np.nanmin(insertion[mask]))
    used = mask & (insertion >= start + skip_mm)
    index = np.flatnonzero(used & np.all(np.isfinite(bench.poses[name]), axis=1))
    if len(index) < 2 * average_samples:
        raise BenchCalibrationError(
            f"{bench.path}: expected at least {2 * average_samples} samples of {name} past "
            f"{skip_mm:g} mm of the '{window}' window, got {len(index)}"
        )
    first, last = index[:average_samples], index[-average_samples:]
    poses = bench.poses[name]
    axis0, axis1 = _mean_axis(poses[first, 3:]), _mean_axis(poses[last, 3:])
    angle = math.atan2(float(np.linalg.norm(np.cross(axis0, axis1))), float(axis0 @ axis1))
    travel = float(np.mean(insertion[last]) - np.mean(insertion[first]))
    chord = float(np.linalg.norm(poses[last, :3].mean(axis=0) - poses[first, :3].mean(axis=0)))
    if not angle > 0.0 or not travel > 0.0:
        raise BenchCalibrationError(
            f"{bench.path}: expected the axis to turn during the insertion, got {angle:.3g} rad "
            f"over {travel:.3g} mm"
        )
    return {
        "parameters": {
            "radius_mm": round(travel / angle, 2),
            "chord_radius_mm": round(chord / (2.0 * math.sin(angle / 2.0)), 2),
        },
        "fit": {
            "tracker": name,
            "window": window,
            "insertion_from_mm": round(float(np.mean(insertion[first])), 3),
            "insertion_to_mm": round(float(np.mean(insertion[last])), 3),
            "turn_deg": round(math.degrees(angle), 4),
        },
    }


def _six_dof(bench: BenchRecording, tracker: str | None = None) -> str:
    """``tracker`` if the recording has it and it is 6DOF, else the first 6DOF tracker."""
    six = [name for name, dof in bench.dofs.items() if dof == 6]
    listed = ", ".join(f"{n} ({d}DOF)" for n, d in bench.dofs.items()) or "none"
    if tracker is None:
        if six:
            return six[0]
        raise BenchCalibrationError(
            f"{bench.path}: expected a 6DOF tracker (status.dof 6); trackers: {listed}"
        )
    if tracker not in bench.dofs:
        raise BenchCalibrationError(
            f"{bench.path}: --tracker {tracker}: no such tracker in the recording "
            f"(trackers: {listed})"
        )
    if bench.dofs[tracker] != 6:
        raise BenchCalibrationError(
            f"{bench.path}: --tracker {tracker}: expected a 6DOF tracker (the fit needs the "
            f"roll), {tracker} is {bench.dofs[tracker]}DOF (6DOF: {', '.join(six) or 'none'})"
        )
    return tracker


def _leg_levels(
    bench: BenchRecording, level: np.ndarray, mask: np.ndarray, tail: float
) -> tuple[list[float], list[float]]:
    """Mean ``level`` over the last ``tail`` of each leg of a base sweep, by leg direction.

    A leg is a run of samples with the commanded base roll moving one way; the first run of the
    window is not a leg (it starts from wherever the band was, not from a reversal).
    """
    index = np.flatnonzero(mask)
    direction = np.sign(np.diff(bench.base_roll_rad[index]))
    runs: list[tuple[float, np.ndarray]] = []
    start = 0
    for k in range(1, len(direction) + 1):
        if k == len(direction) or direction[k] != direction[start]:
            if direction[start] != 0:
                runs.append((float(direction[start]), index[start : k + 1]))
            start = k
    left: list[float] = []
    right: list[float] = []
    for sign, leg in runs[1:]:
        if len(leg) < 8:
            continue
        keep = leg[int(len(leg) * (1.0 - tail)) :]
        (left if sign < 0 else right).append(float(np.mean(level[keep])))
    return left, right


def fit_torsion(
    bench: BenchRecording, tracker: str | None = None, tail: float = 1 / 3
) -> dict[str, Any]:
    """The torsional deadband, the roll registration and the homing's twist.

    ``level = tip roll in EM - commanded base roll`` (unwrapped; the tip roll from a 6DOF tip
    sensor, :func:`roll_in_em`) is ``roll_offset + r``. Over the last ``tail`` of each leg of a
    base sweep the tip drags at an edge of the band: ``offset + C_l`` on legs turning left,
    ``offset - C_r`` on legs turning right. In the ``sweep`` window (the insertion held: the
    quasi-static plateau) the two mean levels give the full width ``deadband_deg`` and the
    offset ``roll_offset_deg`` (their middle, see the module doc); in the ``insert_sweep``
    window (inserting) the edges ``left_deg`` / ``right_deg`` of the loop seen while inserting,
    relative to that offset; in the ``rest`` window after the homing, the initial hysteresis
    state ``initial_hysteresis_deg`` (``r``) and the controllers' ``initial_twist_deg``
    (``base - tip = -r``).
    """
    name = _six_dof(bench, tracker)
    poses = bench.poses[name]
    good = np.all(np.isfinite(poses), axis=1)
    roll = np.full(len(poses), np.nan)
    roll[good] = np.unwrap(roll_in_em(poses[good, 3:]))
    level = np.degrees(roll - bench.base_roll_rad)
    quasi = _in_window(bench, "sweep") & good
    left, right = _leg_levels(bench, level, quasi, tail)
    if not left or not right:
        raise BenchCalibrationError(
            f"{bench.path}: expected legs turning both ways in the 'sweep' window, got "
            f"{len(left)} left and {len(right)} right"
        )
    level_left, level_right = float(np.mean(left)), float(np.mean(right))
    offset = 0.5 * (level_left + level_right)
    width = level_left - level_right
    # the unwrapped level is defined up to whole turns: report the offset in (-180, 180]
    turns = round(offset / 360.0)
    offset -= 360.0 * turns
    level -= 360.0 * turns
    rest = _in_window(bench, "rest") & good
    r0 = float(np.mean(level[rest])) - offset
    params: dict[str, float] = {
        "deadband_deg": round(width, 2),
        "roll_offset_deg": round(offset, 2),
        "initial_hysteresis_deg": round(r0, 2),
        "initial_twist_deg": round(-r0, 2),
    }
    fit: dict[str, Any] = {
        "tracker": name,
        "sweep_levels_left_deg": [round(v - 360.0 * turns, 2) for v in left],
        "sweep_levels_right_deg": [round(v - 360.0 * turns, 2) for v in right],
        "sweep_insertion_mm": round(float(np.nanmean(bench.insertion_mm[quasi])), 2),
    }
    try:
        inserting = _in_window(bench, "insert_sweep") & good
    except BenchCalibrationError:
        inserting = None
    if inserting is not None:
        left_i, right_i = _leg_levels(bench, level, inserting, tail)
        if left_i and right_i:
            params["left_deg"] = round(float(np.mean(left_i)) - offset, 2)
            params["right_deg"] = round(offset - float(np.mean(right_i)), 2)
            fit["insert_sweep_levels_left_deg"] = [round(v, 2) for v in left_i]
            fit["insert_sweep_levels_right_deg"] = [round(v, 2) for v in right_i]
    return {"parameters": params, "fit": fit}


def run_fit(kind: str, path: str | Path, tracker: str | None = None) -> dict[str, Any]:
    """One fit of :data:`FITS` on a recording: ``{"parameters": ..., "fit": ...}``."""
    if kind not in FITS:
        raise BenchCalibrationError(f"--fit: expected one of {', '.join(FITS)}, got {kind!r}")
    bench = read_bench(path)
    if kind == "tracker-noise":
        return fit_tracker_noise(bench)
    if kind == "needle-radius":
        return fit_needle_radius(bench, tracker)
    return fit_torsion(bench, tracker)
