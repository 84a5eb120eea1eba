"""FmuComponent over real FMUs loaded by fmpy: interface, stepping, errors, cleanup."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.needle import NeedleModel
from components.needle.model import FLEXURE_DEFAULTS, FLEXURE_PARAMS
from twin.core.component import ComponentContext
from twin.core.errors import FmuError
from twin.fmu.wrapper import FmuComponent, _describe_file

ROOT = Path(__file__).resolve().parents[2]
PERIOD_NS = 4_000_000  # 250 Hz host link


def make(fmu, name="needle", period_ns=PERIOD_NS, **params):
    return FmuComponent(name, period_ns, {"fmu": str(fmu), **params}, ComponentContext(name, 1))


def test_ports_and_parameters_come_from_the_model_description(built_fmus):
    interface = FmuComponent.describe({"fmu": str(built_fmus["needle"].path)})
    assert [(p.name, p.fields) for p in interface.inputs] == [
        ("insertion_mm", ("value",)),
        ("roll_rad", ("value",)),
        ("curvature_scale", ("value",)),
    ]
    pose = ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw")
    assert [(p.name, p.fields) for p in interface.outputs] == [
        ("tip2em", pose),
        ("base2em", pose),
        ("hinge_angle_rad", ("value",)),
    ]
    assert interface.output_delay_periods == 1
    kinds = {p.name: (p.kind, p.default, p.unit) for p in interface.parameters}
    assert kinds["model"] == ("str", "unicycle", "")
    assert interface.parameter("model").choices == ("unicycle", "bicycle", "kinked", "flexure")
    assert {name: kinds[name][1] for name in FLEXURE_PARAMS} == FLEXURE_DEFAULTS
    assert kinds["kinked_radius_mm"] == ("float", 110.0, "mm")
    assert kinds["kink_deg"] == ("float", 20.0, "deg")
    assert kinds["radius_mm"] == ("float", 100.0, "mm")
    assert kinds["max_step_s"] == ("float", 0.001, "s")
    assert kinds["start.qw"] == ("float", 1.0, "1")
    assert all(p.description for p in interface.parameters)


def test_describe_reads_an_unbuilt_model_description():
    interface = FmuComponent.describe({"fmu": str(ROOT / "fmus/torsion/modelDescription.xml")})
    assert [(p.name, p.fields) for p in interface.inputs] == [
        ("base_roll_rad", ("value",)),
        ("insertion_mm", ("value",)),
        ("friction_scale", ("value",)),
    ]
    assert [p.name for p in interface.outputs] == ["tip_roll_rad", "twist_rad"]


def write_description(tmp_path, variables):
    body = "\n".join(
        f'<ScalarVariable name="{n}" valueReference="{vr}" causality="{c}" '
        f'variability="{v}"><{t}{" start=" + chr(34) + s + chr(34) if s else ""}/>'
        "</ScalarVariable>"
        for n, vr, c, v, t, s in variables
    )
    path = tmp_path / "modelDescription.xml"
    path.write_text(
        '<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="m" guid="{1}">'
        '<CoSimulation modelIdentifier="m"/>'
        f"<ModelVariables>{body}</ModelVariables><ModelStructure/></fmiModelDescription>"
    )
    return path


def test_third_party_names_group_into_ports_in_declaration_order(tmp_path):
    path = write_description(
        tmp_path,
        [
            ("force", 0, "input", "continuous", "Real", "2.5"),
            ("arm.q2", 1, "output", "continuous", "Real", ""),
            ("body.frame.x", 2, "output", "continuous", "Real", ""),
            ("arm.q1", 3, "output", "continuous", "Real", ""),
            ("gain", 4, "parameter", "fixed", "Real", "3"),
            ("on", 0, "parameter", "fixed", "Boolean", "true"),
            ("label", 0, "parameter", "fixed", "String", "abc"),
        ],
    )
    interface = FmuComponent.describe({"fmu": str(path)})
    assert [(p.name, p.fields, p.initial) for p in interface.inputs] == [
        ("force", ("value",), (2.5,))
    ]
    assert [(p.name, p.fields) for p in interface.outputs] == [
        ("arm", ("q2", "q1")),
        ("body.frame", ("x",)),
    ]
    assert [(p.name, p.kind, p.default) for p in interface.parameters] == [
        ("gain", "float", 3.0),
        ("on", "bool", True),
        ("label", "str", "abc"),
    ]


def test_an_enumeration_parameter_is_a_choice_of_item_names_set_by_item_value(tmp_path):
    path = tmp_path / "modelDescription.xml"
    path.write_text(
        '<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="m" guid="{1}">'
        '<CoSimulation modelIdentifier="m"/><TypeDefinitions><SimpleType name="Gear">'
        '<Enumeration><Item name="low" value="3"/><Item name="high" value="7"/></Enumeration>'
        "</SimpleType></TypeDefinitions><ModelVariables>"
        '<ScalarVariable name="gear" valueReference="4" causality="parameter" '
        'variability="fixed"><Enumeration declaredType="Gear" start="7"/></ScalarVariable>'
        "</ModelVariables><ModelStructure/></fmiModelDescription>"
    )
    (param,) = _describe_file(path).parameters
    assert (param.spec.kind, param.spec.default, param.spec.choices) == (
        "str",
        "high",
        ("low", "high"),
    )
    # Enumeration values travel through fmi2SetInteger as the item's value, not its position.
    assert (param.fmi_type, param.value_reference, dict(param.enum_values)) == (
        "Enumeration",
        4,
        {"low": 3, "high": 7},
    )


def test_a_wrong_enumeration_value_lists_the_choices(built_fmus):
    with pytest.raises(
        FmuError,
        match=r"^needle.model: expected one of unicycle, bicycle, kinked, flexure, got 'tricycle'$",
    ):
        make(built_fmus["needle"].path, model="tricycle")


def test_the_enumeration_reaches_the_fmu(built_fmus):
    """Same steer, unicycle vs bicycle with l > 0: the bicycle's path is shifted along -y."""
    tips = {}
    for kind in ("unicycle", "bicycle"):
        fmu = make(built_fmus["needle"].path, model=kind, bicycle_length_mm=3.0)
        try:
            fmu.initialize(0)
            out = fmu.step(0, {"insertion_mm": np.array([0.02]), "roll_rad": np.array([0.0])})
        finally:
            fmu.terminate()
        tips[kind] = out["tip2em"]
    assert tips["unicycle"][1] == pytest.approx(-(0.02**2) / 200, rel=1e-3)
    assert tips["bicycle"][1] == pytest.approx(tips["unicycle"][1] - 3.0 * 0.02 / 100, rel=1e-3)


