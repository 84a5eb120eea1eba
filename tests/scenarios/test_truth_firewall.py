"""End to end: no decision reads the truth (twin.core.truth), on the shipped scenarios.

- every shipped scenario validates with no oracle connection, and a copy of the in vivo
  scenario that gives the registration the true target is refused;
- changing only a truth quantity the system cannot sense (the truth torsion's internal twist,
  the true target after the registration) changes no estimator's or controller's output until
  a sensor reports a difference; the same change where a sensor sees it does change them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from twin.core.errors import ScenarioError
from twin.recording.reader import open_recording
from twin.runner.run import Runner, RunOptions
from twin.scenario.load import load_scenario, load_scenario_text

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "scenarios").glob("**/*.yaml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_every_shipped_scenario_validates_without_an_oracle(path):
    assert load_scenario(path).oracle_connections == ()


def test_the_true_target_wired_into_the_registration_is_refused_with_its_line_and_ports():
    path = ROOT / "scenarios" / "invivo-lung-breathhold.yaml"
    text = path.read_text()
    leak = text.replace("  - scan.target_ct -> registration.target_ct\n",
                        "  - tissue.target2em -> registration.target_ct\n")  # fmt: skip
    assert leak != text
    line = leak.splitlines().index("  - tissue.target2em -> registration.target_ct") + 1
    with pytest.raises(ScenarioError) as info:
        load_scenario_text(leak, path)
    (problem,) = info.value.problems
    assert problem.line == line
    assert problem.where == "tissue.target2em -> registration.target_ct"
    assert "tissue.target2em is truth" in problem.message
    assert "registration.target_ct is an input of registration, a decision" in problem.message
    rendered = str(info.value)
    assert f"line {line}: 'tissue.target2em -> registration.target_ct': truth reaches" in rendered
    # as an ablation it validates, and says so
    wired = "  - tissue.target2em -> registration.target_ct"
    oracle = leak.replace(wired + "\n", wired + ": {oracle: true}\n")
    scenario = load_scenario_text(oracle, path)
    assert scenario.oracle_connections == ("tissue.target2em -> registration.target_ct",)


def run(scenario, tmp_path, name):
    out = tmp_path / name
    result = Runner(scenario, RunOptions(out_dir=out, foxglove=False)).run()
    assert result.status == "completed", result.reason
    return open_recording(result.mcap), result


def messages(recording):
    """topic -> list of (log time, payload) in file order."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    for topic, t_ns, payload in recording.messages():
        out.setdefault(topic, []).append((t_ns, payload))
    return out


def first_difference(a, b, topics):
    """The earliest log time at which the two recordings differ on any of ``topics``."""
    first = None
    for topic in topics:
        left, right = a.get(topic, []), b.get(topic, [])
        for (ta, pa), (tb, pb) in zip(left, right, strict=False):
            if (ta, pa) != (tb, pb):
                t = min(ta, tb)
                first = t if first is None else min(first, t)
                break
        else:
            if len(left) != len(right):
                shorter = min(len(left), len(right))
                t = (left if len(left) > shorter else right)[shorter][0]
                first = t if first is None else min(first, t)
    return first


def topics_by_role(scenario, a, b):
    roles = {c.name: c.firewall.role for c in scenario.components}
    topics = set(a) | set(b)
    return {
        role: sorted(t for t in topics if roles.get(t.split("/")[0]) == role)
        for role in ("decision", "sensor", "model", "scorer")
    }


def test_the_torsions_internal_twist_reaches_no_decision_before_a_sensor_sees_it(tmp_path):
    """Two truths that differ only in the torsion's friction (its twist from the homing on):
    the 5DOF tracker cannot see the roll, so the EKF, the controller, the setpoints and the stop
    rule stay identical, bit for bit, until the tip's path (the curvature's direction) makes the
    tracker report something else."""
    path = ROOT / "scenarios" / "gelatin-5dof-ekf-piecewise.yaml"
    text = path.read_text().replace("duration: 60 s", "duration: 9 s")
    scenario = load_scenario_text(text, path)
    other = load_scenario_text(
        text, path, overrides={"torsion": {"stick_slip.static_friction_mNm": 2.3}}
    )
    a = messages(run(scenario, tmp_path, "a")[0])
    b = messages(run(other, tmp_path, "b")[0])
    roles = topics_by_role(scenario, a, b)
    truth_differs = first_difference(a, b, ["torsion/twist_rad", "torsion/tip_roll_rad"])
    sensed = first_difference(a, b, roles["sensor"])
    decided = first_difference(a, b, roles["decision"])
    assert truth_differs is not None and sensed is not None and decided is not None
    assert truth_differs < sensed  # the truth changed long before any sensor said so
    assert decided >= sensed  # and no decision changed before a sensor did
    assert sensed - truth_differs > 1_000_000_000  # not a vacuous test: a second or more blind


def test_the_true_target_after_the_registration_reaches_no_decision(tmp_path):
    """The ex vivo target moves 4 mm after the CT and the registration: the decisions
    (registration fit, EKF, controller, setpoints, stop) are identical; only the scorer sees it.
    Moved before the CT, the same change moves the registered target and the steer. (A 30 mm
    target keeps the steer short.)"""
    path = ROOT / "scenarios" / "exvivo-lung-5dof-piecewise.yaml"
    text = path.read_text().replace(
        "parameters: {mode: reachable_cone, insertion_mm: [45, 55], bounding_radius_mm: 200}",
        "parameters: {mode: point, point_mm: [1.0, -1.0, 30.0]}",
    )
    shift = (
        "  shift:\n    class: toys:Shift\n    period: 25 ms\n"
        "    parameters: {offset_mm: [4.0, 0.0, 0.0], at_s: AT}\n"
    )
    text = text.replace("  scan:\n", shift + "  scan:\n", 1)
    text = text.replace("  - target.target -> scan.target_placement\n",
                        "  - target.target -> shift.point\n"
                        "  - shift.point -> scan.target_placement\n")  # fmt: skip
    text = text.replace("  - target.target -> monitor.target_true\n",
                        "  - shift.point -> monitor.target_true\n")  # fmt: skip
    base = load_scenario_text(text.replace("AT", "1.0").replace("[4.0,", "[0.0,"), path)
    after = load_scenario_text(text.replace("AT", "1.0"), path)
    before = load_scenario_text(text.replace("AT", "0.0"), path)
    recording_a, result_a = run(base, tmp_path, "base")
    recording_b, result_b = run(after, tmp_path, "after")
    a, b = messages(recording_a), messages(recording_b)
    roles = topics_by_role(base, a, b)
    assert first_difference(a, b, ["shift/point"]) == 1_000_000_000
    assert first_difference(a, b, roles["sensor"]) is None
    assert first_difference(a, b, roles["decision"]) is None
    # the scorer sees the truth: the same tip, another CT-frame error
    tracker = "monitor.targeting_error_tracker_mm"
    assert result_a.metrics[tracker] == result_b.metrics[tracker]
    ct = "monitor.targeting_error_ct_mm"
    assert result_a.metrics["monitor.steer_finished"] == 1.0
    assert abs(result_a.metrics[ct] - result_b.metrics[ct]) > 0.5
    c = messages(run(before, tmp_path, "before")[0])
    assert first_difference(a, c, ["registration/target_registered"]) == 0
    assert first_difference(a, c, ["controller/command"]) is not None
