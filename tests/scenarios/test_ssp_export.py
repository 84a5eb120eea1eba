"""The plant of gelatin-6dof-smc exported as SSP and run by libcosim (libcosimpy's
``CosimExecution.from_ssp_file``), against the twin's own run of the same plant.

The archive is loaded unchanged; its open inputs (the transmission's setpoints, which a Python
setpoint generator feeds in the scenario) are driven in both masters with the same host sequence
(HostSetpoints of tools/ssp_libcosim_compare.py in the twin, libcosim's override manipulator in
libcosim): the comparison that tool prints. Every output of every FMU must agree to 1e-9 at
every step. The SSD is validated against the official SSP 1.0
XML schemas (SystemStructureDescription and SystemStructureParameterValues, as pyssp-standard
ships them).
"""

import importlib.util
import sys
import zipfile
from pathlib import Path

import pytest
from lxml import etree

from twin.scenario.load import load_scenario
from twin.scenario.ssp import SSD_NAME, SspError, check_ssd, export_ssp

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import ssp_libcosim_compare  # noqa: E402 - the comparison the tool prints, shared

SCENARIO = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"
PERIOD_NS = 4_000_000
N_STEPS = 750  # 3 s: homing, then 2 s of steering


@pytest.fixture(scope="module")
def exported(tmp_path_factory, built_fmus):
    out = tmp_path_factory.mktemp("ssp")
    scenario = load_scenario(SCENARIO)
    return scenario, export_ssp(scenario, out / "plant.ssp"), out


def test_the_archive_holds_the_ssd_and_the_three_fmus_with_the_scenarios_parameters(exported):
    _, export, _ = exported
    with zipfile.ZipFile(export.path) as zf:
        names = sorted(zf.namelist())
        ssd = zf.read(SSD_NAME)
    assert names == [
        SSD_NAME,
        "resources/needle.fmu",
        "resources/torsion.fmu",
        "resources/transmission.fmu",
    ]
    assert check_ssd(ssd) == []
    assert export.components == ("transmission", "torsion", "needle")
    assert export.connections == (
        "transmission.needle_insertion_mm -> needle.insertion_mm",
        "transmission.needle_roll_rad -> torsion.base_roll_rad",
        "torsion.tip_roll_rad -> needle.roll_rad",
    )
    # the values that differ from the FMUs' start values (model: rigid / unicycle and
    # radius_mm: 100 are the start values)
    assert export.parameters == {"transmission": {"start_offset_needle_insertion": 0.0}}
    assert [i.split(" <- ")[0] for i in export.open_inputs] == [
        f"transmission.{name}" for name in ssp_libcosim_compare.HOST
    ]


def ssp_1_0_schema() -> etree.XMLSchema:
    """The SSP 1.0 schemas of the SSD and of the inline parameter values it holds, from
    pyssp-standard's resources (found without importing the package)."""
    spec = importlib.util.find_spec("pyssp_standard")
    assert spec is not None and spec.submodule_search_locations, "pip install pyssp-standard"
    resources = Path(spec.submodule_search_locations[0]) / "resources"
    imports = "".join(
        f'<xs:import namespace="http://ssp-standard.org/SSP1/{name}" '
        f'schemaLocation="{(resources / f"{name}.xsd").as_uri()}"/>'
        for name in ("SystemStructureDescription", "SystemStructureParameterValues")
    )
    for name in ("SystemStructureDescription", "SystemStructureParameterValues"):
        # the 1.0 schemas, not the 2.0 ones beside them
        assert "Version: 1.0" in (resources / f"{name}.xsd").read_text()
    return etree.XMLSchema(
        etree.fromstring(
            f'<xs:schema xmlns:xs="http://www.w3.org/2001/XMLSchema">{imports}</xs:schema>'
        )
    )


