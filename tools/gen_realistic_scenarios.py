"""Write the realistic scenarios from the idealised ones and components.truth.setting.

Each ``scenarios/realistic-*.yaml`` is an idealised scenario of the same experiment (the robot,
its wiring, its stop rule, its calibrations' roles) with the truth replaced by the realistic
truth world: every truth value comes from :mod:`components.truth.setting`, so the experiments
share one setting by construction. ``tests/unit/test_realistic_scenarios.py`` regenerates them
and finds them equal: edit the setting or this file, never the generated scenarios.

    python tools/gen_realistic_scenarios.py            # rewrite scenarios/realistic-*.yaml
    python tools/gen_realistic_scenarios.py --out DIR  # write them elsewhere (the test)
"""

# ruff: noqa: E501  (the generated YAML's comments and descriptions are long literal lines)
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from components.truth import setting as S  # noqa: E402

OUT = ROOT / "scenarios"


def block(params, indent=6):
    pad = " " * indent
    out = []
    for k, v in params.items():
        out.append(f"{pad}{k}: {json.dumps(v) if not isinstance(v, str) else v}")
    return "\n".join(out)


def replace_component(text, name, new_block):
    """Replace the component block `  name:` ... up to the next `  other:` at the same indent."""
    pattern = re.compile(rf"^  {re.escape(name)}:\n(?:    .*\n|\s*#.*\n)*", re.M)
    m = pattern.search(text)
    assert m, name
    return text[: m.start()] + new_block + text[m.end() :]


def torsion_block(needle, tissue):
    return (
        "  torsion:\n    fmu: ../fmus/build/torsion.fmu\n    period: 4 ms\n"
        "    # truth: the helical torsion, components.truth.setting"
        f".torsion_parameters({needle!r}, {tissue!r})\n"
        "    parameters:\n" + block(S.torsion_parameters(needle, tissue)) + "\n"
    )


def needle_block(tissue):
    return (
        "  needle:\n    fmu: ../fmus/build/needle.fmu\n    period: 4 ms\n"
        "    # truth: the flexure-tip needle (Table 4.3), components.truth.setting.needle_parameters()\n"
        "    parameters:\n" + block(S.needle_parameters()) + "\n"
        "  curvature:\n    class: components.needle.tissue:TissueCurvature\n    period: 4 ms\n"
        f"    # truth: the tissue's curvature, components.truth.setting.curvature_parameters({tissue!r})\n"
        "    parameters:\n" + block(S.curvature_parameters(tissue)) + "\n"
    )


def tracker_block(name, sensor, extra=None, comment=None):
    params = S.tracker_parameters(sensor if sensor != "3dof" else "6dof")
    if sensor == "3dof":
        params.update({"sensor": "3dof", "noise_std_mm": 0.5})
        del params["noise_std_deg"]
    params.update(extra or {})
    note = comment or f"components.truth.setting.tracker_parameters({sensor!r})"
    return (
        f"  {name}:\n    class: components.tracking.distortion:DistortedAuroraTracker\n"
        f"    period: 25 ms\n    # truth in the sensor: {note}\n"
        "    parameters:\n" + block(params) + "\n"
    )


def scorer_block():
    return (
        "  scorer:\n    # the targeting error as the seed measured it: the tracked tip against the target\n"
        "    class: components.needle.scoring:MeasuredTargetingScorer\n    period: 25 ms\n"
    )


def launch_block():
    return (
        "  launch:\n    # truth: the aiming device's launch error, components.truth.setting.LAUNCH_PARAMETERS\n"
        "    class: components.planning.launch:LaunchJoint\n    period: 4 ms\n"
        "    parameters:\n" + block(S.LAUNCH_PARAMETERS) + "\n"
    )


def add_components(text, blocks):
    i = text.index("\nservices:") if "\nservices:" in text else text.index("\nconnections:")
    return text[:i] + "\n" + "".join(blocks).rstrip("\n") + text[i:]


def calibrations(text, needle):
    for old, new in (
        ("torsion-stick-slip.json", f"realistic-{needle}-torsion.json"),
        ("needle-radius.json", f"realistic-{needle}-needle-radius.json"),
        ("tracker-noise.json", f"realistic-{needle}-tracker-noise.json"),
    ):
        text = text.replace(f"../calibration/{old}", f"../calibration/{new}")
    return text


def header(title, lines):
    return "# " + title + "\n" + "".join(f"# {line}\n" if line else "#\n" for line in lines)


