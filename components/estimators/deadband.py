"""The estimators' deadband (backlash) model of base-to-tip roll, and its calibration.

The model (seed sections 2.3.2-2.3.3, Fig 2.17) is a filter with memory: its state is the
hysteresis state ``r = tip - base`` (rad), where on the hysteresis curve the needle sits. The
torsion FMU's conventions apply (``fmus/torsion/README.md``): ``twist = base - tip = -r``; a base
turning right (positive) drags the tip ``C_r`` behind (``r = -C_r``), a base turning left
(negative) drags it ``C_l`` behind (``r = +C_l``). So ``r`` stays in ``[-C_r, +C_l]``:

``none``        rigid, ``r = 0`` always;
``static``      ``C_l = C_r = C`` with the full plateau width ``2C = deadband_deg`` (30 deg for the
                seed's solid-shaft needle);
``asymmetric``  ``C_l = left_deg``, ``C_r = right_deg`` (217 / 29 deg for the seed's helical
                needle).

A base increment ``db`` moves ``r`` to ``clamp(r - db, -C_r, +C_l)``; the tip turns by
``r_new - r + db``.

The estimators' parameters come from the calibration bench (``components.calibration.robot``,
``twin calibrate RUN.mcap --fit torsion``): the same sweeps, measured by a 6DOF tip sensor on
the commanded base roll, as the real team would. :func:`calibrate_deadband` below reads the
truth torsion FMU's noise-free tip roll instead: a check of the truth model's own plateau (it
drives the FMU directly), not a calibration the robot could run. Command line::

    python -m components.estimators.deadband --fmu fmus/build/torsion.fmu --model stick_slip \\
        --insertion-mm 35 [--insertion-speed-mm-per-s 5 --rate-deg-per-s 360]
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.core.component import ParamSpec

DEADBAND_KINDS: tuple[str, ...] = ("none", "static", "asymmetric")
"""Values of the estimators' ``deadband`` parameter."""

INITIAL_HYSTERESIS: tuple[str, ...] = ("right_edge", "centre", "left_edge", "measured")
"""Values of the estimators' ``initial_hysteresis`` parameter: where on the curve the needle
starts. ``right_edge`` (``r = -C_r``) is what the transmission's homing leaves: it advances the
roll unidirectionally in the positive direction until the mark (transmission README).
``measured``: the state ``initial_hysteresis_deg`` that the bench's torsion calibration measured."""

PLATEAU_TIP_MOTION_DEG = 0.1
"""A plateau ends when the tip has moved this far in the base's new direction (deg)."""


@dataclass(frozen=True)
class DeadbandModel:
    """Backlash bounds of the hysteresis state ``r = tip - base``, rad: ``[lower, upper]``."""

    lower_rad: float
    upper_rad: float

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> DeadbandModel:
        """From the parameters ``deadband``, ``deadband_deg``, ``left_deg``, ``right_deg``."""
        kind = params["deadband"]
        if kind == "none":
            return cls(0.0, 0.0)
        if kind == "static":
            half = math.radians(params["deadband_deg"]) / 2.0
            return cls(-half, half)
        return cls(-math.radians(params["right_deg"]), math.radians(params["left_deg"]))

    def initial_state(self, where: str, measured_deg: float = 0.0) -> float:
        """The hysteresis state ``r`` (rad) at ``where``, one of :data:`INITIAL_HYSTERESIS`;
        ``measured``: ``measured_deg``, clamped to the band.

        The clamp is deliberate, not an error: the bench measures the state at rest against the
        quasi-static band, and a scenario whose band is the narrower loop seen while inserting
        (``deadband: asymmetric`` with the bench's ``left_deg`` / ``right_deg``) starts at the
        edge the measured state lies beyond (gelatin-3dof-ekf and gelatin-5dof-ekf: -32.5 deg
        into [-26.05, 38.92], so -26.05; each says so beside the parameter)."""
        if where == "measured":
            return self.clamp(math.radians(measured_deg))
        if where == "right_edge":
            return self.lower_rad
        if where == "left_edge":
            return self.upper_rad
        return 0.5 * (self.lower_rad + self.upper_rad)

    def step(self, r_rad: float, base_increment_rad: float) -> tuple[float, float, float]:
        """Advance the state by a base increment.

        Returns
        -------
        r_new : float
            The new hysteresis state, rad.
        tip_increment : float
            How far the tip turned, rad: ``r_new - r + base_increment``.
        dr_new_dr : float
            ``d r_new / d r``: 1 inside the band, 0 where an edge drags the tip.
        """
        moved = r_rad - base_increment_rad
        if moved < self.lower_rad:
            r_new, slope = self.lower_rad, 0.0
        elif moved > self.upper_rad:
            r_new, slope = self.upper_rad, 0.0
        else:
            r_new, slope = moved, 1.0
        return r_new, r_new - r_rad + base_increment_rad, slope

    def clamp(self, r_rad: float) -> float:
        return min(max(r_rad, self.lower_rad), self.upper_rad)


