"""End to end: the in vivo breath-hold scenario (lung, gate, tissue, registration, EKF + SMC)."""

from __future__ import annotations

import bisect
import importlib.util
from pathlib import Path

from twin.recording.reader import open_recording
from twin.runner.run import RunOptions, run_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
LUNG_HOLD = 2


def _series(recording, topic, field):
    times, values = [], []
    for _, t_ns, message in recording.decoded_messages([topic]):
        times.append(t_ns)
        values.append(float(message[field]))
    return times, values


def _at(times, values, t_ns):
    return values[max(bisect.bisect_right(times, t_ns) - 1, 0)]


def test_breath_hold_steer_inserts_only_during_holds(tmp_path):
    # a 40 mm target (the scenario's are 40-75 mm deep) keeps the run short: 5 holds
    result = run_scenario(
        SCENARIOS / "invivo-lung-breathhold.yaml",
        RunOptions(
            seed=1,
            out_dir=tmp_path,
            overrides={"target": {"mode": "point", "point_mm": [3.0, -2.0, 40.0]}},
        ),
    )
    assert result.status == "completed" and result.reason == "stop.steer_finished"
    assert result.to_json()["breath_holds"] >= 1
    assert result.metrics["gate.breath_holds"] >= 1
    # this target, seed 1: 0.499 mm tracker, 0.517 mm CT, FRE 3.315 mm; seeds 1-10 of the
    # scenario: sd 0.207 / 0.218 / 0.630 mm. Bounds: the figure + 2 sd (FRE: +- 2 sd).
    assert result.targeting_error_mm < 0.91
    # registration in the loop: the CT-frame error and the FRE are headline metrics
    summary = result.to_json()
    assert 2.05 < summary["fre_mm"] < 4.58
    assert 0.0 < summary["targeting_error_ct_mm"] < 0.95
    assert summary["targeting_error_tracker_mm"] == result.targeting_error_mm

    recording = open_recording(result.mcap)
    t_phase, phase = _series(recording, "lung/phase", "value")
    commands = list(recording.decoded_messages(["controller/command"]))
    inserting = [t for _, t, c in commands if c["insertion_speed_mm_per_s"] > 0]
    assert inserting, "the controller never inserted"
    assert all(_at(t_phase, phase, t) == LUNG_HOLD for t in inserting)
    # and the insertion setpoint itself only advances in a hold
    t_sp, insertion = _series(recording, "setpoint/insertion_mm", "insertion_mm")
    advancing = [t for t, a, b in zip(t_sp[1:], insertion, insertion[1:], strict=False) if b > a]
    assert advancing
    assert all(_at(t_phase, phase, t) == LUNG_HOLD for t in advancing)

    # register and plan in the first hold, before any insertion (seed section 2.3.5)
    events = [(t, m["source"], m["name"]) for _, t, m in recording.decoded_messages(["events"])]
    t_plan = next(t for t, source, name in events if (source, name) == ("gate", "plan"))
    t_registered = next(t for t, source, name in events if name == "registered")
    t_planned = next(t for t, source, name in events if name == "planned")
    assert t_plan <= t_registered <= t_planned < min(advancing)
    assert _at(t_phase, phase, t_planned) == LUNG_HOLD
    # the target was placed by the target source and fixed in tissue
    _, first_target = next((t, m) for _, t, m in recording.decoded_messages(["target/target"]))
    assert [first_target[k] for k in ("x_mm", "y_mm", "z_mm")] == [3.0, -2.0, 40.0]
    # the planner planned around the vessels the CT saw (as many as the truth placed), and the
    # clearance is scored against the true, breathing ones (a short path may have room for none)
    assert result.metrics["planner.planned"] == 1.0
    assert result.metrics["planner.vessels"] == result.metrics["vessels.vessels"]
    if result.metrics["vessels.vessels"] > 0:
        assert result.metrics["clearance.steered_min_clearance_mm"] > 0.0
    # the registered target is fixed in EM from the registration on
    registered = [m for _, _, m in recording.decoded_messages(["registration/target_registered"])]
    assert len(registered) == 1

    # the Foxglove scene draws the plan and its vessels once planned (the plain mcap reader and
    # the schemas in the file)
    from mcap.reader import make_reader

    from twin.recording.protobuf import Schema

    drawn = []
    with Path(result.mcap).open("rb") as stream:
        for schema, _channel, message in make_reader(stream).iter_messages(["foxglove/scene"]):
            decoded = Schema(schema.data).decode(schema.name, message.data)
            drawn.append((message.log_time, {e["id"] for e in decoded["entities"]}))
    plan_drawn = [t for t, ids in drawn if "plan" in ids]
    assert plan_drawn and min(plan_drawn) >= t_planned
    vessels = int(result.metrics["planner.vessels"])
    assert any({f"vessel-{i}" for i in range(vessels)} <= ids for _, ids in drawn)

    # the gating plot renders from the recording
    spec = importlib.util.spec_from_file_location("plot_gating", ROOT / "tools/plot_gating.py")
    plot_gating = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plot_gating)
    png = plot_gating.plot(Path(result.mcap), tmp_path / "gating.png")
    assert png.stat().st_size > 20_000