COMMON = [
    "",
    "The realistic truth world (docs/truth-world.md): the same robot as the idealised scenario",
    "(its models and every robot-side parameter from the calibration bench run on this truth:",
    "calibration/realistic-NEEDLE-*.json), and a truth apart from them: the flexure-tip needle",
    "(Table 4.3) with the tissue's curvature, the helical torsion (asymmetric, growing, stick-slip,",
    "windup kept while inserting), the Aurora's static field error, the bronchoscope's distortion,",
    "one frame of latency and dropouts. Every truth value is components.truth.setting's, set once",
    "for all experiments (tests/unit/test_realistic_scenarios.py checks it).",
    "scorer.measured_error_mm is the targeting error as the seed measured it (tracked tip to the",
    "target, EM frame).",
]


def strip_header(text):
    return text[text.index("name:") :]


def make(
    base,
    name,
    description,
    needle,
    tissue,
    sensor,
    title,
    notes,
    estimators,
    target_src,
    tracker="tracker",
    duration=None,
    lung=False,
    extra_trackers=(),
    extra=None,
):
    text = strip_header((ROOT / "scenarios" / base).read_text())
    text = re.sub(r"^name: .*$", f"name: {name}", text, count=1, flags=re.M)
    text = re.sub(r"^description: .*$", f"description: {description}", text, count=1, flags=re.M)
    if duration:
        text = re.sub(r"^duration: .*$", f"duration: {duration}", text, count=1, flags=re.M)
    text = replace_component(text, "torsion", torsion_block(needle, tissue))
    text = replace_component(text, "needle", needle_block(tissue))
    text = replace_component(text, tracker, tracker_block(tracker, sensor))
    for tname, tsensor, tparams in extra_trackers:
        text = replace_component(text, tname, tracker_block(tname, tsensor, tparams))
    blocks = [scorer_block()]
    if lung:
        blocks.append(launch_block())
    text = add_components(text, blocks)
    text = calibrations(text, needle)
    # the needle's insertion also drives the tissue curvature
    m = re.search(r"^  - (\S+) -> needle\.insertion_mm\n", text, re.M)
    text = text.replace(
        m.group(0),
        m.group(0)
        + f"  - {m.group(1)} -> curvature.insertion_mm\n"
        + "  - curvature.curvature_scale -> needle.curvature_scale\n"
        + "  - curvature.friction_scale -> torsion.friction_scale\n",
    )
    text = text.replace(
        "\nphases:",
        f"  - {tracker}.measured_tip2em -> scorer.measured_tip2em\n"
        f"  - {tracker}.status -> scorer.status\n"
        f"  - {target_src} -> scorer.target\n\nphases:",
        1,
    )
    if lung:
        # the needle's FMU output is the tip in the launch frame as planned; the joint moves it
        text = re.sub(
            r"^  - needle\.tip2em -> (\S+?)(: \{.*\})?\n",
            lambda mm: f"  - launch.tip2out -> {mm.group(1)}{mm.group(2) or ''}\n",
            text,
            flags=re.M,
        )
        text = text.replace("\nphases:", "  - needle.tip2em -> launch.tip2launch\n\nphases:", 1)
    if extra:
        text = calibrations(extra(text), needle)
    text = text.replace("  ekf_error:\n", "  estimate_error:\n").replace(
        "-> ekf_error.", "-> estimate_error."
    )
    head = header(title, [*notes, *[c.replace("NEEDLE", needle) for c in COMMON]])
    (OUT / f"{name}.yaml").write_text(head + text)