ROLL_OFFSET = ParamSpec(
    "roll_offset_deg",
    0.0,
    "float",
    "deg",
    "tip roll in the EM frame with the base at its home mark, untwisted",
)
"""The registration of the roll: tip roll (EM frame) = base roll + r + offset. In the twin's
scenarios the needle FMU's tip frame is the EM identity at power-up, untwisted, when the roll
carriage sits ``start_offset_needle_roll`` (1 rad) before its home mark: the true offset is
57.2958 deg. The scenarios do not copy it: they read the bench's fit,
``calibration/torsion-stick-slip.json`` (57.35 deg, docs/calibration-bench.md)."""


def deadband_parameters() -> tuple[ParamSpec, ...]:
    """The ParamSpecs shared by every estimator with a deadband model."""
    return (
        ParamSpec("deadband", "none", "str", "", "deadband model", choices=DEADBAND_KINDS),
        ParamSpec("deadband_deg", 30.0, "float", "deg", "static full width 2C", minimum=0.0),
        ParamSpec("left_deg", 217.0, "float", "deg", "asymmetric C_l", minimum=0.0),
        ParamSpec("right_deg", 29.0, "float", "deg", "asymmetric C_r", minimum=0.0),
        ParamSpec(
            "initial_hysteresis",
            "right_edge",
            "str",
            "",
            "where on the hysteresis curve the needle starts",
            choices=INITIAL_HYSTERESIS,
        ),
        ParamSpec(
            "initial_hysteresis_deg",
            0.0,
            "float",
            "deg",
            "the measured start state r (the bench's torsion calibration), with "
            "initial_hysteresis: measured",
        ),
    )


@dataclass(frozen=True)
class DeadbandCalibration:
    """Deadband widths measured from a torsion model's hysteresis loop.

    ``left_deg`` / ``right_deg`` are C_l / C_r, the mean steady lag of the tip behind the base
    on the legs turning left / right (second half of each leg, after the plateau); for a
    backlash they are exactly its edges. ``deadband_deg = left_deg + right_deg`` is the full
    width (2C of the static model). ``plateau_widths_deg`` are the measured plateaus: base travel
    after each reversal before the tip moves :data:`PLATEAU_TIP_MOTION_DEG` the new way (seed
    Fig 3.4's definition), in the order of the reversals (first a left turn).
    """

    insertion_mm: float
    insertion_speed_mm_per_s: float
    rate_deg_per_s: float
    left_deg: float
    right_deg: float
    deadband_deg: float
    plateau_widths_deg: tuple[float, ...]

    def params(self) -> dict[str, Any]:
        """Estimator parameters of the fitted model (static when the sides agree within 5 %)."""
        if abs(self.left_deg - self.right_deg) <= 0.05 * self.deadband_deg:
            return {"deadband": "static", "deadband_deg": round(self.deadband_deg, 1)}
        return {
            "deadband": "asymmetric",
            "left_deg": round(self.left_deg, 1),
            "right_deg": round(self.right_deg, 1),
        }


def sweep_base_deg(amplitude_deg: float, step_deg: float, legs: int) -> np.ndarray:
    """Base angle (deg) after each step: 0 -> +A, then ``legs`` legs between +A and -A."""
    quarter = np.arange(1, round(amplitude_deg / step_deg) + 1) * step_deg
    leg = np.arange(1, round(2 * amplitude_deg / step_deg) + 1) * step_deg
    parts = [quarter]
    for i in range(legs):
        parts.append(amplitude_deg - leg if i % 2 == 0 else -amplitude_deg + leg)
    return np.concatenate(parts)


