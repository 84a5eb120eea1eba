"""Scenario validation: every problem at once, each with its line; never another exception."""

from __future__ import annotations

import textwrap

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.cli import main as twin_main
from twin.core.errors import ScenarioError
from twin.scenario.load import load_scenario, parse_overrides

GOOD = """\
name: toy
duration: 100 ms
seed: 3
components:
  src: {class: "toys:Counter", period: 4 ms}
  inc: {class: "toys:AddOne", period: 25 ms}
connections:
  - src.count -> inc.x
"""


def write(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def problems_of(path, **kw):
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, **kw)
    return info.value


def test_good_scenario_loads(tmp_path):
    scenario = load_scenario(write(tmp_path, GOOD))
    assert scenario.name == "toy"
    assert scenario.duration_ns == 100_000_000
    assert scenario.seed == 3
    assert scenario.order == ("src", "inc")
    assert scenario.component("inc").period_ns == 25_000_000


def test_unknown_port_names_line_and_lists_ports(tmp_path):
    err = problems_of(write(tmp_path, GOOD.replace("src.count ->", "src.tip_pose ->")))
    assert str(err) == (
        f"{tmp_path / 's.yaml'} has 1 problem:\n"
        "- line 8: 'src.tip_pose -> inc.x': src has no output 'tip_pose' (outputs: count)"
    )


def test_unknown_class(tmp_path):
    err = problems_of(write(tmp_path, GOOD.replace("toys:AddOne", "toys:Nope")))
    (p,) = err.problems
    assert p.line == 6
    assert "unknown component class 'toys:Nope'" in p.message


def test_missing_fmu(tmp_path):
    text = GOOD.replace('{class: "toys:AddOne", period: 25 ms}', "{fmu: nowhere.fmu, period: 4 ms}")
    (p,) = problems_of(write(tmp_path, text)).problems
    assert p.line == 6
    assert p.message.startswith("inc: FMU not found: ")
    assert "expected a built .fmu file" in p.message


def test_loop_without_delay_prints_the_loop(tmp_path):
    text = GOOD.replace(
        'src: {class: "toys:Counter", period: 4 ms}', 'src: {class: "toys:AddOne", period: 4 ms}'
    )
    text = text.replace("  - src.count -> inc.x\n", "  - src.y -> inc.x\n  - inc.y -> src.x\n")
    (p,) = problems_of(write(tmp_path, text)).problems
    assert p.line == 8
    assert p.message == (
        "connections form a loop with no delay: src.y -> inc.x -> inc.y -> src.x ; "
        "add `delay:` to one of them"
    )
    fixed = text.replace("inc.y -> src.x", "inc.y -> src.x: {delay: 1 ms}")
    assert load_scenario(write(tmp_path, fixed)).order == ("src", "inc")


def test_yaml_syntax_error_names_the_line(tmp_path):
    (p,) = problems_of(write(tmp_path, GOOD.replace("seed: 3", "seed: [3"))).problems
    assert p.line is not None and p.line >= 3
    assert p.message.startswith("YAML syntax error")


def test_all_problems_reported_at_once(tmp_path):
    text = GOOD.replace("duration: 100 ms", "duration: 100 parsecs")
    text = text.replace("src.count -> inc.x", "src.count -> inc.y") + "colour: red\n"
    err = problems_of(write(tmp_path, text))
    lines = sorted(p.line for p in err.problems)
    assert lines == [2, 8, 9]
    assert "has 3 problems" in str(err)


def test_parameter_type_and_overrides(tmp_path):
    path = write(
        tmp_path,
        GOOD.replace(
            'toys:Counter", period: 4 ms', 'toys:Counter", period: 4 ms, parameters: {start: "x"}'
        ),
    )
    (p,) = problems_of(path).problems
    assert p.line == 5 and "src.start: expected a number" in p.message
    scenario = load_scenario(write(tmp_path, GOOD), overrides=parse_overrides(["src.start=5"]))
    assert scenario.component("src").params["start"] == 5.0
    (p,) = problems_of(write(tmp_path, GOOD), overrides={"ghost": {"a": 1}}).problems
    assert "unknown component 'ghost'" in p.message