# ------------------------------------------------------------------ planner in the static lung
def planner_blocks(launch_source):
    def extra(text):
        comps = (
            "  vessels:\n    # truth: vessels crossing the straight path, as in vivo (the planner sees them"
            " through\n    # the CT and the registration)\n"
            "    class: components.planning.vessels:VesselAnatomy\n    period: 25 ms\n"
            "    parameters: {n_vessels: 2, margin_mm: 2.0}\n"
            "  plan:\n    class: components.planning.trigger:PlanNow\n    period: 25 ms\n"
            "    parameters: {active_phases: [steer]}\n"
            "  planner:\n    class: components.planning.stage:PlanningStage\n    period: 25 ms\n"
            "    parameters: {margin_mm: 2.0, min_radius_mm: {calibrated: ../calibration/realistic-NEEDLE-needle-radius.json, key: radius_mm}}\n"
            "  clearance:\n    class: components.planning.vessels:ClearanceMonitor\n    period: 4 ms\n"
            "    parameters: {active_phases: [steer]}\n"
        )
        i = text.index("  setpoint:\n")
        text = text[:i] + comps + text[i:]
        text = text.replace(
            "  - registration.target_registered -> controller.target\n",
            "  - planner.waypoint -> controller.target\n",
        )
        text = text.replace(
            "  - scan.target_ct -> registration.target_ct\n",
            "  - scan.target_ct -> registration.target_ct\n"
            "  - target.target -> vessels.target\n"
            "  - vessels.vessels -> scan.vessels_tissue\n"
            "  - scan.vessels_ct -> registration.vessels_ct\n"
            "  - plan.plan_window -> planner.plan_window\n"
            "  - registration.target_registered -> planner.target\n"
            "  - registration.vessels_registered -> planner.vessels\n"
            f"  - {launch_source} -> planner.launch2em\n"
            "  - launch.tip2out -> clearance.tip2em\n"
            "  - vessels.vessels -> clearance.vessels\n",
        )
        return text

    return extra


def needle_name(text, needle):
    return text.replace("realistic-NEEDLE-", f"realistic-{needle}-")


# ----------------------------------------------------------------------------------- in vivo
def invivo_extra(text):
    text = text.replace(
        "  tissue:\n    class: components.lung.tissue:TissueCoupling\n    period: 4 ms\n"
        "    parameters: {target_tissue_mm: [5.0, -4.0, 60.0]}\n",
        "  tissue:\n    # truth: the live lung beyond the ventilator (heartbeat, breathing scope tip, the CT\n"
        "    # at another volume), components.truth.setting.INVIVO_TISSUE_PARAMETERS\n"
        "    class: components.lung.cardiac:BeatingTissueCoupling\n    period: 4 ms\n"
        "    parameters:\n      target_tissue_mm: [5.0, -4.0, 60.0]\n"
        + block(S.INVIVO_TISSUE_PARAMETERS)
        + "\n",
    )
    assert "BeatingTissueCoupling" in text
    text = text.replace(
        "    parameters: {target_mode: leaf, noise: live}\n",
        "    # the lung moved against the chest wall since the CT (ICP from 7.3 mm, section 2.3.5)\n"
        "    parameters: {target_mode: leaf, noise: live, lung_motion: true}\n",
    )
    assert "lung_motion: true" in text
    text = text.replace(
        "      metal_center_mm: [0.0, 0.0, -14.0]\n",
        "      metal_center_mm: [0.0, 0.0, -14.0]\n      metal_moves: true\n",
        1,
    )
    text = text.replace("\nphases:", "  - tissue.scope2em -> tracker.metal2em\n\nphases:", 1)
    return text


# ------------------------------------------------------------- text surgery for the variants
def drop_components(text, names):
    for name in names:
        pattern = re.compile(rf"^  {re.escape(name)}:\n(?:    .*\n|\s*#.*\n)*", re.M)
        text = pattern.sub("", text, count=1)
    return text


def drop_connections(text, names):
    lines = text.splitlines(keepends=True)
    keep = []
    for line in lines:
        m = re.match(r"^  - (\w+)\.\S+ -> (\w+)\.", line)
        if m and (m.group(1) in names or m.group(2) in names):
            continue
        keep.append(line)
    return "".join(keep)


SMC = (
    "  controller:\n    class: components.controllers:SlidingModeController\n    period: 25 ms\n"
    "    parameters: {insertion_speed_mm_per_s: 5.0, rotation_speed_rad_per_s: 6.283185307179586}\n"
)


def learned_service(kind, model):
    sensor_note = "AxangNet (seed 3.5)" if kind == "axangnet" else "QuatNet3D (seed 3.7)"
    extra = "axis_source: measured, " if kind == "axangnet" else ""
    cls = "AxangNetEstimator" if kind == "axangnet" else "QuatNet3DEstimator"
    return (
        f"  {kind}:\n    # {sensor_note}, trained on the realistic twin's gelatin steers "
        "(docs/learned-estimators.md)\n"
        f"    class: components.estimators.learned.services:{cls}\n    period: 25 ms\n"
        f"    parameters: {{model: {model}, {extra}active_phases: [warmup, steer]}}\n"
    )