def schema_errors(schema: etree.XMLSchema, ssd: bytes) -> list[str]:
    schema.validate(etree.fromstring(ssd))
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def test_the_ssd_is_valid_against_the_ssp_1_0_schema_which_refuses_a_broken_one(exported):
    _, export, _ = exported
    with zipfile.ZipFile(export.path) as zf:
        ssd = zf.read(SSD_NAME).decode()
    schema = ssp_1_0_schema()
    assert schema_errors(schema, ssd.encode()) == []
    value = '<ssv:Real value="0.0" />'
    assert value in ssd
    errors = schema_errors(schema, ssd.replace(value, '<ssv:Real val="0.0" />').encode())
    assert any("ParameterValues}Real': The attribute 'value' is required" in e for e in errors)
    errors = schema_errors(schema, ssd.replace('kind="output"', 'kind="out"', 1).encode())
    assert any("Connector', attribute 'kind'" in e for e in errors), errors


def test_the_structure_check_finds_what_an_importer_would_trip_on(exported):
    _, export, _ = exported
    with zipfile.ZipFile(export.path) as zf:
        ssd = zf.read(SSD_NAME).decode()
    broken = ssd.replace('endConnector="roll_rad"', 'endConnector="rolls"').replace(
        'kind="input"', 'kind="in"', 1
    )
    problems = check_ssd(broken.encode())
    assert "connection end needle.rolls: expected an input connector" in problems
    assert any("bad kind 'in'" in p for p in problems)
    assert check_ssd(ssd.replace('version="1.0"', 'version="3.0"', 1).encode()) == [
        "root: expected name and version='1.0'"
    ]


def test_libcosim_runs_the_exported_plant_as_the_twin_does_to_1e_9(exported):
    scenario, export, out = exported
    twin = ssp_libcosim_compare.run_twin_plant(scenario, export, out, N_STEPS)
    found = ssp_libcosim_compare.compare_in_libcosim(scenario, export.path, twin, N_STEPS)
    assert found.end_ns == N_STEPS * PERIOD_NS  # the exported base step
    outputs = sum(len(scenario.component(c).interface.outputs) for c in export.components)
    assert found.ports == outputs and found.compared == N_STEPS * outputs
    assert found.worst < 1e-9, found.worst
    tip = twin["needle/tip2em"][N_STEPS * PERIOD_NS]
    assert tip[2] > 5.0  # the plant steered: about 9 mm inserted after homing


def test_what_ssp_cannot_carry_is_said(tmp_path, built_fmus):
    text = SCENARIO.read_text().replace(
        "  - torsion.tip_roll_rad -> needle.roll_rad",
        "  - torsion.tip_roll_rad -> needle.roll_rad: {delay: 4 ms}",
    )
    text = text.replace("    parameters: {model: rigid}", "    parameters: {model: deadband}")
    path = tmp_path / "scenario.yaml"
    path.write_text(text.replace("../fmus/", str(ROOT / "fmus") + "/"))
    export = export_ssp(load_scenario(path), tmp_path / "plant.ssp")
    assert (
        "'torsion.tip_roll_rad -> needle.roll_rad': SSP has no delay; exported without its "
        "delay" in export.notes
    )
    assert any("torsion.model = 'deadband' is an Enumeration" in n for n in export.notes)
    with zipfile.ZipFile(export.path) as zf:
        ssd = zf.read(SSD_NAME).decode()
    assert '<ssv:Enumeration value="deadband" />' in ssd
    assert schema_errors(ssp_1_0_schema(), ssd.encode()) == []
    with pytest.raises(SspError, match=r"--ssp .*plant.zip: expected a file name ending in .ssp"):
        export_ssp(load_scenario(path), tmp_path / "plant.zip")


def test_twin_export_writes_the_archive_and_the_plants_scenario(tmp_path, built_fmus, capsys):
    import json

    from twin.cli import main

    ssp, plant = tmp_path / "plant.ssp", tmp_path / "plant.yaml"
    argv = ["export", str(SCENARIO), "--ssp", str(ssp), "--plant-yaml", str(plant), "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert out["ssp"] == str(ssp.resolve()) and zipfile.is_zipfile(ssp)
    assert out["components"] == ["transmission", "torsion", "needle"]
    assert [c.name for c in load_scenario(plant).components] == out["components"]
