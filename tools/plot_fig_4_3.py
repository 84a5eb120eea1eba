"""Fig 4.3 of the seed: the hinge-limit barrier (eq 4.24) holds the flexure hinge below 20 deg.

Runs the flexure-tip model (Table 4.1 ground truth, ``components.needle.model``) through a
60 mm steer at 10 mm/s with two 180 deg flips, samples it at the 4 ms host-link step with the
FMU's default 1 ms RK4 sub-steps, and saves the hinge angle against insertion with the
``theta_max`` line. Nothing clamps the angle: the barrier alone keeps it below the limit. ::

    python tools/plot_fig_4_3.py --out runs/fig_4_3.png
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from components.needle.model import DEFAULT_MAX_STEP_S, NeedleModel, simulate

H_S = 0.004
SPEED_MM_PER_S = 10.0
LENGTH_MM = 60.0
FLIPS_AT_MM = (20.0, 40.0)
FLIP_DURATION_S = 0.5


def fig_4_3_steer(h_s: float = H_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (s), cumulative insertion (mm) and roll (rad) of the steer, sampled every ``h_s``.

    Insertion at a constant 10 mm/s to 60 mm; at 20 mm and 40 mm the needle rolls by pi over
    0.5 s while it keeps inserting (a flip of the bevel: the hinge straightens and bends the
    other way).
    """
    duration_s = LENGTH_MM / SPEED_MM_PER_S
    t = np.arange(round(duration_s / h_s) + 1) * h_s
    insertion = SPEED_MM_PER_S * t
    roll = np.zeros_like(t)
    for at_mm in FLIPS_AT_MM:
        start_s = at_mm / SPEED_MM_PER_S
        roll += math.pi * np.clip((t - start_s) / FLIP_DURATION_S, 0.0, 1.0)
    return t, insertion, roll


def run(max_step_s: float = DEFAULT_MAX_STEP_S) -> tuple[np.ndarray, np.ndarray, NeedleModel]:
    """Insertion (mm) and hinge angle (rad) at every step of the Fig 4.3 steer, and the model."""
    model = NeedleModel("flexure")
    _, insertion, roll = fig_4_3_steer()
    states = simulate(model, (insertion, roll), H_S, max_step_s)
    hinge = np.array([model.hinge_angle(x) for x in states])
    return insertion, hinge, model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/fig_4_3.png"))
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    insertion, hinge, model = run()
    limit_deg = math.degrees(model.params["theta_max_rad"])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(insertion, np.degrees(hinge), label="hinge angle (z_n to z_t)")
    ax.axhline(limit_deg, color="r", linestyle="--", label=f"limit theta_max = {limit_deg:g} deg")
    for at_mm in FLIPS_AT_MM:
        ax.axvline(at_mm, color="0.6", linestyle=":", linewidth=1)
    ax.set_xlabel("insertion (mm)")
    ax.set_ylabel("hinge angle (deg)")
    ax.set_title(
        "Flexure-tip hinge under the eq 4.24 barrier (Table 4.1 parameters, "
        f"{SPEED_MM_PER_S:g} mm/s, 180 deg flips at {FLIPS_AT_MM[0]:g} and {FLIPS_AT_MM[1]:g} mm)",
        fontsize=8,
    )
    ax.set_ylim(0, limit_deg * 1.15)
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    print(f"max hinge angle {math.degrees(hinge.max()):.4f} deg (limit {limit_deg:g} deg)")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