def to_continuous(text, estimator_block, estimator, feed):
    """Swap the EKF family and the piece-wise controller for `estimator` + continuous SMC."""
    text = drop_components(
        text,
        [
            "ekf",
            "rigid",
            "lookup",
            "controller",
            "ekf_error",
            "rigid_error",
            "lookup_error",
            "estimate_error",
        ],
    )
    services = estimator_block + SMC
    text = text.replace("services:\n", "services:\n" + services, 1)
    text = drop_connections(
        text, {"rigid", "lookup", "rigid_error", "lookup_error", "ekf_error", "estimate_error"}
    )
    text = text.replace("ekf.estimated_tip2em", f"{estimator}.estimated_tip2em")
    text = text.replace("-> ekf.", f"-> {estimator}.")
    text = re.sub(rf"^  - \S+ -> {estimator}\.steer_enable\n", "", text, flags=re.M)
    text = drop_connections(text, {"controller_base_roll_dummy"})
    text = text.replace("  - setpoint.base_roll_rad -> controller.base_roll_rad\n", "")
    return text


def error_monitor(name, truth_source, estimator):
    comp = (
        f"  {name}:\n    class: components.estimators:AngularErrorMonitor\n    period: 25 ms\n"
        "    parameters: {active_phases: [steer]}\n"
    )
    conns = (
        f"  - {truth_source} -> {name}.true_tip2em\n"
        f"  - {estimator}.estimated_tip2em -> {name}.estimated_tip2em\n"
    )
    return comp, conns


def add_component_block(text, comp):
    i = text.index("\nservices:")
    return text[:i] + "\n" + comp.rstrip("\n") + text[i:]


def add_connections(text, conns):
    return text.replace("\nphases:", conns + "\nphases:", 1)


def exvivo_variant(
    name,
    description,
    title,
    notes,
    needle,
    sensor_block_fn,
    estimator,
    est_block,
    scorer_tracker="tracker",
    learned=False,
):
    text = strip_header((OUT / "realistic-exvivo-5dof-piecewise.yaml").read_text())
    text = re.sub(r"^name: .*$", f"name: {name}", text, count=1, flags=re.M)
    text = re.sub(r"^description: .*$", f"description: {description}", text, count=1, flags=re.M)
    text = re.sub(r"^duration: .*$", "duration: 60 s", text, count=1, flags=re.M)
    text = replace_component(text, "torsion", torsion_block(needle, "exvivo"))
    text = text.replace("realistic-lung5dof-", f"realistic-{needle}-")
    text = sensor_block_fn(text)
    if estimator is None:
        text = drop_components(
            text,
            [
                "ekf",
                "rigid",
                "lookup",
                "controller",
                "ekf_error",
                "rigid_error",
                "lookup_error",
                "estimate_error",
            ],
        )
        text = text.replace("services:\n", "services:\n" + SMC, 1)
        text = drop_connections(
            text,
            {
                "rigid",
                "lookup",
                "rigid_error",
                "lookup_error",
                "ekf_error",
                "ekf",
                "estimate_error",
            },
        )
        text = text.replace("  - setpoint.base_roll_rad -> controller.base_roll_rad\n", "")
        text = add_connections(
            text,
            "  - tracker.measured_tip2em -> controller.tip2em\n"
            "  - tracker.measured_tip2em -> stop.tip2em\n"
            "  - tracker.measured_tip2em -> planner.launch2em\n",
        )
    else:
        text = to_continuous(text, est_block, estimator, None)
        comp, conns = error_monitor("estimate_error", "launch.tip2out", estimator)
        text = add_component_block(text, comp)
        text = add_connections(text, conns)
    if learned:
        text = text.replace(
            '  - {name: homing, until: "transmission.homed >= 1"}\n',
            '  - {name: homing, until: "transmission.homed >= 1"}\n'
            "  - {name: warmup, until: warmup.warmup_done}\n",
        )
        text = text.replace(
            "  target:\n",
            "  warmup:\n    class: components.estimators.learned:WarmupTimer\n"
            "    period: 25 ms\n    parameters: {steps: 50}\n  target:\n",
            1,
        )
    if scorer_tracker != "tracker":
        text = text.replace(
            "  - tracker.measured_tip2em -> scorer.measured_tip2em\n  - tracker.status -> scorer.status\n",
            f"  - {scorer_tracker}.measured_tip2em -> scorer.measured_tip2em\n  - {scorer_tracker}.status -> scorer.status\n",
        )
    head = header(title, [*notes, *[c.replace("NEEDLE", needle) for c in COMMON]])
    (OUT / f"{name}.yaml").write_text(head + text)


