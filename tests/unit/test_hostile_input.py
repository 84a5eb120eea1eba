"""Hostile scenario and campaign files: each is refused with one clear line (or runs correctly),
never with a traceback, a runaway or a run that "completes" on nonsense (issue 15)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from twin.campaigns.campaign import load_campaign
from twin.cli import main as twin_main
from twin.core.errors import ScenarioError
from twin.core.limits import MAX_FILE_BYTES, MAX_YAML_DEPTH, MAX_YAML_NODES
from twin.scenario.load import load_scenario, parse_overrides

ROOT = Path(__file__).resolve().parents[2]
TESTS = ROOT / "tests"
GOOD = """\
name: toy
duration: 100 ms
seed: 3
components:
  src: {class: "toys:Counter", period: 4 ms, parameters: {start: 0.0}}
  inc: {class: "toys:AddOne", period: 25 ms}
connections:
  - src.count -> inc.x
"""
ALIAS_BOMB = """\
a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]
b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]
c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]
d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]
e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]
f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]
g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]
h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]
i: &i [*h,*h,*h,*h,*h,*h,*h,*h,*h]
name: bomb
"""
MAX_RSS_KB = 100 * 1024


def write(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def problems(path: Path, **kw) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, **kw)
    return [p.render() for p in info.value.problems]


PEAK = """
import atexit, runpy, sys

def peak():  # the process's own high-water mark (VmHWM), not the forking parent's
    line = next(l for l in open("/proc/self/status") if l.startswith("VmHWM:"))
    print("peak-rss-kb", line.split()[1], file=sys.stderr)

