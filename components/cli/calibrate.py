"""``twin calibrate RUN.mcap [RUN2.mcap ...]``: calibrate the flexure-tip model on recorded steers.

Each recording is one steer that starts at rest with the hinge straight: the base sensor (6DOF,
behind the hinge) and the tip sensor (5DOF) as ``Pose`` messages. The sensor offsets come from
an offset-test recording (``--offsets-from``, eqs 4.31-4.32) or from the flags.

``twin calibrate RUN.mcap --fit KIND --out FILE`` fits robot-side parameters instead, from one
recording of the calibration bench (``scenarios/calibration/needle-bench.yaml``,
:mod:`components.calibration.robot`): ``tracker-noise``, ``needle-radius`` or ``torsion``. It
writes a calibration file that scenarios reference (``{calibrated: FILE}``,
:mod:`twin.scenario.calibrated`), with how it was made (the bench scenario, seed and ``--set``
read from the recording's metadata) so that it can be made again.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
from pathlib import Path

from components.calibration.flexure import (
    CALIBRATED,
    PRE_CALIBRATION,
    CalibrationError,
    CalibrationOptions,
    calibrate,
)
from components.calibration.recorded import BASE_TOPIC, TIP_TOPIC, read_steer
from components.calibration.robot import FITS, run_fit
from components.calibration.splines import SPACING_UNITS
from components.calibration.steers import SensorOffsets, calibrate_offsets
from twin.recording.reader import open_recording


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate", help="calibrate the flexure-tip model on recorded steers (.mcap)"
    )
    parser.add_argument("recordings", nargs="+", help="MCAP files, one steer each")
    parser.add_argument(
        "--fit",
        choices=("flexure", *FITS),
        default="flexure",
        help="what to fit: the flexure-tip model (default) or a robot-side calibration from a "
        "bench recording",
    )
    parser.add_argument("--out", type=Path, help="with --fit KIND: the calibration file to write")
    parser.add_argument(
        "--tracker", help="with --fit: the 6DOF tracker to read (default: the first)"
    )
    parser.add_argument("--base-topic", default=BASE_TOPIC, help=f"default {BASE_TOPIC}")
    parser.add_argument("--tip-topic", default=TIP_TOPIC, help=f"default {TIP_TOPIC}")
    parser.add_argument(
        "--offsets-from", metavar="TEST.mcap", help="calibrate the sensor offsets on this test"
    )
    defaults = SensorOffsets()
    parser.add_argument("--base-offset-mm", type=float, default=defaults.base_mm,
                        help="l_n (default: the seed prototype's 8.4)")  # fmt: skip
    parser.add_argument("--tip-offset-mm", type=float, default=defaults.tip_mm,
                        help="l_t (default 2.6)")  # fmt: skip
    parser.add_argument("--base-roll-deg", type=float, default=defaults.base_roll_deg,
                        help="theta_n (default 13.1)")  # fmt: skip
    parser.add_argument(
        "--start",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="initial value of a parameter (default: the seed's pre-calibration values)",
    )
    parser.add_argument(
        "--free", default=",".join(CALIBRATED), help="comma-separated parameters to fit"
    )
    options = CalibrationOptions()
    parser.add_argument("--p-speed", type=float, default=options.p_speed,
                        help="csaps p of the insertion-speed spline (0.5)")  # fmt: skip
    parser.add_argument("--p-rotation", type=float, default=options.p_rotation,
                        help="csaps p of the rotation-speed spline (0.88)")  # fmt: skip
    parser.add_argument("--spacing-unit", choices=SPACING_UNITS, default=options.spacing_unit,
                        help="abscissa the csaps p refer to (default samples)")  # fmt: skip
    parser.add_argument("--max-substep-s", type=float, default=options.max_substep_s)
    parser.add_argument("--max-nfev", type=int, default=options.max_nfev)
    parser.add_argument("--no-jit", action="store_true", help="do not compile the model step")
    parser.add_argument("--verbose", action="store_true", help="one stderr line per evaluation")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=main)


def bench_calibration(kind: str, recording: Path, out: Path, tracker: str | None) -> dict:
    """The calibration file's content for one fit of a bench recording."""
    result = run_fit(kind, recording, tracker)
    meta = open_recording(recording).metadata.get("twin.run", {})
    scenario = meta.get("scenario_path", "")
    made_by: dict[str, object] = {"fit": kind}
    if scenario:
        made_by["scenario"] = os.path.relpath(scenario, out.resolve().parent)
    made_by["seed"] = int(meta.get("seed", "0"))
    overrides = ast.literal_eval(meta.get("overrides", "{}") or "{}")
    made_by["set"] = [
        f"{comp}.{param}={json.dumps(value)}"
        for comp, params in sorted(overrides.items())
        for param, value in sorted(params.items())
    ]
    if tracker:
        made_by["tracker"] = tracker
    return {
        "calibration": kind,
        "made_by": made_by,
        "parameters": result["parameters"],
        "fit": result["fit"],
    }