def sensor_6dof(text):
    return replace_component(text, "tracker", tracker_block("tracker", "6dof"))


def sensor_5dof_coil(text):
    return replace_component(
        text,
        "tracker",
        tracker_block(
            "tracker",
            "5dof",
            {"field_stream": "tracker"},
            "the chapter 3 needle's 6DOF coil read as 5DOF",
        ),
    )


# The 3DOF feedback in closed loop is the coil's position with its own jitter: section 3.8.3
# steered on the EM tracker; the fluoroscope's 0.5 mm was the training data's augmentation (3.7.1).
THREE_DOF_FEEDBACK = {"field_stream": "coil", "noise_std_mm": 0.1}
THREE_DOF_NOTE = "the coil's position as the 3DOF feedback (section 3.8.3; the fluoroscope's 0.5 mm was the training's augmentation, 3.7.1)"


def sensor_3dof_coil(text):
    coil = tracker_block("coil", "6dof", None, "the needle's 6DOF coil, what the seed scored with")
    three = tracker_block(
        "tracker",
        "3dof",
        THREE_DOF_FEEDBACK,
        THREE_DOF_NOTE,
    )
    text = replace_component(text, "tracker", three + coil)
    text = text.replace(
        "  - launch.tip2out -> tracker.true_tip2em\n",
        "  - launch.tip2out -> tracker.true_tip2em\n  - launch.tip2out -> coil.true_tip2em\n",
    )
    return text


# --------------------------------------------------------- gelatin: learned and the ch3 EKF
def gelatin_learned(base, name, description, title, notes, estimator, model, monitor, three=False):
    def extra(text):
        if three:
            coil = tracker_block(
                "coil", "6dof", None, "the needle's 6DOF coil, what the seed scored with"
            )
            text = replace_component(
                text,
                "tracker",
                tracker_block(
                    "tracker",
                    "3dof",
                    THREE_DOF_FEEDBACK,
                    THREE_DOF_NOTE,
                )
                + coil,
            )
            text = text.replace(
                "  - needle.tip2em -> tracker.true_tip2em\n",
                "  - needle.tip2em -> tracker.true_tip2em\n  - needle.tip2em -> coil.true_tip2em\n",
            )
            text = text.replace(
                "  - tracker.measured_tip2em -> scorer.measured_tip2em\n  - tracker.status -> scorer.status\n",
                "  - coil.measured_tip2em -> scorer.measured_tip2em\n  - coil.status -> scorer.status\n",
            )
        else:
            text = replace_component(
                text,
                "tracker",
                tracker_block(
                    "tracker",
                    "5dof",
                    {**S.tracker_parameters("6dof"), "sensor": "5dof"},
                    "the chapter 3 needle's 6DOF coil read as 5DOF",
                ),
            )
        text = re.sub(
            rf"(  {estimator}:\n    class: .*\n    period: 25 ms\n    parameters: \{{model: ){estimator}",
            rf"\g<1>{model}",
            text,
        )
        assert model in text, model
        text = text.replace(f"  {monitor}:\n", "  estimate_error:\n")
        text = text.replace(f"-> {monitor}.", "-> estimate_error.")
        return text

    make(
        base,
        name,
        description,
        "ch3",
        "gelatin",
        "6dof",
        title,
        notes,
        [estimator],
        "target.target",
        extra=extra,
    )


def ekf_ch3(text):
    text = replace_component(
        text,
        "tracker",
        tracker_block(
            "tracker",
            "5dof",
            {**S.tracker_parameters("6dof"), "sensor": "5dof"},
            "the chapter 3 needle's 6DOF coil read as 5DOF",
        ),
    )
    text = text.replace("  ekf_error:\n", "  estimate_error:\n").replace(
        "-> ekf_error.", "-> estimate_error."
    )
    return text