def test_input_fed_twice_and_mismatched_ports(tmp_path):
    text = GOOD + "  - src.count -> inc.x\n"
    (p,) = problems_of(write(tmp_path, text)).problems
    assert p.line == 9 and "already fed" in p.message


@pytest.mark.parametrize(
    "mutation",
    [
        ("src.count -> inc.x", "src.tip_pose -> inc.x"),  # unknown port
        ("toys:AddOne", "toys:Nope"),  # unknown class
        ('{class: "toys:AddOne", period: 25 ms}', "{fmu: missing.fmu, period: 4 ms}"),
        ("seed: 3", "seed: [3"),  # YAML syntax error
    ],
)
def test_twin_validate_exits_1_with_lines_and_no_traceback(tmp_path, capsys, mutation):
    path = write(tmp_path, GOOD.replace(*mutation))
    assert twin_main(["validate", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("ScenarioError: ")
    assert "- line " in err
    assert "Traceback" not in err


def test_twin_validate_ok(tmp_path, capsys):
    assert twin_main(["validate", str(write(tmp_path, GOOD))]) == 0
    assert "ok" in capsys.readouterr().out


# --- property: malformed scenarios give ScenarioError, never anything else ------------------

yaml_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 10**6),
    st.floats(allow_nan=True),
    st.text(max_size=12),
    st.sampled_from(
        [
            "4 ms",
            "-1 s",
            "0 s",
            "1 parsec",
            "toys:AddOne",
            "a.b -> c.d",
            "src.count -> inc.x",
            "x:y",
        ]
    ),
)
yaml_values = st.recursive(
    yaml_scalars,
    lambda kids: st.one_of(
        st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)
    ),
    max_leaves=12,
)
PATHS = [
    ("name",),
    ("duration",),
    ("seed",),
    ("components",),
    ("components", "src"),
    ("components", "src", "period"),
    ("components", "src", "class"),
    ("components", "inc", "parameters"),
    ("connections",),
    ("connections", 0),
    ("phases",),
    ("record",),
    ("bus",),
    ("services",),
    ("unknown_key",),
]


def _mutate(doc, path, value):
    node = doc
    for key in path[:-1]:
        if (
            isinstance(node, dict)
            and key in node
            or isinstance(node, list)
            and isinstance(key, int)
            and key < len(node)
        ):
            node = node[key]
        else:
            return doc
    last = path[-1]
    if (
        isinstance(node, dict)
        or isinstance(node, list)
        and isinstance(last, int)
        and last < len(node)
    ):
        node[last] = value
    return doc


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(edits=st.lists(st.tuples(st.sampled_from(PATHS), yaml_values), min_size=1, max_size=3))
def test_malformed_structures_give_scenario_error(tmp_path, edits):
    doc = yaml.safe_load(GOOD)
    for path, value in edits:
        doc = _mutate(doc, path, value)
    text = yaml.safe_dump(doc, allow_unicode=True)
    try:
        load_scenario(write(tmp_path, text))
    except ScenarioError as exc:
        assert exc.problems
        assert all(p.message for p in exc.problems)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(cut=st.integers(0, len(GOOD)), junk=st.text(max_size=20))
def test_malformed_text_gives_scenario_error(tmp_path, cut, junk):
    text = GOOD[:cut] + junk + GOOD[cut:]
    try:
        load_scenario(write(tmp_path, text))
    except ScenarioError as exc:
        assert exc.problems


def test_parameter_bounds_and_cross_checks_are_found_at_validation(tmp_path):
    text = """\
name: bounds
duration: 1 s
components:
  target:
    class: components.planning:TargetSource
    period: 25 ms
    parameters: {insertion_mm: [75, 40]}
  setpoint:
    class: components.needle.setpoint:SetpointGenerator
    period: 4 ms
    parameters: {max_insertion_mm: -1}
"""
    err = problems_of(write(tmp_path, text))
    assert [(p.line, p.message.split(":")[0]) for p in err.problems] == [
        (7, "target.insertion_mm"),
        (11, "setpoint.max_insertion_mm"),
    ]
    assert "expected a number >= 0 (mm), got -1" in err.problems[1].message
