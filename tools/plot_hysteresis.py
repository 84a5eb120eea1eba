"""Sweep the torsion FMU's base back and forth quasi-statically; plot and measure the hysteresis.

For each insertion the base turns at a constant slow rate from 0 up to +amplitude, down to
-amplitude, and so on (the insertion is held), at the scenarios' 4 ms communication step. The
plateau width of a reversal is the base travel from the reversal until the tip has moved more
than ``PLATEAU_TIP_MOTION_DEG`` (seed Fig 3.4: "the amount of rotation that is applied at the
base with no movement in the tip rotation").

Writes ``stick_slip_hysteresis.png`` (tip vs base loops of the truth model at several insertions,
against Fig 3.4's 80 to 150 deg) and ``asymmetric_hysteresis.png`` (against Fig 2.17's
C_l = 217 deg, C_r = 29 deg) to ``--out`` and prints the measured plateau widths.

Usage: ``python tools/plot_hysteresis.py [--out runs/] [--insertions 0 25 50 75]``
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.core.component import ComponentContext
from twin.fmu.wrapper import FmuComponent

ROOT = Path(__file__).resolve().parent.parent
TORSION_FMU = ROOT / "fmus" / "build" / "torsion.fmu"
PERIOD_NS = 4_000_000
PLATEAU_TIP_MOTION_DEG = 0.1


@dataclass(frozen=True)
class Sweep:
    """One back-and-forth sweep: angles in deg after each step, and the reversal steps."""

    insertion_mm: float
    base_deg: np.ndarray
    tip_deg: np.ndarray
    reversals: tuple[int, ...]


def sweep_base_deg(amplitude_deg: float, rate_deg_per_s: float, legs: int) -> np.ndarray:
    """Base angle (deg) at the end of each 4 ms step: 0 -> +A -> -A -> +A ... (``legs`` legs
    after the first quarter)."""
    step_deg = rate_deg_per_s * PERIOD_NS / 1e9
    quarter = np.arange(1, round(amplitude_deg / step_deg) + 1) * step_deg
    leg = np.arange(1, round(2 * amplitude_deg / step_deg) + 1) * step_deg
    parts = [quarter]
    for i in range(legs):
        start = amplitude_deg if i % 2 == 0 else -amplitude_deg
        parts.append(start - leg if i % 2 == 0 else start + leg)
    return np.concatenate(parts)


def run_sweep(
    model: str,
    insertion_mm: float = 0.0,
    amplitude_deg: float = 360.0,
    rate_deg_per_s: float = 90.0,
    legs: int = 4,
    fmu: Path = TORSION_FMU,
    **params: float,
) -> Sweep:
    """Drive the torsion FMU with :func:`sweep_base_deg` at a held insertion."""
    base = sweep_base_deg(amplitude_deg, rate_deg_per_s, legs)
    component = FmuComponent(
        "torsion",
        PERIOD_NS,
        {"fmu": str(fmu), "model": model, **params},
        ComponentContext("torsion", 0),
    )
    insertion = np.array([insertion_mm])
    tip = np.empty_like(base)
    try:
        component.initialize(0)
        for n, b in enumerate(np.radians(base)):
            out = component.step(
                n * PERIOD_NS, {"base_roll_rad": np.array([b]), "insertion_mm": insertion}
            )
            tip[n] = out["tip_roll_rad"][0]
    finally:
        component.terminate()
    direction = np.sign(np.diff(base))
    reversals = tuple(int(i) for i in np.flatnonzero(direction[1:] != direction[:-1]) + 1)
    return Sweep(insertion_mm, base, np.degrees(tip), reversals)


def plateau_widths_deg(sweep: Sweep) -> np.ndarray:
    """Base travel (deg) after each reversal before the tip moves more than the threshold in
    the new direction (a slip still running at the reversal moves it the old way: not counted).
    """
    widths = []
    ends = (*sweep.reversals[1:], len(sweep.base_deg))
    for start, end in zip(sweep.reversals, ends, strict=True):
        direction = np.sign(sweep.base_deg[start + 1] - sweep.base_deg[start])
        ahead = direction * sweep.tip_deg[start:end]
        moved = ahead - np.minimum.accumulate(ahead) > PLATEAU_TIP_MOTION_DEG
        first = int(np.argmax(moved))
        if not moved[first]:
            raise ValueError(
                f"Expected the tip to move after the reversal at step {start}, got none: "
                "raise the sweep amplitude"
            )
        # The tip moved during step `first`: the plateau ended within it; count up to its start.
        widths.append(abs(sweep.base_deg[start + first - 1] - sweep.base_deg[start]))
    return np.array(widths)


def _plot_loops(ax, sweeps: list[Sweep], colors) -> None:
    for sweep, color in zip(sweeps, colors, strict=True):
        width = plateau_widths_deg(sweep).mean()
        ax.plot(
            sweep.base_deg,
            sweep.tip_deg,
            color=color,
            lw=1.2,
            label=f"{sweep.insertion_mm:g} mm: plateau {width:.0f} deg",
        )
    ax.set_xlabel("base roll (deg)")
    ax.set_ylabel("tip roll (deg)")
    ax.grid(True, alpha=0.3)
    ax.set_aspect("equal")


def plot_stick_slip(sweeps: list[Sweep], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, (loops, widths) = plt.subplots(1, 2, figsize=(13, 6), width_ratios=[1.4, 1])
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, len(sweeps)))
    _plot_loops(loops, sweeps, colors)
    loops.set_title("stick_slip (truth): tip vs base, quasi-static sweep at held insertions")
    loops.legend(loc="upper left", fontsize=8)
    insertion = np.array([s.insertion_mm for s in sweeps])
    measured = [plateau_widths_deg(s) for s in sweeps]
    for x, w, color in zip(insertion, measured, colors, strict=True):
        widths.plot(np.full(w.shape, x), w, "o", color=color, ms=4, alpha=0.6)
    widths.plot(insertion, [w.mean() for w in measured], "k-", label="measured, mean of reversals")
    full = max(insertion.max(), 75.0)
    widths.plot([0.0, 75.0], [80.0, 150.0], "r--", label="seed Fig 3.4: 80 -> 150 deg")
    widths.set_xlim(-2, full + 2)
    widths.set_xlabel("insertion (mm)")
    widths.set_ylabel("plateau width (deg)")
    widths.set_title("plateau width vs insertion")
    widths.grid(True, alpha=0.3)
    widths.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_asymmetric(sweep: Sweep, left_deg: float, right_deg: float, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(sweep.base_deg, sweep.tip_deg, "b-", lw=1.2, label="asymmetric model")
    lo, hi = sweep.base_deg.min(), sweep.base_deg.max()
    right = np.array([lo + right_deg, hi])
    left = np.array([lo, hi - left_deg])
    label_right = f"base turning + : tip = base - C_r ({right_deg:g})"
    label_left = f"base turning - : tip = base + C_l ({left_deg:g})"
    ax.plot(right, right - right_deg, "g--", lw=0.8, label=label_right)
    ax.plot(left, left + left_deg, "m--", lw=0.8, label=label_left)
    widths = plateau_widths_deg(sweep)
    plateaus = ", ".join(f"{w:.0f}" for w in widths)
    ax.set_title(
        f"asymmetric deadband (Fig 2.17 right): plateaus {plateaus} deg"
        f"\nexpected C_l + C_r = {left_deg + right_deg:g} deg"
    )
    ax.set_xlabel("base roll (deg)")
    ax.set_ylabel("tip roll (deg)")
    ax.grid(True, alpha=0.3)
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs"), help="output folder (runs/)")
    parser.add_argument(
        "--insertions", type=float, nargs="+", default=[0.0, 25.0, 50.0, 75.0], metavar="MM"
    )
    parser.add_argument("--rate-deg-per-s", type=float, default=90.0)
    args = parser.parse_args(argv)
    from twin.fmu.build import build_all

    build_all(ROOT / "fmus")
    args.out.mkdir(parents=True, exist_ok=True)
    sweeps = [
        run_sweep("stick_slip", s, rate_deg_per_s=args.rate_deg_per_s) for s in args.insertions
    ]
    print("stick_slip plateau widths (deg) per reversal; seed Fig 3.4: 80 -> 150 deg")
    for sweep in sweeps:
        w = plateau_widths_deg(sweep)
        each = ", ".join(f"{x:.1f}" for x in w)
        print(f"  {sweep.insertion_mm:6.1f} mm: mean {w.mean():6.1f}  [{each}]")
    means = np.array([plateau_widths_deg(s).mean() for s in sweeps])
    insertion = np.array(args.insertions)
    if len(insertion) > 1:
        slope = np.polyfit(insertion, means, 1)[0]
        print(f"  growth: {slope * 100:.1f} deg per 100 mm of insertion")
    path = args.out / "stick_slip_hysteresis.png"
    plot_stick_slip(sweeps, path)
    print(f"wrote {path}")
    asym = run_sweep("asymmetric", rate_deg_per_s=args.rate_deg_per_s)
    w = plateau_widths_deg(asym)
    print(f"asymmetric plateau widths (deg): {', '.join(f'{x:.1f}' for x in w)}; C_l + C_r = 246")
    path = args.out / "asymmetric_hysteresis.png"
    plot_asymmetric(asym, 217.0, 29.0, path)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