# ------------------------------------------------------- the calibration benches, on the truth
def bench(needle, note):
    text = (ROOT / "scenarios" / "calibration" / "needle-bench.yaml").read_text()
    text = strip_header(text)
    text = text.replace("name: needle-bench", f"name: realistic-needle-bench-{needle}")
    text = re.sub(
        r"^description: .*$",
        f"description: Calibration bench on the realistic truth, {needle} needle in gelatin, scripted motion",
        text,
        count=1,
        flags=re.M,
    )
    text = replace_component(text, "torsion", torsion_block(needle, "gelatin"))
    text = replace_component(text, "needle", needle_block("gelatin"))
    text = text.replace("../fmus/build/torsion.fmu", "../../fmus/build/torsion.fmu")
    text = text.replace("../fmus/build/needle.fmu", "../../fmus/build/needle.fmu")
    text = replace_component(text, "tracker", tracker_block("tracker", "6dof"))
    text = replace_component(
        text, "tracker5", tracker_block("tracker5", "5dof", {"field_stream": "tracker"})
    )
    text = replace_component(
        text, "tracker3", tracker_block("tracker3", "3dof", {"field_stream": "tracker"})
    )
    m = re.search(r"^  - (\S+) -> needle\.insertion_mm\n", text, re.M)
    text = text.replace(
        m.group(0),
        m.group(0)
        + f"  - {m.group(1)} -> curvature.insertion_mm\n"
        + "  - curvature.curvature_scale -> needle.curvature_scale\n"
        + "  - curvature.friction_scale -> torsion.friction_scale\n",
    )
    head = header(
        "The calibration bench of needle-bench.yaml (docs/calibration-bench.md) on the realistic truth",
        [
            f"world (components.truth.setting, docs/truth-world.md): {note}, the flexure-tip",
            "needle in gelatin, the helical torsion truth, Aurora coils with their static field error,",
            "the bronchoscope's distortion and latency. Its recording calibrates every robot-side",
            "parameter of the realistic scenarios that use this needle, as the real team would on the bench:",
            f"  twin run scenarios/calibration/realistic-needle-bench-{needle}.yaml --out runs/",
            f"  twin calibrate runs/realistic-needle-bench-{needle}-1.mcap --fit torsion \\",
            f"      --out calibration/realistic-{needle}-torsion.json",
            f"  twin calibrate runs/realistic-needle-bench-{needle}-1.mcap --fit needle-radius \\",
            f"      --out calibration/realistic-{needle}-needle-radius.json",
            f"  twin calibrate runs/realistic-needle-bench-{needle}-1.mcap --fit tracker-noise \\",
            f"      --out calibration/realistic-{needle}-tracker-noise.json",
        ],
    )
    (OUT / "calibration").mkdir(parents=True, exist_ok=True)
    (OUT / "calibration" / f"realistic-needle-bench-{needle}.yaml").write_text(head + text)


def piecewise_estimators(text):
    """The EKF and the lookup baseline of gelatin-5dof-ekf-piecewise (the static, quasi-static
    plateau deadband the piece-wise controller turns through) in place of the continuous
    scenario's: the central finding compares the two controllers with the same EKF."""
    source = (ROOT / "scenarios" / "gelatin-5dof-ekf-piecewise.yaml").read_text()
    for name in ("ekf", "lookup"):
        m = re.search(rf"^  {name}:\n(?:    .*\n|\s*#.*\n)*", source, re.M)
        text = replace_component(text, name, m.group(0))
    return text


