"""The torsion truth's lag against insertion, beside seed Fig 3.4 and Reed et al. (TBME 2009).

Drives the torsion FMU the way the references measured their needles and prints (and plots) two
figures against the inserted length:

- **plateau width**: base travel after a reversal before the tip moves 0.1 deg the new way, the
  width of Fig 3.4's plateaus (the seed: about 80 deg at the start, 150 deg at the final
  insertion, 75 mm). Measured quasi-statically (base swept +-360 deg at 90 deg/s, insertion held)
  and while steering (base swept at lambda2 = 2 pi rad/s while inserting at lambda1 = 5 mm/s, the
  seed's SMC speeds);
- **lag while inserting**: the twist of the tip behind a base turning steadily at lambda2 while
  the needle inserts at lambda1, both directions (Reed et al.: more than 45 deg of lag at 10 cm
  in some phantoms).

for the helical truth with the lung needle's setting (5DOF, 0.68 mm, C_l/C_r 217/29 deg at
35 mm), with the chapter 3 needle's setting (6DOF, 1.24 mm, Fig 3.4's widths), and the frozen
stick_slip model, whose isotropic contact releases the twist while inserting (the reason for the
helical model). The references are drawn from the numbers their texts give (Fig 3.4's caption,
Reed et al.'s 45 deg at 10 cm), not digitized from their figures.

    python tools/plot_torsion_lag.py --out runs/torsion-lag.png [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from components.truth.setting import torsion_parameters  # noqa: E402
from twin.core.component import ComponentContext  # noqa: E402
from twin.fmu.build import build_all  # noqa: E402
from twin.fmu.wrapper import FmuComponent  # noqa: E402

PERIOD_NS = 4_000_000
DT_S = PERIOD_NS * 1e-9
INSERTIONS_MM = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 75.0, 100.0)
FIG_3_4 = ((0.0, 80.0), (75.0, 150.0))
REED_LAG = (100.0, 45.0)


def run(path: Path, base_deg: np.ndarray, insertion_mm: np.ndarray, params: dict) -> np.ndarray:
    """Tip roll (deg) after each 4 ms step."""
    fmu = FmuComponent(
        "torsion", PERIOD_NS, {"fmu": str(path), **params}, ComponentContext("torsion", 0)
    )
    fmu.set_initial_inputs(
        {"base_roll_rad": np.array([0.0]), "insertion_mm": np.array([insertion_mm[0]])}
    )
    tips = np.empty(len(base_deg))
    try:
        fmu.initialize(0)
        for n, (b, s) in enumerate(zip(base_deg, insertion_mm, strict=True)):
            out = fmu.step(
                n * PERIOD_NS,
                {"base_roll_rad": np.array([math.radians(b)]), "insertion_mm": np.array([s])},
            )
            tips[n] = math.degrees(out["tip_roll_rad"][0])
    finally:
        fmu.terminate()
    return tips


def triangle(rate_deg_per_s: float, amplitude_deg: float, legs: int) -> np.ndarray:
    step = rate_deg_per_s * DT_S
    quarter = np.arange(1, round(amplitude_deg / step) + 1) * step
    leg = np.arange(1, round(2 * amplitude_deg / step) + 1) * step
    parts = [quarter]
    for i in range(legs):
        parts.append(amplitude_deg - leg if i % 2 == 0 else -amplitude_deg + leg)
    return np.concatenate(parts)


def plateaus(base: np.ndarray, tip: np.ndarray, insertion: np.ndarray) -> list[tuple[float, float]]:
    """(insertion at the reversal, plateau width) for every reversal."""
    direction = np.sign(np.diff(base))
    reversals = list(np.flatnonzero(direction[1:] != direction[:-1]) + 1)
    out = []
    for start, end in zip(reversals, [*reversals[1:], len(base)], strict=True):
        ahead = np.sign(base[start + 1] - base[start]) * tip[start:end]
        first = int(np.argmax(ahead - np.minimum.accumulate(ahead) > 0.1))
        out.append(
            (float(insertion[start]), abs(float(base[start + max(first - 1, 0)] - base[start])))
        )
    return out


def quasi_static_widths(path: Path, params: dict) -> list[float]:
    base = triangle(90.0, 360.0, 4)
    widths = []
    for s in INSERTIONS_MM:
        insertion = np.full(len(base), s)
        widths.append(
            float(
                np.mean(
                    [w for _, w in plateaus(base, run(path, base, insertion, params), insertion)]
                )
            )
        )
    return widths


def steering_widths(path: Path, params: dict) -> list[tuple[float, float]]:
    """Plateaus of a base swept at lambda2 while inserting at lambda1 from 0 to about 100 mm."""
    base = triangle(360.0, 360.0, 10)
    insertion = 5.0 * DT_S * np.arange(len(base))
    return plateaus(base, run(path, base, insertion, params), insertion)


def steering_lags(path: Path, params: dict) -> dict[str, list[float]]:
    """|twist| at INSERTIONS_MM of a base turning steadily at lambda2 while inserting at lambda1."""
    lead_mm = 10.0  # the steer starts 10 mm before the tissue, so the lag is steady at 0 mm
    n = round((max(INSERTIONS_MM) + lead_mm) / 5.0 / DT_S) + 1
    insertion = -lead_mm + 5.0 * DT_S * np.arange(n)
    out = {}
    for side, sign in (("left", -1.0), ("right", 1.0)):
        base = sign * 360.0 * DT_S * np.arange(1, n + 1)
        twist = base - run(path, base, insertion, params)
        idx = [min(round((s + lead_mm) / 5.0 / DT_S), n - 1) for s in INSERTIONS_MM]
        out[side] = [abs(float(np.mean(twist[max(i - 12, 0) : i + 1]))) for i in idx]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/torsion-lag.png"))
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    args = parser.parse_args()
    built = {r.name: r for r in build_all(ROOT / "fmus")}
    path = built["torsion"].path
    models = {
        "helical, lung needle (5DOF)": torsion_parameters("lung5dof"),
        "helical, chapter 3 needle (6DOF)": torsion_parameters("ch3"),
        "stick_slip (frozen, isotropic)": {"model": "stick_slip"},
    }
    results = {}
    for label, params in models.items():
        results[label] = {
            "quasi_static_plateau_deg": quasi_static_widths(path, params),
            "steering_plateau_deg": steering_widths(path, params),
            "steering_lag_deg": steering_lags(path, params),
        }
    print(f"{'insertion (mm)':<34}" + "".join(f"{s:>7.0f}" for s in INSERTIONS_MM))
    for label, r in results.items():
        print(label)
        print(
            f"  {'plateau, quasi-static (deg)':<32}"
            + "".join(f"{w:7.1f}" for w in r["quasi_static_plateau_deg"])
        )
        for side in ("left", "right"):
            lags = r["steering_lag_deg"][side]
            print(
                f"  {'lag turning ' + side + ', inserting':<32}"
                + "".join(f"{w:7.1f}" for w in lags)
            )
        steering = r["steering_plateau_deg"]
        print(
            "  plateau while steering (insertion mm: deg): "
            + ", ".join(f"{s:.0f}: {w:.0f}" for s, w in steering)
        )
    plot(results, args.out)
    print(f"plot: {args.out}")
    if args.json:
        print(json.dumps({"insertions_mm": INSERTIONS_MM, "models": results}))
    return 0


def plot(results: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    colors = ("tab:blue", "tab:green", "tab:gray")
    for (label, r), color in zip(results.items(), colors, strict=True):
        ax1.plot(
            INSERTIONS_MM,
            r["quasi_static_plateau_deg"],
            "-o",
            color=color,
            ms=3,
            label=f"{label}, quasi-static",
        )
        s, w = zip(*r["steering_plateau_deg"], strict=True)
        ax1.plot(s, w, "x", color=color, label=f"{label}, while steering")
        ax2.plot(
            INSERTIONS_MM,
            r["steering_lag_deg"]["left"],
            "-o",
            color=color,
            ms=3,
            label=f"{label}, turning left",
        )
        ax2.plot(
            INSERTIONS_MM,
            r["steering_lag_deg"]["right"],
            "--",
            color=color,
            label=f"{label}, turning right",
        )
    (s0, w0), (s1, w1) = FIG_3_4
    ax1.plot([s0, s1], [w0, w1], "k:", lw=2.5, label="seed Fig 3.4: 80 -> 150 deg (caption)")
    ax2.annotate(
        "Reed et al. 2009:\n> 45 deg at 10 cm",
        xy=REED_LAG,
        xytext=(55.0, 120.0),
        arrowprops={"arrowstyle": "->"},
    )
    ax2.plot(*REED_LAG, "k^", ms=9)
    ax1.set(
        xlabel="inserted length (mm)",
        ylabel="plateau width (deg)",
        title="Plateau (deadband) width",
    )
    ax2.set(
        xlabel="inserted length (mm)",
        ylabel="lag of the tip (deg)",
        title="Lag turning at 2 pi rad/s, inserting at 5 mm/s",
    )
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5)
    fig.tight_layout()
    fig.savefig(out, dpi=130)


if __name__ == "__main__":
    raise SystemExit(main())
