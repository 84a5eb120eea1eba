"""Parameters read from calibration files (twin.scenario.calibrated): resolved and checked."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from twin.core.errors import ScenarioError
from twin.recording.reader import open_recording
from twin.replay.swaps import recorded_scenario
from twin.runner.run import Runner, RunOptions
from twin.scenario.load import load_scenario

SCENARIO = """\
name: calibrated
duration: 20 ms
components:
  src: {{class: "toys:Preset", period: 4 ms, parameters: {{value: {value}}}}}
"""


def setup(tmp_path: Path, value: str, parameters: dict | None = None) -> Path:
    (tmp_path / "cal").mkdir(exist_ok=True)
    (tmp_path / "cal" / "bench.json").write_text(
        json.dumps({"calibration": "toy", "parameters": parameters or {"value": 3.25, "g": 9.5}})
    )
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO.format(value=value))
    return path


def test_a_reference_reads_the_parameter_of_the_same_name_or_its_key(tmp_path):
    scenario = load_scenario(setup(tmp_path, "{calibrated: cal/bench.json}"))
    assert scenario.component("src").params["value"] == 3.25
    (calibration,) = scenario.calibrations
    assert calibration.path == (tmp_path / "cal" / "bench.json").resolve()
    assert '"value": 3.25' in calibration.text and len(calibration.sha256) == 64
    keyed = load_scenario(setup(tmp_path, "{calibrated: cal/bench.json, key: g}"))
    assert keyed.component("src").params["value"] == 9.5


def test_set_still_replaces_a_calibrated_value_and_may_name_one(tmp_path):
    path = setup(tmp_path, "{calibrated: cal/bench.json}")
    assert load_scenario(path, overrides={"src": {"value": 1.0}}).component("src").params == {
        "value": 1.0
    }
    keyed = {"src": {"value": {"calibrated": "cal/bench.json", "key": "g"}}}
    assert load_scenario(path, overrides=keyed).component("src").params == {"value": 9.5}


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (
            "{calibrated: cal/bench.json, key: nope}",
            "src.value: calibration file cal/bench.json has no parameter 'nope' "
            "(parameters: g, value)",
        ),
        ("{calibrated: cal/missing.json}", "src.value: cannot read calibration file"),
        ("{calibrated: 3}", "src.value: expected {calibrated: FILE, key: NAME} with strings"),
    ],
)
def test_a_bad_reference_is_one_problem_on_its_line(tmp_path, value, expected):
    with pytest.raises(ScenarioError) as info:
        load_scenario(setup(tmp_path, value))
    (problem,) = info.value.problems
    assert problem.line == 4
    assert problem.message.startswith(expected)


def test_a_file_without_parameters_is_refused(tmp_path):
    path = setup(tmp_path, "{calibrated: cal/bench.json}")
    (tmp_path / "cal" / "bench.json").write_text("[1, 2]")
    with pytest.raises(ScenarioError, match="expected a mapping with 'parameters'"):
        load_scenario(path)


def test_a_replay_resolves_the_calibration_the_run_read_not_todays_file(tmp_path):
    scenario = load_scenario(setup(tmp_path, "{calibrated: cal/bench.json}"))
    result = Runner(scenario, RunOptions(out_dir=tmp_path, foxglove=False)).run()
    # the file is recalibrated after the run, then removed: the replay reads what the run read
    setup(tmp_path, "{calibrated: cal/bench.json}", {"value": 99.0})
    again = recorded_scenario(open_recording(result.mcap))
    assert again.component("src").params["value"] == 3.25
    (tmp_path / "cal" / "bench.json").unlink()
    gone = recorded_scenario(open_recording(result.mcap))
    assert gone.component("src").params["value"] == 3.25
    assert gone.calibrations == scenario.calibrations