def test_inputs_and_outputs_of_every_fmi_2_type_are_typed_ports(tmp_path):
    path = write_description(
        tmp_path,
        [
            ("enable", 0, "input", "discrete", "Boolean", "true"),
            ("count", 1, "input", "discrete", "Integer", "4"),
            ("label", 2, "output", "discrete", "String", "idle"),
            ("level", 3, "output", "continuous", "Real", ""),
        ],
    )
    interface = FmuComponent.describe({"fmu": str(path)})
    assert [(p.name, p.kinds, p.initial) for p in interface.inputs] == [
        ("enable", ("boolean",), (1.0,)),
        ("count", ("integer",), (4.0,)),
    ]
    label, level = interface.outputs
    assert (label.kinds, label.initial_value().tolist()) == (("string",), ["idle"])
    assert (level.kinds, level.typed) == (None, False)


def test_binary_and_clock_variables_are_refused_each_named(tmp_path):
    path = tmp_path / "modelDescription.xml"
    path.write_text(
        '<?xml version="1.0"?><fmiModelDescription fmiVersion="3.0" modelName="m" '
        'instantiationToken="{1}"><CoSimulation modelIdentifier="m"/><ModelVariables>'
        '<Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>'
        '<Binary name="blob" valueReference="1" causality="input"/>'
        '<Clock name="tick" valueReference="2" causality="input" intervalVariability="constant"/>'
        '<Binary name="image" valueReference="3" causality="output"/>'
        "</ModelVariables><ModelStructure>"
        '<Output valueReference="3"/></ModelStructure></fmiModelDescription>'
    )
    with pytest.raises(
        FmuError,
        match=r"3 variable\(s\) of a type the twin cannot carry \(Binary and Clock\): input "
        r"'blob' \(Binary\), input 'tick' \(Clock\), output 'image' \(Binary\)",
    ):
        FmuComponent.describe({"fmu": str(path)})


def steer_60mm(h_s):
    """Cumulative insertion (mm) and roll (rad) of a 60 mm steer, sampled every ``h_s``: 5 mm/s
    to 20 mm, a 180 deg flip in place, 8 mm/s to 40 mm, a slow 1.5 rad/s spin while inserting at
    3 mm/s to 50 mm, a second 180 deg flip in place, 6 mm/s to 60 mm."""
    knots_s = [0.0, 4.0, 4.5, 7.0, 10.3333333, 10.8333333, 12.5]
    insertion_mm = [0.0, 20.0, 20.0, 40.0, 50.0, 50.0, 60.0]
    roll_rad = [0.0, 0.0, np.pi, np.pi, np.pi + 5.0, 2 * np.pi + 5.0, 2 * np.pi + 5.0]
    t = np.arange(round(knots_s[-1] / h_s) + 1) * h_s
    return np.interp(t, knots_s, insertion_mm), np.interp(t, knots_s, roll_rad)


