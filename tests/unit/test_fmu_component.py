"""FmuComponent over real FMUs loaded by fmpy: interface, stepping, errors, cleanup."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.needle import NeedleModel
from twin.component import ComponentContext
from twin.errors import FmuError
from twin.fmu import FmuComponent, _describe_file

ROOT = Path(__file__).resolve().parents[2]
PERIOD_NS = 4_000_000  # 250 Hz host link


def make(fmu, name="needle", period_ns=PERIOD_NS, **params):
    return FmuComponent(name, period_ns, {"fmu": str(fmu), **params}, ComponentContext(name, 1))


def test_ports_and_parameters_come_from_the_model_description(built_fmus):
    interface = FmuComponent.describe({"fmu": str(built_fmus["needle"].path)})
    assert [(p.name, p.fields) for p in interface.inputs] == [
        ("insertion_mm", ("value",)),
        ("roll_rad", ("value",)),
    ]
    assert [(p.name, p.fields) for p in interface.outputs] == [
        ("tip2em", ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw"))
    ]
    assert interface.output_delay_periods == 1
    kinds = {p.name: (p.kind, p.default, p.unit) for p in interface.parameters}
    assert kinds["model"] == ("str", "unicycle", "")
    assert interface.parameter("model").choices == ("unicycle", "bicycle")
    assert kinds["radius_mm"] == ("float", 100.0, "mm")
    assert kinds["max_step_s"] == ("float", 0.001, "s")
    assert kinds["start.qw"] == ("float", 1.0, "1")
    assert all(p.description for p in interface.parameters)


def test_describe_reads_an_unbuilt_model_description():
    interface = FmuComponent.describe({"fmu": str(ROOT / "fmus/torsion/modelDescription.xml")})
    assert [(p.name, p.fields) for p in interface.inputs] == [("base_roll_rad", ("value",))]
    assert [p.name for p in interface.outputs] == ["tip_roll_rad"]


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
        "Integer",
        4,
        {"low": 3, "high": 7},
    )


def test_a_wrong_enumeration_value_lists_the_choices(built_fmus):
    with pytest.raises(
        FmuError, match=r"^needle.model: expected one of unicycle, bicycle, got 'tricycle'$"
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


def test_non_real_inputs_are_refused_clearly(tmp_path):
    path = write_description(tmp_path, [("enable", 0, "input", "discrete", "Boolean", "false")])
    with pytest.raises(FmuError, match="input 'enable' is Boolean; only Real inputs and outputs"):
        FmuComponent.describe({"fmu": str(path)})


def steer_profile(n_steps, h_s):
    """Cumulative insertion (mm) and roll (rad): insert, pause, spin, and both together."""
    t = np.arange(n_steps + 1) * h_s
    insertion = 5.0 * t - 2.0 * np.clip(t - 5.0, 0.0, 2.0)
    roll = np.where(t < 3.0, 0.0, 1.5 * np.sin(0.8 * (t - 3.0)) + 0.6 * (t - 3.0))
    return insertion, roll


@pytest.mark.parametrize(
    ("kind", "params"),
    [
        ("unicycle", {"model": "unicycle", "radius_mm": 100.0}),
        ("bicycle", {"model": "bicycle", "radius_mm": 60.0, "bicycle_length_mm": 3.0}),
    ],
)
def test_fmu_matches_the_python_step_function_over_a_whole_steer(built_fmus, kind, params):
    h_s, n_steps, max_step_s = PERIOD_NS / 1e9, 3750, 0.001  # 15 s, 4 RK4 sub-steps per step
    start = Rotation.from_euler("xyz", [0.2, -0.5, 1.0])
    p0 = [1.0, 2.0, -3.0]
    start_params = dict(zip(["start.x_mm", "start.y_mm", "start.z_mm"], p0, strict=True))
    start_params.update(
        zip(["start.qx", "start.qy", "start.qz", "start.qw"], start.as_quat(), strict=True)
    )
    fmu = make(built_fmus["needle"].path, **params, **start_params, max_step_s=max_step_s)
    model = NeedleModel(kind, params["radius_mm"], params.get("bicycle_length_mm", 0.0))
    insertion, roll = steer_profile(n_steps, h_s)
    x = np.concatenate([p0, start.as_quat()])
    try:
        initial = fmu.initialize(0)["tip2em"]
        np.testing.assert_allclose(initial, x, rtol=0, atol=1e-15)
        worst = 0.0
        for n in range(n_steps):
            out = fmu.step(
                n * PERIOD_NS,
                {"insertion_mm": insertion[n + 1 : n + 2], "roll_rad": roll[n + 1 : n + 2]},
            )["tip2em"]
            u = [(insertion[n + 1] - insertion[n]) / h_s, (roll[n + 1] - roll[n]) / h_s]
            x = model.advance(x, u, h_s, max_step_s)
            worst = max(worst, float(np.max(np.abs(out - x))))
    finally:
        fmu.terminate()
    assert worst < 1e-9
    assert np.linalg.norm(x[:3] - p0) > 40.0  # it went somewhere: 71 mm of insertion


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
            FmuError, match=r"needle has no input 'foo' \(inputs: insertion_mm, roll_rad\)"
        ):
            fmu.step(0, {"foo": np.array([1.0])})
        with pytest.raises(FmuError, match="needle has no variable 'tip2em.w'"):
            fmu.value_reference("tip2em.w")
        assert fmu.value_reference("tip2em.qw") == 8
    finally:
        fmu.terminate()


def test_a_failing_fmi_call_names_the_component_the_call_and_the_fmu_log(built_fmus):
    fmu = make(built_fmus["needle"].path, name="plant", radius_mm=-1.0)
    try:
        with pytest.raises(FmuError) as err:
            fmu.initialize(0)
    finally:
        fmu.terminate()
    message = str(err.value)
    assert message.startswith("plant: fmi2ExitInitializationMode returned Error")
    assert "radius_mm: expected > 0, got -1" in message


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
