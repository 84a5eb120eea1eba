"""Registration study: FRE, TRE against eq 2.7, and ICP before/after (seed section 2.2.8).

    .venv/bin/python tools/registration_study.py [--n 200] [--seed 0] [--n-icp 20] [--json]
                                                 [--out DIR]

(a) independent sphere errors only (:data:`INDEPENDENT_NOISE`) and (b) live fiducials with a
pose error shared by each fiducial's 7 spheres (:data:`LIVE_FIDUCIAL_NOISE`), both with an FRE of
3-4 mm. Prints the TRE summaries and the ICP summary; with ``--out`` writes
``fre_distribution.png``, ``tre_vs_predicted.png`` and ``icp_before_after.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from components.registration.fiducials import INDEPENDENT_NOISE, LIVE_FIDUCIAL_NOISE
from components.registration.study import (
    FiducialStudy,
    IcpTrial,
    run_fiducial_study,
    run_icp_study,
    summarize_icp,
)
from components.registration.transforms import invert_transform, transform_points

CASES = {"independent": INDEPENDENT_NOISE, "live_fiducial": LIVE_FIDUCIAL_NOISE}
LABELS = {
    "independent": "(a) independent sphere errors",
    "live_fiducial": "(b) live fiducials, shared sensor error",
}


def _plot_fre(studies: dict[str, FiducialStudy], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.axvspan(3.0, 4.0, color="0.9", label="seed: typical FRE 3.0-4.0 mm")
    bins = np.linspace(0.0, 7.0, 36)
    for name, study in studies.items():
        ax.hist(study.fre_mm, bins=bins, alpha=0.6, label=LABELS[name])
    ax.set_xlabel("FRE (eq 2.5), mm")
    ax.set_ylabel("registrations")
    ax.set_title(f"FRE over {len(next(iter(studies.values())).fre_mm)} random registrations")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_tre(studies: dict[str, FiducialStudy], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.8))
    for ax, (name, study) in zip(axes, studies.items(), strict=True):
        summary = study.summary()
        predicted, measured = study.predicted_tre_mm, study.true_tre_mm
        ax.scatter(predicted, measured, s=10, alpha=0.5, label="one registration")
        # One registration's TRE is one draw of a chi-like variable: compare RMS per bin.
        edges = np.quantile(predicted, np.linspace(0.0, 1.0, 7))
        index = np.clip(np.searchsorted(edges, predicted, side="right") - 1, 0, len(edges) - 2)
        centres = [np.sqrt(np.mean(predicted[index == k] ** 2)) for k in range(len(edges) - 1)]
        rms = [np.sqrt(np.mean(measured[index == k] ** 2)) for k in range(len(edges) - 1)]
        ax.plot(centres, rms, "ks-", label="RMS true TRE per bin")
        top = max(measured.max(), predicted.max()) * 1.05
        ax.plot([0, top], [0, top], "r--", label="eq 2.7 holds")
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.set_xlabel("predicted RMS TRE, eq 2.7 with FLE from FRE (eq 2.6), mm")
        ax.set_ylabel("true TRE, mm")
        ax.set_title(
            f"{LABELS[name]}\nRMS true/predicted {summary.ratio:.2f}, "
            f"r = {summary.correlation:.2f}, FRE {summary.fre_mean_mm:.2f} mm",
            fontsize=9,
        )
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_icp(trials: list[IcpTrial], path: Path) -> None:
    import matplotlib.pyplot as plt

    shown = trials[0]
    fig, axes = plt.subplots(2, 2, figsize=(11.0, 9.0))
    for ax, (title, ct2em, rms, tre) in zip(
        axes[0],
        (
            (
                "pre-ICP (fiducial registration)",
                shown.fiducial.ct2em,
                shown.result.rms_before_mm,
                shown.tre_before_mm,
            ),
            ("post-ICP", shown.result.model2scene, shown.result.rms_after_mm, shown.tre_after_mm),
        ),
        strict=True,
    ):
        cloud_ct = transform_points(invert_transform(ct2em), shown.cloud_em_mm)
        skeleton = shown.skeleton_ct_mm
        ax.scatter(skeleton[:, 0], skeleton[:, 2], s=2, c="tab:blue", label="skeleton (CT)")
        ax.scatter(
            cloud_ct[:, 0],
            cloud_ct[:, 2],
            s=2,
            c="tab:orange",
            alpha=0.5,
            label="probe cloud (EM, registered)",
        )
        ax.plot(*shown.target_ct_mm[[0, 2]], "k*", ms=12, label="target")
        ax.set_aspect("equal")
        ax.set_xlabel("CT x (lateral), mm")
        ax.set_ylabel("CT z (cranial), mm")
        ax.set_title(
            f"{title}: cloud RMS {rms:.2f} mm, true TRE at target {tre:.2f} mm", fontsize=9
        )
        ax.legend(fontsize=7, loc="lower left")
    ax = axes[1, 0]
    for trial in trials:
        ax.plot(trial.result.rms_history_mm, color="0.6", lw=0.8)
    ax.plot(shown.result.rms_history_mm, color="tab:red", lw=2, label="trial shown above")
    ax.axhline(7.33, color="k", ls=":", label="seed Fig 2.12: 7.33 -> 3.39 mm")
    ax.axhline(3.39, color="k", ls=":")
    ax.set_xlabel("ICP iteration")
    ax.set_ylabel("cloud RMS to skeleton, mm")
    ax.set_title(f"ICP RMS over {len(trials)} trials", fontsize=9)
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    data = [
        [t.result.rms_before_mm for t in trials],
        [t.result.rms_after_mm for t in trials],
        [t.tre_before_mm for t in trials],
        [t.tre_after_mm for t in trials],
    ]
    ax.boxplot(data)
    ax.set_xticks([1, 2, 3, 4], ["RMS pre", "RMS post", "TRE pre", "TRE post"])
    ax.set_ylabel("mm")
    ax.set_title("cloud RMS and true TRE at a peripheral target, pre/post ICP", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=200, help="fiducial registrations per case")
    parser.add_argument("--n-icp", type=int, default=20, help="ICP trials")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the summaries as JSON")
    parser.add_argument("--out", type=Path, help="folder for the PNG figures")
    args = parser.parse_args(argv)

    studies = {name: run_fiducial_study(noise, args.n, args.seed) for name, noise in CASES.items()}
    trials = run_icp_study(args.n_icp, args.seed)
    icp_summary = summarize_icp(trials)
    report = {
        "seed": args.seed,
        "noise": {name: asdict(noise) for name, noise in CASES.items()},
        "tre": {name: asdict(study.summary()) for name, study in studies.items()},
        "icp": asdict(icp_summary),
        "icp_shown_trial": {
            "rms_before_mm": trials[0].result.rms_before_mm,
            "rms_after_mm": trials[0].result.rms_after_mm,
            "tre_before_mm": trials[0].tre_before_mm,
            "tre_after_mm": trials[0].tre_after_mm,
            "iterations": trials[0].result.n_iterations,
        },
    }
    if args.out is not None:
        import matplotlib

        matplotlib.use("Agg")
        args.out.mkdir(parents=True, exist_ok=True)
        _plot_fre(studies, args.out / "fre_distribution.png")
        _plot_tre(studies, args.out / "tre_vs_predicted.png")
        _plot_icp(trials, args.out / "icp_before_after.png")
        report["figures"] = [
            str(args.out / f)
            for f in ("fre_distribution.png", "tre_vs_predicted.png", "icp_before_after.png")
        ]
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    for name, study in studies.items():
        s = study.summary()
        print(
            f"{LABELS[name]}: FRE {s.fre_mean_mm:.2f} mm [{s.fre_p05_mm:.2f}, {s.fre_p95_mm:.2f}]; "
            f"true TRE mean {s.tre_mean_mm:.2f} RMS {s.tre_rms_mm:.2f} mm; eq 2.7 RMS "
            f"{s.predicted_rms_mm:.2f} mm (nominal FLE {s.predicted_nominal_rms_mm:.2f}); "
            f"ratio {s.ratio:.2f} (nominal {s.ratio_nominal:.2f}); r {s.correlation:.2f}; "
            f"r(FRE, TRE) {s.fre_tre_correlation:.2f}"
        )
    shown = report["icp_shown_trial"]
    print(
        f"ICP over {icp_summary.n} trials: cloud RMS {icp_summary.rms_before_mean_mm:.2f} -> "
        f"{icp_summary.rms_after_mean_mm:.2f} mm (mean), true TRE at target "
        f"{icp_summary.tre_before_mean_mm:.2f} -> {icp_summary.tre_after_mean_mm:.2f} mm; "
        f"trial 0: RMS {shown['rms_before_mm']:.2f} -> {shown['rms_after_mm']:.2f} mm, "
        f"TRE {shown['tre_before_mm']:.2f} -> {shown['tre_after_mm']:.2f} mm"
    )
    for figure in report.get("figures", []):
        print(f"wrote {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