atexit.register(peak)
sys.argv = ["twin", *sys.argv[1:]]
runpy.run_module("twin", run_name="__main__")
"""


def twin_subprocess(*args: str, env_path: str = "") -> tuple[int, str, int]:
    """``twin ARGS`` in a fresh interpreter: exit code, stderr (without the measurement) and the
    peak resident memory of that interpreter (kB)."""
    if not Path("/proc/self/status").exists():
        pytest.skip("needs /proc to measure the peak memory")
    env = {**os.environ, "PYTHONPATH": env_path} if env_path else None
    done = subprocess.run(
        [sys.executable, "-c", PEAK, *args], capture_output=True, text=True, env=env, cwd=ROOT
    )
    *lines, last = done.stderr.splitlines()
    assert last.startswith("peak-rss-kb "), done.stderr
    return done.returncode, "".join(f"{line}\n" for line in lines), int(last.split()[1])


def test_an_alias_bomb_is_refused_in_one_line_within_100_mb(tmp_path):
    path = write(tmp_path, ALIAS_BOMB)
    rc, err, rss_kb = twin_subprocess("validate", str(path))
    assert rc == 1
    assert err.splitlines()[1:] == [
        f"- line 6: expands to more than {MAX_YAML_NODES:,} YAML nodes (aliases counted at each "
        "use; the limit for these files)"
    ]
    assert "Traceback" not in err
    assert rss_kb < MAX_RSS_KB, f"peak RSS {rss_kb} kB"


def test_a_billion_draw_campaign_is_refused_in_one_line_within_100_mb(tmp_path):
    write(tmp_path, GOOD, "toy.yaml")
    campaign = write(
        tmp_path,
        """\
        scenario: toy.yaml
        random:
          draws: 1000000000
          parameters:
            src.start: {uniform: [0.0, 1.0]}
        """,
        "c.yaml",
    )
    rc, err, rss_kb = twin_subprocess(
        "sweep", str(campaign), "--out", str(tmp_path / "out"), env_path=str(TESTS)
    )
    assert rc == 1
    assert "- line 3: random.draws: expected at most 10,000 (the limit), got 1,000,000,000" in err
    assert "Traceback" not in err
    assert rss_kb < MAX_RSS_KB, f"peak RSS {rss_kb} kB"
    assert not (tmp_path / "out").exists()


def test_a_campaign_over_the_run_cap_is_refused_before_expanding(tmp_path):
    write(tmp_path, GOOD, "toy.yaml")
    grid = ", ".join(str(float(i)) for i in range(400))
    campaign = write(
        tmp_path,
        f"scenario: toy.yaml\nseeds: {{start: 0, count: 1000}}\ngrid:\n  src.start: [{grid}]\n",
        "c.yaml",
    )
    with pytest.raises(ScenarioError) as info:
        load_campaign(campaign)
    assert [p.message for p in info.value.problems] == [
        "the campaign expands to 400,000 runs (grid points x draws x seeds); the limit is 100,000"
    ]


def test_a_binary_scenario_file_is_one_line(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_bytes(b"name: x\n\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    assert twin_main(["validate", str(path)]) == 1
    assert capsys.readouterr().err == (
        f"ScenarioError: {path} has 1 problem:\n"
        "- line 4: expected a YAML text file, got binary data (a NUL byte at byte 16)\n"
    )
    path.write_bytes(b"name: caf\xe9\n")
    assert problems(path) == [
        "line 1: expected UTF-8 text, got byte 0xe9 at byte 9 (a binary file?)"
    ]


def test_nesting_10000_deep_is_one_line(tmp_path):
    path = write(tmp_path, "components: " + "[" * 10_000 + "]" * 10_000 + "\n")
    assert problems(path) == [
        f"line 1: nesting deeper than {MAX_YAML_DEPTH} levels (the limit for these files)"
    ]


def test_an_alias_that_contains_itself_is_one_line(tmp_path):
    path = write(tmp_path, GOOD + "description: &loop [1, *loop]\n")
    assert problems(path) == ["line 9: an alias refers to a node that contains it"]


def test_a_file_over_the_size_cap_is_refused_unread(tmp_path):
    path = write(tmp_path, GOOD + "# " + "x" * MAX_FILE_BYTES + "\n")
    assert problems(path) == [
        f"the scenario is larger than {MAX_FILE_BYTES:,} bytes (the limit for it)"
    ]


def test_yaml_values_that_python_cannot_build_are_problems(tmp_path):
    path = write(tmp_path, GOOD.replace("seed: 3", "seed: 2001-02-30"))
    assert problems(path) == ["line 3: cannot read '2001-02-30': day is out of range for month"]


def test_a_period_of_10_to_the_400_s_is_refused(tmp_path):
    path = write(tmp_path, GOOD.replace("period: 25 ms", "period: 1" + "0" * 400 + " s"))
    assert problems(path) == [
        "line 6: inc.period (about 1e400 s) must not exceed the duration (100 ms)"
    ]
    path = write(tmp_path, GOOD.replace("duration: 100 ms", "duration: 1" + "0" * 400 + " s"))
    assert problems(path) == ["line 2: 'duration' must be at most 604800 s, got about 1e400 s"]


def test_a_period_of_1_ns_is_refused(tmp_path):
    path = write(tmp_path, GOOD.replace("period: 4 ms", "period: 1 ns"))
    assert problems(path) == ["line 5: src.period must be at least 1 us, got 1 ns"]


def test_an_offset_beyond_the_duration_is_refused(tmp_path):
    path = write(tmp_path, GOOD.replace("period: 25 ms}", "period: 25 ms, offset: 40 s}"))
    assert problems(path) == [
        "line 6: inc.offset (40 s) must lie before the end of the run (100 ms): "
        "the component would never step"
    ]


def test_a_huge_delay_or_deadline_is_refused(tmp_path):
    text = GOOD.replace("  - src.count -> inc.x", "  - src.count -> inc.x: {delay: 1000000000 min}")
    assert problems(write(tmp_path, text)) == [
        "line 8: 'src.count -> inc.x': delay must be at most 604800 s, got 6e+10 s"
    ]
    text = GOOD + "bus: {deadline: 1" + "0" * 40 + " s}\n"
    assert problems(write(tmp_path, text)) == [
        "line 9: bus.deadline: expected more than 0 s and at most 604800 s, got 1e+40 s"
    ]


def test_set_reads_1e_minus_3_as_a_number():
    assert parse_overrides(["src.start=1e-3", "src.start=-2E+2", "a.b=1.0e-3"]) == {
        "src": {"start": -200.0},
        "a": {"b": 0.001},
    }
    assert parse_overrides(["src.start=1e-3"]) == {"src": {"start": 0.001}}
    assert parse_overrides(["a.b=e5", "a.c=1e", "a.d=0x10"]) == {
        "a": {"b": "e5", "c": "1e", "d": 16}
    }


def test_exponent_floats_are_numbers_in_scenario_files_too(tmp_path):
    scenario = load_scenario(write(tmp_path, GOOD.replace("start: 0.0", "start: 5e-1")))
    assert scenario.component("src").params["start"] == 0.5


def test_a_name_with_dot_dot_slash_is_refused(tmp_path):
    path = write(tmp_path, GOOD.replace("name: toy", "name: ../../etc/evil"))
    assert problems(path) == [
        "line 1: 'name' goes into file names: expected letters, digits, '.', '_' and '-' "
        "(starting with a letter or digit, at most 100), got '../../etc/evil'"
    ]


def test_record_path_allows_only_the_three_placeholders(tmp_path):
    path = write(tmp_path, GOOD + 'record: {path: "runs/{name.__class__}-{seed}.mcap"}\n')
    assert problems(path) == [
        "line 9: record.path 'runs/{name.__class__}-{seed}.mcap': expected only the "
        "placeholders {name}, {seed} and {run_id}, got {name.__class__}"
    ]
    path = write(tmp_path, GOOD + 'record: {path: "runs/{name:>999999999}.mcap"}\n')
    assert problems(path) == [
        "line 9: record.path 'runs/{name:>999999999}.mcap': {name}: expected no conversion and "
        "at most a width such as :04d"
    ]
    path = write(tmp_path, GOOD + 'record: {path: "runs/{name}-{seed:04d}-{run_id}.mcap"}\n')
    assert load_scenario(path).record_path == "runs/{name}-{seed:04d}-{run_id}.mcap"


def test_nan_and_infinity_are_refused_as_parameters(tmp_path):
    assert problems(write(tmp_path, GOOD.replace("start: 0.0", "start: .nan"))) == [
        "line 5: src.start: expected a finite number, got nan"
    ]
    assert problems(write(tmp_path, GOOD), overrides={"src": {"start": float("inf")}}) == [
        "line 5: src.start: expected a finite number, got inf"
    ]


def test_nan_in_a_campaign_grid_is_refused_in_one_line(tmp_path, capsys):
    write(tmp_path, GOOD, "toy.yaml")
    campaign = write(tmp_path, "scenario: toy.yaml\ngrid:\n  src.start: [0.0, .nan]\n", "c.yaml")
    assert twin_main(["sweep", str(campaign), "--out", str(tmp_path / "out")]) == 1
    assert capsys.readouterr().err == (
        f"ScenarioError: {campaign} has 1 problem:\n"
        "- line 3: src.start: expected a finite number, got nan\n"
    )


def write_description(tmp_path: Path) -> Path:
    """A third-party FMU's extracted folder: parameter e in [0.5, 2], k an Integer (its binary
    is a placeholder: validation reads the model description and sees that the binary is
    there; nothing here loads it)."""
    folder = tmp_path / "m_fmu"
    (folder / "binaries" / "linux64").mkdir(parents=True)
    (folder / "binaries" / "linux64" / "m.so").write_bytes(b"")
    path = folder / "modelDescription.xml"
    path.write_text(
        '<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="m" guid="{1}">'
        '<CoSimulation modelIdentifier="m"/><ModelVariables>'
        '<ScalarVariable name="y" valueReference="0" causality="output" variability="continuous">'
        "<Real/></ScalarVariable>"
        '<ScalarVariable name="e" valueReference="1" causality="parameter" variability="fixed">'
        '<Real start="1" min="0.5" max="2"/></ScalarVariable>'
        '<ScalarVariable name="k" valueReference="2" causality="parameter" variability="fixed">'
        '<Integer start="1"/></ScalarVariable>'
        "</ModelVariables><ModelStructure/></fmiModelDescription>"
    )
    return folder


def test_fmu_parameters_are_checked_against_the_model_description_min_max(tmp_path):
    description = write_description(tmp_path)
    text = f"""\
    name: third-party
    duration: 1 s
    components:
      plant: {{fmu: {description}, period: 10 ms, parameters: {{e: 0.2, k: 9999999999}}}}
    """
    assert problems(write(tmp_path, text)) == [
        "line 4: plant.e: expected a number in [0.5, 2], got 0.2",
        "line 4: plant.k: expected a number in [-2.14748e+09, 2.14748e+09], got 9999999999",
    ]
    assert load_scenario(write(tmp_path, text.replace("0.2", "0.5").replace("9999999999", "3")))


NEEDLE_SCENARIO = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"


@pytest.mark.parametrize(
    ("radius", "expected"),
    [
        (
            "0",
            "'needle': the FMU refuses its parameters at initialization: needle: "
            "fmi2ExitInitializationMode returned Error [Error] radius_mm: expected > 0, got 0",
        ),
        ("-100", "line 32: needle.radius_mm: expected a number >= 0 (mm), got -100"),
        (".nan", "line 32: needle.radius_mm: expected a finite number (mm), got nan"),
    ],
)
def test_twin_validate_refuses_radius_0_minus_100_and_nan(
    built_fmus, tmp_path, capsys, radius, expected
):
    text = NEEDLE_SCENARIO.read_text().replace("radius_mm: 100}", f"radius_mm: {radius}}}")
    path = tmp_path / "needle.yaml"
    path.write_text(text.replace("../fmus/", f"{ROOT}/fmus/"))
    assert twin_main(["validate", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.splitlines()[1:] == [f"- {expected}"]


@pytest.mark.parametrize("record", [False, True])
def test_tracker_noise_of_1e308_aborts_naming_the_port_and_the_time(built_fmus, tmp_path, record):
    from twin.recording.reader import RESULT_METADATA, open_recording
    from twin.runner.run import RunOptions, run_scenario

    options = RunOptions(
        overrides=parse_overrides(["tracker.noise_std_mm=1.0e+308"]),
        out_dir=tmp_path,
        record=record,
    )
    result = run_scenario(NEEDLE_SCENARIO, options)
    assert result.status == "aborted"
    assert result.reason.startswith("tracker.measured_tip2em: non-finite output ")
    assert result.reason.endswith(" at t = 0.025 s; it reaches no consumer and is not recorded")
    if record:
        recording = open_recording(result.mcap)
        assert recording.metadata[RESULT_METADATA]["reason"] == result.reason
        payloads = [m.payload for m in recording.messages()]
        assert payloads and not any(b"null" in p or b"NaN" in p for p in payloads)
        for topic in ("tracker/measured_tip2em", "controller/command"):
            assert all(t < 25_000_000 for _, t, _ in recording.messages([topic]))


def test_a_non_finite_output_never_reaches_its_consumer(tmp_path):
    from twin.runner.run import RunOptions, run_scenario

    text = GOOD.replace(
        '"toys:Counter", period: 4 ms, parameters: {start: 0.0}',
        '"toys:Blowup", period: 4 ms, parameters: {after: 3}',
    )
    result = run_scenario(write(tmp_path, text), RunOptions(record=False))
    assert result.status == "aborted"
    assert result.reason == (
        "src.count: non-finite output value = inf at t = 0.012 s; it reaches no consumer and "
        "is not recorded"
    )


def test_a_component_parameter_outside_its_declared_range_is_refused():
    from twin.core.component import ParamSpec, convert_parameter

    gain = ParamSpec("gain", 1.0, minimum=0.0, maximum=2.0, unit="1")
    assert convert_parameter(gain, 2) == 2.0
    for value, expected in [
        (2.5, "expected a number in [0, 2] (1), got 2.5"),
        (-1, "expected a number in [0, 2] (1), got -1"),
        (float("nan"), "expected a finite number (1), got nan"),
        (10**400, "expected a finite number (1), got an integer of 401 digits"),
    ]:
        with pytest.raises(ValueError, match=re.escape(expected)):
            convert_parameter(gain, value)
    offsets = ParamSpec("offsets_mm", [0.0], kind="list", maximum=5.0)
    with pytest.raises(ValueError, match=re.escape("expected a number <= 5, got [1, 6]")):
        convert_parameter(offsets, [1, 6])


def test_class_paths_are_dotted_names_and_never_a_main_module(tmp_path):
    for path, expected in [
        (
            "..relative:Import",
            "expected a class path 'package.module:Class', got '..relative:Import'",
        ),
        (":Nothing", "expected a class path 'package.module:Class', got ':Nothing'"),
        (
            "twin.__main__:Main",
            "'twin.__main__:Main': a __main__ module holds no component classes",
        ),
    ]:
        text = GOOD.replace('"toys:AddOne"', f'"{path}"')
        assert problems(write(tmp_path, text)) == [f"line 6: inc: {expected}"]


def test_a_nul_in_an_fmu_path_is_a_problem(tmp_path):
    text = GOOD.replace('class: "toys:AddOne"', 'fmu: "a\\0b.fmu"')
    assert problems(write(tmp_path, text)) == [
        "line 6: inc: expected a path to an .fmu file, got 'a\\x00b.fmu'"
    ]