def generate(out: Path) -> list[Path]:
    """Write every realistic scenario into ``out``; their paths."""
    global OUT
    OUT = Path(out)
    OUT.mkdir(parents=True, exist_ok=True)
    make(
        "gelatin-5dof-ekf.yaml",
        "realistic-gelatin-5dof-ekf",
        "Realistic truth, gelatin, helical lung needle, 5DOF Aurora, EKF + continuous SMC",
        "lung5dof",
        "gelatin",
        "5dof",
        "Realistic twin: continuous SMC with the 5DOF deadband EKF on the helical needle in gelatin.",
        [
            "The seed's central finding (sections 2.3.3, 3.1.2): on the helical needle, continuous SMC with",
            "the model-based EKF breaks down; piece-wise SMC (realistic-gelatin-5dof-ekf-piecewise) was",
            "built for it. The same EKF as there (the static deadband of the quasi-static plateau, the",
            "seed's 'prior method' of section 2.3.2) and the same targets (45-55 mm), so the two compare.",
        ],
        ["ekf", "rigid", "lookup"],
        "target.target",
        duration="60 s",
        extra=lambda t: piecewise_estimators(
            t.replace(
                "insertion_mm: [40, 75], bounding_radius_mm: 200",
                "insertion_mm: [45, 55], bounding_radius_mm: 200",
            )
        ),
    )
    make(
        "gelatin-5dof-ekf-piecewise.yaml",
        "realistic-gelatin-5dof-ekf-piecewise",
        "Realistic truth, gelatin, helical lung needle, 5DOF Aurora, EKF + piece-wise SMC",
        "lung5dof",
        "gelatin",
        "5dof",
        "Realistic twin: piece-wise SMC with the 5DOF deadband EKF on the helical needle in gelatin.",
        [
            "Seed section 2.3.3: 10 mm pure-insertion segments, the base turned through the calibrated",
            "deadband between them; 'usually under 4 mm' over about 50 mm.",
        ],
        ["ekf", "rigid", "lookup"],
        "target.target",
        duration="150 s",
    )
    make(
        "gelatin-dataset.yaml",
        "realistic-gelatin-dataset",
        "Realistic truth, training steer for AxangNet and QuatNet3D (6DOF SMC, chapter 3 needle)",
        "ch3",
        "gelatin",
        "6dof",
        "Realistic twin: one training steer for the learned estimators (seed sections 3.5.1, 3.8.1).",
        [
            "Continuous SMC on the 6DOF coil steers the chapter 3 helical needle (1.24 mm) to a target",
            "in the reachable cone; the same coil read as 5DOF (AxangNet's input) and with the",
            "fluoroscope's 0.5 mm (QuatNet3D's) feed the probe, which records what a service reads (one",
            "frame late, as the estimators do) with the truth:",
            "  twin dataset --scenario scenarios/realistic-gelatin-dataset.yaml --out datasets/realistic",
        ],
        [],
        "target.target",
        extra_trackers=(
            ("tracker5", "5dof", {"field_stream": "tracker"}),
            ("tracker3", "3dof", {"field_stream": "tracker"}),
        ),
    )
    make(
        "exvivo-lung-5dof-piecewise.yaml",
        "realistic-exvivo-5dof-piecewise",
        "Realistic truth, ex vivo inflated lung, fiducials + ICP, planner, helical lung needle, 5DOF EKF + piece-wise SMC",
        "lung5dof",
        "exvivo",
        "5dof",
        "Realistic twin: ex vivo inflated porcine lung, 5DOF EKF + piece-wise SMC (seed section 2.3.4).",
        [
            "Fiducial + ICP registration, a plan around the vessels the registration places (the needle",
            "stage of the seed's 3-stage plan, re-planned from the needle's sensed pose), 10 random",
            "targets in the seed (3.67 mm mean, EM tracker frame). Lung truth: the inflated lung's",
            "tighter radius, layers and fluid-filled septa; the aiming device's launch error (launch:",
            "LaunchJoint); targets 40-75 mm deep (the seed's steers).",
        ],
        ["ekf", "rigid", "lookup"],
        "registration.target_registered",
        duration="150 s",
        lung=True,
        extra=lambda t: needle_name(
            planner_blocks("ekf.estimated_tip2em")(
                t.replace(
                    "insertion_mm: [45, 55], bounding_radius_mm: 200",
                    "insertion_mm: [40, 75], bounding_radius_mm: 200",
                )
            ),
            "lung5dof",
        ),
    )
    make(
        "invivo-lung-breathhold.yaml",
        "realistic-invivo-5dof-piecewise",
        "Realistic truth, in vivo breathing lung, breath-hold gating, helical lung needle, 5DOF EKF + piece-wise SMC",
        "lung5dof",
        "invivo",
        "5dof",
        "Realistic twin: in vivo breath-hold steering (seed section 2.3.5), 5DOF EKF + piece-wise SMC.",
        [
            "invivo-lung-breathhold on the realistic truth: the seed's 3 steers (3.4, 1.78, 1.88 mm, EM",
            "tracker frame). Lung truth beyond the ventilator: cardiac motion, the scope tip riding half",
            "the airway's motion (and the tracker's distortion with it), the CT at another lung volume;",
            "the inflated lung's tighter radius, layers and septa; the aiming device's launch error.",
        ],
        ["ekf"],
        "registration.target_registered",
        duration="400 s",
        lung=True,
        extra=invivo_extra,
    )
    exvivo_variant(
        "realistic-exvivo-6dof-planner",
        "Realistic truth, ex vivo inflated lung, fiducials + ICP, planner, chapter 3 needle, 6DOF Aurora + continuous SMC",
        "Realistic twin: ex vivo inflated porcine lung, 6DOF system, planner + SMC (seed section 2.3.1).",
        [
            "The 6DOF needle (the chapter 3 helical needle with a 6DOF coil in its tip) steered by",
            "continuous SMC on the tracked pose along the plan around the registered vessels; the seed's",
            "14 trials: 1.92 mm mean, EM tracker frame.",
        ],
        "ch3",
        sensor_6dof,
        None,
        None,
    )
    exvivo_variant(
        "realistic-exvivo-5dof-axangnet",
        "Realistic truth, ex vivo inflated lung, planner, chapter 3 needle, AxangNet + continuous SMC",
        "Realistic twin: AxangNet in ex vivo inflated porcine lung (seed section 3.8.5).",
        [
            "AxangNet trained on the realistic twin's gelatin steers, on the 6DOF coil read as 5DOF,",
            "continuous SMC along the plan; the seed's 3 steers: 1.60 mm, 9.20 deg.",
        ],
        "ch3",
        sensor_5dof_coil,
        "axangnet",
        learned_service("axangnet", "realistic-axangnet"),
        learned=True,
    )
    exvivo_variant(
        "realistic-exvivo-3dof-quatnet3d",
        "Realistic truth, ex vivo inflated lung, planner, chapter 3 needle, QuatNet3D + continuous SMC",
        "Realistic twin: QuatNet3D in ex vivo inflated porcine lung (seed section 3.8.5).",
        [
            "QuatNet3D trained on the realistic twin's gelatin steers, on the coil's position with the",
            "fluoroscope's noise, continuous SMC along the plan; scored on the 6DOF coil (coil) as the",
            "seed did; the seed's 3 steers: 2.88 mm, 19.55 deg.",
        ],
        "ch3",
        sensor_3dof_coil,
        "quatnet3d",
        learned_service("quatnet3d", "realistic-quatnet3d"),
        scorer_tracker="coil",
        learned=True,
    )
    gelatin_learned(
        "gelatin-5dof-axangnet.yaml",
        "realistic-gelatin-5dof-axangnet",
        "Realistic truth, gelatin, chapter 3 needle, AxangNet + continuous SMC",
        "Realistic twin: AxangNet closed loop in gelatin (seed section 3.8.3).",
        [
            "AxangNet trained on the realistic twin's gelatin steers (realistic-gelatin-dataset) on the",
            "6DOF coil read as 5DOF, continuous SMC; the seed's 10 steers: 0.43 mm, 12.7 deg.",
        ],
        "axangnet",
        "realistic-axangnet",
        "axangnet_error",
    )
    gelatin_learned(
        "gelatin-3dof-quatnet3d.yaml",
        "realistic-gelatin-3dof-quatnet3d",
        "Realistic truth, gelatin, chapter 3 needle, QuatNet3D + continuous SMC",
        "Realistic twin: QuatNet3D closed loop in gelatin (seed section 3.8.3).",
        [
            "QuatNet3D trained on the realistic twin's gelatin steers, fed the coil's position with the",
            "fluoroscope's 0.5 mm, continuous SMC; scored on the 6DOF coil (coil) as the seed did; the",
            "seed's 10 steers: 1.14 mm, 7.1 deg.",
        ],
        "quatnet3d",
        "realistic-quatnet3d",
        "quatnet3d_error",
        three=True,
    )
    make(
        "gelatin-5dof-ekf.yaml",
        "realistic-gelatin-5dof-ekf-ch3",
        "Realistic truth, gelatin, chapter 3 needle, 5DOF deadband EKF + continuous SMC",
        "ch3",
        "gelatin",
        "6dof",
        "Realistic twin: the model-based EKF in AxangNet's place (seed section 3.8.3's comparison).",
        [
            "realistic-gelatin-5dof-axangnet with the 5DOF deadband EKF (calibrated on this needle) instead",
            "of AxangNet: the same targets, needle, coil and controller.",
        ],
        ["ekf", "rigid", "lookup"],
        "target.target",
        extra=ekf_ch3,
    )
    bench(
        "lung5dof",
        "the 0.68 mm helical lung needle (5DOF in use; the bench reads its tip roll with a 6DOF coil)",
    )
    bench("ch3", "the 1.24 mm helical needle of chapter 3 (a 6DOF coil in its tip)")
    return sorted([*OUT.glob("realistic-*.yaml"), *OUT.glob("calibration/realistic-*.yaml")])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "scenarios")
    args = parser.parse_args(argv)
    for path in generate(args.out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