def calibrate_deadband(
    fmu_path: str | Path,
    insertion_mm: float,
    *,
    model: str = "stick_slip",
    insertion_speed_mm_per_s: float = 0.0,
    rate_deg_per_s: float = 90.0,
    amplitude_deg: float = 360.0,
    legs: int = 4,
    period_ns: int = 4_000_000,
    fmu_params: Mapping[str, Any] | None = None,
) -> DeadbandCalibration:
    """Measure deadband widths from a torsion FMU's hysteresis loop.

    Drives the FMU (through :class:`twin.fmu.wrapper.FmuComponent`, inputs ``base_roll_rad`` and
    ``insertion_mm``, output ``tip_roll_rad``) with a triangle sweep of the base at
    ``rate_deg_per_s``, amplitude ``amplitude_deg``, at 4 ms steps. The insertion starts at
    ``insertion_mm`` and advances at ``insertion_speed_mm_per_s`` (0: held, the quasi-static
    loop of Fig 3.4; the seed's steer speed 5 mm/s gives the loop seen while steering).

    Parameters
    ----------
    fmu_path : path
        The torsion ``.fmu`` (e.g. ``fmus/build/torsion.fmu``).
    insertion_mm : float
        Insertion at the start of the sweep, mm.
    model : str
        The FMU's ``model`` parameter (default ``stick_slip``, the truth model).
    fmu_params : mapping, optional
        Further FMU parameters.

    Returns
    -------
    DeadbandCalibration
    """
    from twin.core.component import ComponentContext
    from twin.fmu.wrapper import FmuComponent

    step_deg = rate_deg_per_s * period_ns / 1e9
    base_deg = sweep_base_deg(amplitude_deg, step_deg, legs)
    params = {"fmu": str(fmu_path), "model": model, **dict(fmu_params or {})}
    torsion = FmuComponent("torsion", period_ns, params, ComponentContext("torsion", 0))
    tip_deg = np.empty_like(base_deg)
    dt_s = period_ns / 1e9
    try:
        torsion.initialize(0)
        for n, base in enumerate(np.radians(base_deg)):
            insertion = insertion_mm + insertion_speed_mm_per_s * dt_s * (n + 1)
            out = torsion.step(
                n * period_ns,
                {"base_roll_rad": np.array([base]), "insertion_mm": np.array([insertion])},
            )
            tip_deg[n] = math.degrees(float(out["tip_roll_rad"][0]))
    finally:
        torsion.terminate()
    direction = np.sign(np.diff(base_deg))
    reversals = list(np.flatnonzero(direction[1:] != direction[:-1]) + 1)
    ends = [*reversals[1:], len(base_deg)]
    lags = {1.0: [], -1.0: []}
    plateaus = []
    for start, end in zip(reversals, ends, strict=True):
        sign = float(np.sign(base_deg[start + 1] - base_deg[start]))
        twist = base_deg[start:end] - tip_deg[start:end]
        lags[sign].append(sign * float(np.mean(twist[len(twist) // 2 :])))
        ahead = sign * tip_deg[start:end]
        moved = ahead - np.minimum.accumulate(ahead) > PLATEAU_TIP_MOTION_DEG
        first = int(np.argmax(moved))
        plateaus.append(abs(base_deg[start + max(first - 1, 0)] - base_deg[start]))
    left, right = float(np.mean(lags[-1.0])), float(np.mean(lags[1.0]))
    return DeadbandCalibration(
        insertion_mm=float(insertion_mm),
        insertion_speed_mm_per_s=float(insertion_speed_mm_per_s),
        rate_deg_per_s=float(rate_deg_per_s),
        left_deg=left,
        right_deg=right,
        deadband_deg=left + right,
        plateau_widths_deg=tuple(float(w) for w in plateaus),
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m components.estimators.deadband``: print a calibration as JSON."""
    parser = argparse.ArgumentParser(description=calibrate_deadband.__doc__.splitlines()[0])
    parser.add_argument("--fmu", default="fmus/build/torsion.fmu")
    parser.add_argument("--model", default="stick_slip")
    parser.add_argument("--insertion-mm", type=float, nargs="+", default=[0.0, 35.0, 75.0])
    parser.add_argument("--insertion-speed-mm-per-s", type=float, default=0.0)
    parser.add_argument("--rate-deg-per-s", type=float, default=90.0)
    parser.add_argument("--amplitude-deg", type=float, default=360.0)
    args = parser.parse_args(argv)
    for insertion in args.insertion_mm:
        cal = calibrate_deadband(
            args.fmu,
            insertion,
            model=args.model,
            insertion_speed_mm_per_s=args.insertion_speed_mm_per_s,
            rate_deg_per_s=args.rate_deg_per_s,
            amplitude_deg=args.amplitude_deg,
        )
        print(json.dumps({**asdict(cal), "estimator_parameters": cal.params()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
