"""Plan a needle steer in a seeded synthetic lung, replan from a perturbed launch pose, plot it.

    .venv/bin/python tools/plan_demo.py --seed 3 --out runs/plan_demo.png
    .venv/bin/python tools/plan_demo.py --problems 20      # timing over 20 seeded problems

Prints the aiming setting, the plan and replanning times, and saves three orthogonal
projections of the obstacles, the plan, the replan and the target.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from components.planning import (  # noqa: E402
    NeedlePlanner,
    make_synthetic_lung,
    replan_waypoints,
)
from components.rotations import quat_from_rotvec, quat_multiply  # noqa: E402


def perturbed(launch2world: np.ndarray, rng: np.random.Generator, mm: float, deg: float):
    """The launch pose moved by ``N(0, mm)`` per axis and tilted by ``N(0, deg)`` per axis."""
    actual = launch2world.copy()
    actual[:3] += rng.normal(scale=mm, size=3)
    actual[3:] = quat_multiply(actual[3:], quat_from_rotvec(np.radians(deg) * rng.normal(size=3)))
    return actual


def solve(seed: int, error_mm: float, error_deg: float):
    lung = make_synthetic_lung(seed)
    planner = NeedlePlanner(lung.clearance_mm)
    rng = np.random.default_rng(seed)
    command, plan = planner.plan_with_aiming(lung.scope2world, lung.target_mm, rng)
    replan = None
    if plan.success:
        actual = perturbed(plan.trajectory.poses[0], rng, error_mm, error_deg)
        replan = planner.plan(actual, lung.target_mm, rng, replan_waypoints(plan.trajectory))
    return lung, command, plan, replan


def plot(lung, plan, replan, out: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.2))
    obstacles = lung.obstacles
    for ax, (i, j) in zip(axes, [(0, 2), (1, 2), (0, 1)], strict=True):
        for a, b, radius, kind in zip(
            obstacles.starts, obstacles.ends, obstacles.radii, obstacles.kinds, strict=True
        ):
            colour = "tab:red" if kind == "vessel" else "tab:cyan"
            # About 3.1 points per mm in a 100 mm wide panel: the width shows the diameter.
            ax.plot([a[i], b[i]], [a[j], b[j]], color=colour, lw=6.2 * radius, alpha=0.35)
            ax.plot([a[i], b[i]], [a[j], b[j]], color=colour, lw=0.5)
        if plan.success:
            p = plan.trajectory.positions_mm
            ax.plot(p[:, i], p[:, j], "k-", lw=2, label="plan")
            ax.plot(p[0, i], p[0, j], "ko")
            device = np.stack([lung.scope2world[:3], p[0]])
            ax.plot(device[:, i], device[:, j], "b-", lw=2, label="aiming device (chord)")
        if replan is not None and replan.success:
            p = replan.trajectory.positions_mm
            ax.plot(p[:, i], p[:, j], "g--", lw=2, label="replan from actual launch")
        scope = lung.scope2world[:3]
        ax.plot(scope[i], scope[j], "bs", label="scope tip")
        circle = plt.Circle(
            (lung.target_mm[i], lung.target_mm[j]), lung.nodule_radius_mm, color="orange", alpha=0.5
        )
        ax.add_patch(circle)
        ax.plot(
            lung.target_mm[i], lung.target_mm[j], "*", color="darkorange", ms=12, label="target"
        )
        centre = 0.5 * (scope + lung.target_mm)
        ax.set_xlim(centre[i] - 50, centre[i] + 50)
        ax.set_ylim(centre[j] - 50, centre[j] + 50)
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[i] + " (mm)")
        ax.set_ylabel("xyz"[j] + " (mm)")
    axes[0].legend(loc="lower left", fontsize=8)
    fig.suptitle(
        f"synthetic lung seed {lung.seed}: vessels red, airways cyan (band widths to scale)"
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--problems", type=int, default=1, help="seeds seed .. seed+N-1")
    parser.add_argument("--error-mm", type=float, default=0.5, help="launch position error std")
    parser.add_argument("--error-deg", type=float, default=1.5, help="launch tilt error std")
    parser.add_argument("--out", type=Path, default=Path("runs/plan_demo.png"))
    args = parser.parse_args(argv)
    plans, replans = [], []
    for seed in range(args.seed, args.seed + args.problems):
        lung, command, plan, replan = solve(seed, args.error_mm, args.error_deg)
        plans.append(plan)
        if replan is not None:
            replans.append(replan)
        line = f"seed {seed}: plan {'ok' if plan.success else 'FAILED ' + plan.reason}"
        if plan.success:
            traj = plan.trajectory
            line += (
                f" ({plan.method}, {1e3 * plan.planning_time_s:.1f} ms, aim plane "
                f"{math.degrees(command.plane_rad):.1f} deg flexion "
                f"{math.degrees(command.flexion_rad):.1f} deg, {traj.length_mm:.1f} mm, "
                f"{len(traj.segments)} segment(s), clearance {traj.min_clearance_mm:.2f} mm)"
            )
        if replan is not None:
            line += (
                f"; replan {'ok' if replan.success else 'FAILED ' + replan.reason} "
                f"({replan.method or '-'}, {1e3 * replan.planning_time_s:.1f} ms)"
            )
        print(line)
        if seed == args.seed:
            plot(lung, plan, replan, args.out)
    if args.problems > 1:
        for name, results in (("plan", plans), ("replan", replans)):
            times = np.array([r.planning_time_s for r in results]) * 1e3
            ok = sum(r.success for r in results)
            print(
                f"{name}: success {ok}/{len(results)}, time median {np.median(times):.1f} ms, "
                f"max {np.max(times):.1f} ms"
            )
    print(f"figure: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