def write_calibration(content: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(content, indent=2) + "\n", encoding="utf-8")


def main(args: argparse.Namespace) -> int:
    if args.fit != "flexure":
        if len(args.recordings) != 1 or args.out is None:
            raise CalibrationError(f"--fit {args.fit}: expected one recording and --out FILE")
        content = bench_calibration(args.fit, Path(args.recordings[0]), args.out, args.tracker)
        write_calibration(content, args.out)
        if args.json:
            print(json.dumps(content))
        else:
            values = ", ".join(f"{k} {v}" for k, v in content["parameters"].items())
            print(f"{args.out}: {values}")
        return 0
    records = [
        read_steer(path, base_topic=args.base_topic, tip_topic=args.tip_topic)
        for path in args.recordings
    ]
    if args.offsets_from:
        test = read_steer(args.offsets_from, base_topic=args.base_topic, tip_topic=args.tip_topic)
        offsets = calibrate_offsets(test)
    else:
        offsets = SensorOffsets(args.base_offset_mm, args.tip_offset_mm, args.base_roll_deg)
    free = tuple(n.strip() for n in args.free.split(",") if n.strip())
    start = dict(PRE_CALIBRATION)
    for item in args.start:
        name, sep, value = item.partition("=")
        if not sep:
            raise CalibrationError(f"--start: expected NAME=VALUE, got {item!r}")
        try:
            start[name.strip()] = float(value)
        except ValueError as exc:
            raise CalibrationError(f"--start {item!r}: expected a number after '='") from exc
    options = CalibrationOptions(
        free=free,
        start=start,
        p_speed=args.p_speed,
        p_rotation=args.p_rotation,
        spacing_unit=args.spacing_unit,
        max_substep_s=args.max_substep_s,
        max_nfev=args.max_nfev,
        jit=not args.no_jit,
    )
    progress = (lambda line: print(line, file=sys.stderr)) if args.verbose else None
    result = calibrate(records, offsets, options, progress)
    report = {
        "recordings": list(args.recordings),
        "steers": len(records),
        "samples": int(sum(len(r.times_ns) for r in records)),
        "offsets": {
            "base_mm": offsets.base_mm,
            "tip_mm": offsets.tip_mm,
            "base_roll_deg": offsets.base_roll_deg,
        },
        "params": result.params,
        "start": result.start,
        "cost": result.cost,
        "optimality": result.optimality,
        "rms_position_mm": result.rms_position_mm,
        "rms_angle_deg": result.rms_angle_deg,
        "jacobian_singular_values": result.jacobian_singular_values,
        "evaluations": result.nfev,
        "message": result.message,
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{len(records)} steers, {report['samples']} samples; offsets l_n {offsets.base_mm:.3f} "
          f"mm, l_t {offsets.tip_mm:.3f} mm, theta_n {offsets.base_roll_deg:.3f} deg")  # fmt: skip
    print(f"{'parameter':14} {'start':>10} {'calibrated':>12}")
    for name in result.free:
        print(f"{name:14} {result.start[name]:10.5g} {result.params[name]:12.6g}")
    print(f"rms error: position {result.rms_position_mm:.4f} mm, hinge angle "
          f"{result.rms_angle_deg:.4f} deg; first-order optimality {result.optimality:.3g}; "
          f"{result.nfev} evaluations ({result.message})")  # fmt: skip
    return 0