STEER_MODELS = [
    ("unicycle", {"radius_mm": 100.0}, {}),
    ("bicycle", {"radius_mm": 60.0, "bicycle_length_mm": 3.0}, {"length_mm": 3.0}),
    ("kinked", {"kinked_radius_mm": 90.0, "kink_deg": 15.0}, {"kink_deg": 15.0}),
    ("flexure", {}, {}),
    ("flexure", {"c_p": 0.7, "c_t": 120.0, "k_y": 6.0, "b": 5.0}, {}),
]


def fmu_vs_python(fmu_path, kind, fmu_params, h_s=PERIOD_NS / 1e9, max_step_s=0.001):
    """Worst |FMU - Python| over the 60 mm steer of every output (tip2em, base2em, hinge)."""
    start = Rotation.from_euler("xyz", [0.2, -0.5, 1.0])
    p0 = [1.0, 2.0, -3.0]
    start_params = dict(zip(["start.x_mm", "start.y_mm", "start.z_mm"], p0, strict=True))
    start_params.update(
        zip(["start.qx", "start.qy", "start.qz", "start.qw"], start.as_quat(), strict=True)
    )
    fmu = make(fmu_path, model=kind, **fmu_params, **start_params, max_step_s=max_step_s)
    python_params = {
        ("radius_mm" if k in ("radius_mm", "kinked_radius_mm") else k): v
        for k, v in fmu_params.items()
        if k != "bicycle_length_mm"
    }
    if kind == "bicycle":
        python_params["length_mm"] = fmu_params["bicycle_length_mm"]
    model = NeedleModel(kind, **python_params)
    insertion, roll = steer_60mm(h_s)
    x = model.initial_state(p0, start.as_quat())
    worst, hinge = 0.0, 0.0
    try:
        initial = fmu.initialize(0)
        expected = model.outputs(x)
        np.testing.assert_allclose(initial["tip2em"], expected[0:7], rtol=0, atol=1e-15)
        for n in range(len(insertion) - 1):
            out = fmu.step(
                n * PERIOD_NS,
                {"insertion_mm": insertion[n + 1 : n + 2], "roll_rad": roll[n + 1 : n + 2]},
            )
            u = [(insertion[n + 1] - insertion[n]) / h_s, (roll[n + 1] - roll[n]) / h_s]
            x = model.advance(x, u, h_s, max_step_s)
            got = np.concatenate([out["tip2em"], out["base2em"], out["hinge_angle_rad"]])
            worst = max(worst, float(np.max(np.abs(got - model.outputs(x)))))
            hinge = max(hinge, float(out["hinge_angle_rad"][0]))
    finally:
        fmu.terminate()
    return worst, x, model, hinge


@pytest.mark.parametrize(("kind", "fmu_params", "_"), STEER_MODELS)
def test_fmu_matches_the_python_model_over_a_60_mm_steer_with_flips(
    built_fmus, kind, fmu_params, _
):
    worst, x, model, hinge = fmu_vs_python(built_fmus["needle"].path, kind, fmu_params)
    assert worst < 1e-9
    assert np.linalg.norm(x[:3] - [1.0, 2.0, -3.0]) > 45.0  # it went somewhere: 60 mm inserted
    if kind == "flexure":
        assert math.radians(10.0) < hinge <= model.params["theta_max_rad"]


def test_the_fmu_reports_an_error_naming_the_hinge_angle_instead_of_clamping(built_fmus):
    fmu = make(built_fmus["needle"].path, "flex", 100_000_000, model="flexure", max_step_s=0.1)
    try:
        fmu.initialize(0)
        with pytest.raises(FmuError) as err:
            for n in range(40):
                fmu.step(
                    n * 100_000_000,
                    {"insertion_mm": np.array([2.0 * (n + 1)]), "roll_rad": np.array([0.0])},
                )
    finally:
        fmu.terminate()
    message = str(err.value)
    assert message.startswith("flex: fmi2DoStep returned Error")
    assert re.search(
        r"doStep: flexure hinge angle 2\d\.\d+ deg passed theta_max 20 deg at t = [\d.]+ s in an "
        r"RK4 sub-step of 0\.1 s \(the eq 4\.24 barrier changes sign there; the angle is never "
        r"clamped\): use a smaller max_step_s",
        message,
    ), message


def test_the_fmu_checks_the_flexure_and_kinked_parameters(built_fmus):
    # within the modelDescription's min/max: the FMU's own checks at initialization
    for params, expected in [
        ({"model": "flexure", "b": 0.0}, "[Error] b: expected > 0, got 0"),
        ({"model": "flexure", "theta_max_rad": 0.0}, "theta_max_rad: expected a value in"),
        ({"model": "kinked", "kinked_radius_mm": 0.0}, "kinked_radius_mm: expected > 0, got 0"),
    ]:
        fmu = make(built_fmus["needle"].path, **params)
        try:
            with pytest.raises(FmuError, match=re.escape(expected)):
                fmu.initialize(0)
        finally:
            fmu.terminate()


def test_parameters_outside_the_model_description_min_max_are_refused_before_loading(
    built_fmus,
):
    for params, expected in [
        ({"model": "flexure", "c_p": 1.2}, "needle.c_p: expected a number in [0, 1] (1), got 1.2"),
        ({"theta_max_rad": 2.0}, "needle.theta_max_rad: expected a number in [0, 1.5708] (rad)"),
        (
            {"kinked_radius_mm": -5.0},
            "needle.kinked_radius_mm: expected a number >= 0 (mm), got -5",
        ),
        ({"radius_mm": float("nan")}, "needle.radius_mm: expected a finite number (mm), got nan"),
    ]:
        with pytest.raises(FmuError, match=re.escape(expected)):
            make(built_fmus["needle"].path, **params)


def test_outputs_describe_the_end_of_the_step(built_fmus):
    fmu = make(built_fmus["needle"].path)
    try:
        fmu.initialize(0)
        out = fmu.step(0, {"insertion_mm": np.array([0.02]), "roll_rad": np.array([0.0])})
    finally:
        fmu.terminate()
    assert out["tip2em"][2] == pytest.approx(0.02, abs=1e-9)


def test_unknown_parameter_and_input_raise_fmu_error(built_fmus):
    with pytest.raises(FmuError, match=r"needle has no parameter 'radius' \(parameters: model, "):
        make(built_fmus["needle"].path, radius=3.0)
    with pytest.raises(FmuError, match="needle.radius_mm: expected a number"):
        make(built_fmus["needle"].path, radius_mm="big")
    fmu = make(built_fmus["needle"].path)
    try:
        fmu.initialize(0)
        with pytest.raises(
            FmuError,
            match=r"needle has no input 'foo' \(inputs: insertion_mm, roll_rad, "
            r"curvature_scale\)",
        ):
            fmu.step(0, {"foo": np.array([1.0])})
        with pytest.raises(FmuError, match="needle has no variable 'tip2em.w'"):
            fmu.value_reference("tip2em.w")
        assert fmu.value_reference("tip2em.qw") == 8
    finally:
        fmu.terminate()


def test_a_failing_fmi_call_names_the_component_the_call_and_the_fmu_log(built_fmus):
    fmu = make(built_fmus["needle"].path, name="plant", radius_mm=0.0)
    try:
        with pytest.raises(FmuError) as err:
            fmu.initialize(0)
    finally:
        fmu.terminate()
    message = str(err.value)
    assert message.startswith("plant: fmi2ExitInitializationMode returned Error")
    assert "radius_mm: expected > 0, got 0" in message


def test_missing_fmu_spec_and_missing_file_raise(tmp_path):
    with pytest.raises(FmuError, match="expected a spec with key 'fmu'"):
        FmuComponent.describe({})
    with pytest.raises(FmuError, match="FMU not found"):
        FmuComponent.describe({"fmu": str(tmp_path / "none.fmu")})


def test_instances_share_one_extraction_removed_with_the_last(built_fmus):
    first = make(built_fmus["torsion"].path, name="a")
    second = make(built_fmus["torsion"].path, name="b")
    folder = first._unzip_dir
    assert second._unzip_dir == folder and folder.is_dir()
    first.initialize(0)
    second.initialize(0)
    first.terminate()
    assert folder.is_dir()
    assert second.step(0, {"base_roll_rad": np.array([0.5])})["tip_roll_rad"][0] == 0.5
    second.terminate()
    assert not folder.exists()


@pytest.mark.parametrize(
    ("fmu", "value", "message"),
    [
        ("typed", 2**31, r"plant.count_in: 2147483648 is outside the FMU's Integer range"),
        ("typed", -(2**31) - 1, r"plant.count_in: -2147483649 is outside the FMU's Integer"),
        ("typed3", 40000, r"plant.count_in: 40000 is outside the FMU's Int16 range"),
    ],
)
def test_an_integer_input_outside_its_fmi_type_is_refused_not_wrapped(
    test_fmus, fmu, value, message
):
    # ctypes wraps silently: 2**31 reached the FMU as -2**31, 40000 as Int16 -25536
    plant = make(test_fmus[fmu], name="plant", period_ns=125_000_000)
    try:
        plant.initialize(0)
        ports = FmuComponent.describe({"fmu": str(test_fmus[fmu])}).inputs
        inputs = {p.name: np.array(p.initial_value()) for p in ports}
        in_range = plant.step(0, {**inputs, "count_in": np.array([7.0], dtype=object)})
        assert in_range["count_out"][0] > 0
        with pytest.raises(FmuError, match=message):
            plant.step(125_000_000, {**inputs, "count_in": np.array([value], dtype=object)})
    finally:
        plant.terminate()
