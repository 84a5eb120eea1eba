"""FMUs with variables of every FMI type in a scenario, against fmpy's own ``simulate_fmu``.

The test FMUs (tests/fmus/typed: FMI 2.0 on the fmus/common scaffold; tests/fmus/typed3: FMI 3.0
with sized integers, Float32 and arrays) are strict about their communication points, as the
Reference FMUs are. A typed source (toys:TypedSource) feeds them new values every step; the same
inputs go to ``fmpy.simulate_fmu`` (its String input set after each step, which fmpy's input
table cannot carry), and every recorded output must equal fmpy's, value for value.
"""

import json

import numpy as np
import pytest
from toys import typed_values

from twin.recording.reader import open_recording
from twin.runner.run import RunOptions, run_scenario
from twin.scenario.load import load_scenario

PERIOD_S = 0.125  # a binary fraction: fmpy's and the twin's communication points agree exactly
DURATION_S = 3.0

FMI2_PARAMS = {
    "gain": 1.5,
    "offset_count": 9,
    "default_mode": "fast",
    "invert": True,
    "prefix": "p/",
}
FMI2_INPUTS = {"u": "u", "count": "count_in", "mode": "mode_in", "enable": "enable"}
FMI2_OUTPUTS = ("y", "count_out", "mode_out", "enabled_out", "label_out")

FMI3_PARAMS = {"gain": 2.5, "offset": -4, "weights": [0.75, -1.5]}
FMI3_INPUTS = {"u": "u", "w": "w", "count": "count_in", "mode": "mode_in", "enable": "enable"}
FMI3_OUTPUTS = ("y", "pos", "count_out", "ticks", "enabled_out", "label_out", "mode_out", "big")


def write_scenario(tmp_path, fmu, params, inputs, *, offset_ms=0, extra=""):
    lines = [f"  - source.{src} -> plant.{dst}" for src, dst in inputs.items()]
    lines.append("  - source.label -> plant.label_in")
    text = f"""
name: typed
duration: {DURATION_S} s
components:
  source: {{class: toys:TypedSource, period: 125 ms}}
  plant:
    fmu: {fmu}
    period: 125 ms
    offset: {offset_ms} ms
    parameters: {json.dumps(params)}
connections:
{chr(10).join(lines)}
{extra}"""
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "typed.yaml"
    path.write_text(text)
    return path


def recorded(mcap, component):
    """``{port: {stamp: payload dict}}`` of one component's recorded outputs."""
    out = {}
    for topic, _, message in open_recording(mcap).decoded_messages():
        name, _, port = topic.partition("/")
        if name == component:
            out.setdefault(port, {})[message["stamp_ns"]] = message
    return out


def fmpy_run(fmu, params, inputs, outputs, *, start_s, string_vrs):
    """fmpy's simulate_fmu on the TypedSource values. fmpy's input table and result carry no
    strings, and its table cannot mix an array input with scalars of the same type: the label
    and the array ``w`` are set, and the String outputs read, after every step (the initial
    String outputs come from a run of no steps on an instance of our own)."""
    import fmpy

    times = np.arange(start_s, DURATION_S + 1e-9, PERIOD_S)
    md = fmpy.read_model_description(str(fmu))
    types = {v.name: v for v in md.modelVariables}
    array_input = "w" in inputs
    inputs = {k: v for k, v in inputs.items() if k != "w"}
    dtype = [("time", np.float64)]
    for dst in inputs.values():
        var = types[dst]
        kind = {"Boolean": np.bool_, "Real": np.float64, "Float64": np.float64}.get(
            var.type, np.int64
        )
        dtype.append((dst, kind, tuple(var.shape)) if var.shape else (dst, kind))
    rows = []
    for t in times:
        values = typed_values(round(t / PERIOD_S))
        row = [t] + [tuple(values[s]) if len(values[s]) > 1 else values[s][0] for s in inputs]
        rows.append(tuple(row))
    signals = np.array(rows, dtype=dtype)
    label_in = types["label_in"].valueReference
    strings: dict[str, dict[int, str]] = {name: {} for name in string_vrs}

    def read_strings(fmu_instance, time):
        for name, vr in string_vrs.items():
            value = fmu_instance.getString([vr])[0]
            strings[name][round(time * 1e9)] = value.decode() if isinstance(value, bytes) else value

    def step_finished(time, recorder):
        read_strings(recorder.fmu, time)
        n = round(time / PERIOD_S)
        recorder.fmu.setString([label_in], [typed_values(n)["label"][0]])
        if array_input:
            recorder.fmu.setFloat64([types["w"].valueReference], typed_values(n)["w"])
        return True

    items = {"off": 1, "slow": 2, "fast": 3}  # fmpy takes an enumeration's value, not its name
    start_values = {
        k: items[v] if types[k].type == "Enumeration" else v
        for k, v in params.items()
        if k != "weights"
    }
    if "weights" in params:
        start_values["weights"] = np.array(params["weights"])
    start_values["label_in"] = typed_values(round(start_s / PERIOD_S))["label"][0]
    if array_input:
        start_values["w"] = np.array(typed_values(round(start_s / PERIOD_S))["w"])
    numbers = [o for o in outputs if o not in string_vrs]
    common = {"start_time": start_s, "output_interval": PERIOD_S, "input": signals}
    result = fmpy.simulate_fmu(
        str(fmu),
        stop_time=DURATION_S,
        start_values=dict(start_values),
        output=numbers,
        step_finished=step_finished,
        **common,
    )
    instance = fmpy.instantiate_fmu(fmpy.extract(str(fmu)), md, "CoSimulation")
    fmpy.simulate_fmu(
        str(fmu),
        stop_time=start_s,
        start_values=dict(start_values),
        fmu_instance=instance,
        terminate=False,
        **common,
    )
    read_strings(instance, start_s)
    instance.terminate()
    instance.freeInstance()
    return result, strings


def compare(result, strings, recorded_outputs, outputs, enums):
    """Every fmpy value against the recorded one at the same stamp; returns how many.

    An FMU that starts at its offset is initialized, as every component, with what its
    producers hold at the run's start (fmpy: the inputs at the experiment's start), and its
    initial outputs are published at the run's start: those are compared only without an
    offset."""
    compared = 0
    for row in result:
        stamp = round(float(row["time"]) * 1e9)
        if stamp not in recorded_outputs[outputs[0]]:
            continue
        for name in outputs:
            message = recorded_outputs[name][stamp]
            got = [message[f] for f in message if f != "stamp_ns"]
            if name in strings:
                want = [strings[name][stamp]]
                message = {k: v for k, v in message.items() if k != "stamp_ns"}
            else:
                want = list(np.atleast_1d(row[name]).tolist())
            if name in enums:
                want = [int(w) for w in want]
            assert got == want, (name, stamp, got, want)
            assert [type(g) for g in got] == [type(w) for w in want], (name, got, want)
            compared += 1
    return compared


@pytest.mark.parametrize("offset_ms", [0, 250])
def test_an_fmi2_fmu_of_every_type_records_what_fmpy_computes(tmp_path, test_fmus, offset_ms):
    fmu = test_fmus["typed"]
    scenario = write_scenario(tmp_path, fmu, FMI2_PARAMS, FMI2_INPUTS, offset_ms=offset_ms)
    result = run_scenario(scenario, RunOptions(out_dir=tmp_path, foxglove=False))
    assert (result.status, result.reason) == ("completed", f"duration {DURATION_S:g} s reached")
    outputs = recorded(result.mcap, "plant")
    fmpy_result, strings = fmpy_run(
        fmu,
        FMI2_PARAMS,
        FMI2_INPUTS,
        FMI2_OUTPUTS,
        start_s=offset_ms / 1000,
        string_vrs={"label_out": 1},
    )
    n = compare(fmpy_result, strings, outputs, FMI2_OUTPUTS, enums=("count_out", "mode_out"))
    steps = round((DURATION_S - offset_ms / 1000) / PERIOD_S) + (0 if offset_ms else 1)
    assert n == steps * len(FMI2_OUTPUTS)
    # the values have their JSON types in the recording: int, bool, str, float
    last = {p: outputs[p][round(DURATION_S * 1e9)] for p in FMI2_OUTPUTS}
    assert [type(last[p]["value"]) for p in FMI2_OUTPUTS] == [float, int, int, bool, str]


def test_an_fmi3_fmu_with_sized_integers_and_arrays_records_what_fmpy_computes(tmp_path, test_fmus):
    fmu = test_fmus["typed3"]
    scenario = write_scenario(tmp_path, fmu, FMI3_PARAMS, FMI3_INPUTS, offset_ms=125)
    result = run_scenario(scenario, RunOptions(out_dir=tmp_path, foxglove=False))
    assert result.status == "completed", result.reason
    outputs = recorded(result.mcap, "plant")
    fmpy_result, strings = fmpy_run(
        fmu, FMI3_PARAMS, FMI3_INPUTS, FMI3_OUTPUTS, start_s=0.125, string_vrs={"label_out": 13}
    )
    n = compare(fmpy_result, strings, outputs, FMI3_OUTPUTS, enums=("mode_out",))
    assert n == round((DURATION_S - 0.125) / PERIOD_S) * len(FMI3_OUTPUTS)
    assert outputs["big"][round(DURATION_S * 1e9)]["value"] == 2**40 + 23


def test_the_schema_of_a_typed_port_names_its_json_types_and_enumeration_items(tmp_path, test_fmus):
    from mcap.reader import make_reader

    scenario = write_scenario(tmp_path, test_fmus["typed"], FMI2_PARAMS, FMI2_INPUTS)
    result = run_scenario(scenario, RunOptions(out_dir=tmp_path, foxglove=False))
    with open(result.mcap, "rb") as stream:
        summary = make_reader(stream).get_summary()
    schemas = {
        c.topic: json.loads(summary.schemas[c.schema_id].data) for c in summary.channels.values()
    }
    value = {t: s["properties"]["value"] for t, s in schemas.items() if t.startswith("plant/")}
    assert value["plant/count_out"] == {"type": "integer"}
    assert value["plant/enabled_out"] == {"type": "boolean"}
    assert value["plant/label_out"] == {"type": "string"}
    assert value["plant/y"] == {"type": "number"}
    assert value["plant/mode_out"] == {
        "type": "integer",
        "enum": [1, 2, 3],
        "description": "1 off, 2 slow, 3 fast",
    }


def test_an_fmu_error_carries_the_fmus_own_words_everywhere(tmp_path, test_fmus):
    params = {**FMI2_PARAMS, "fail_at_s": 1.0}
    scenario = write_scenario(tmp_path, test_fmus["typed"], params, FMI2_INPUTS)
    said = "fail_at_s = 1 reached at t = 1: failing as asked"
    result = run_scenario(scenario, RunOptions(out_dir=tmp_path, foxglove=False))
    assert result.status == "aborted"
    assert result.reason.startswith("plant failed at t=1.000 s: plant: fmi2DoStep returned Error")
    assert said in result.reason
    recording = open_recording(result.mcap)
    assert said in recording.metadata["twin.result"]["reason"]
    aborts = [
        m["data"]["reason"]
        for _, _, m in recording.decoded_messages(["events"])
        if m["name"] == "abort"
    ]
    assert len(aborts) == 1 and said in aborts[0]


def test_the_cli_prints_the_fmus_log_line_of_an_abort(tmp_path, test_fmus, capsys):
    from twin.cli import main

    params = {**FMI2_PARAMS, "fail_at_s": 1.0}
    scenario = write_scenario(tmp_path, test_fmus["typed"], params, FMI2_INPUTS)
    assert main(["run", str(scenario), "--out", str(tmp_path), "--no-foxglove"]) == 2
    out = capsys.readouterr().out
    assert "[Error] fail_at_s = 1 reached at t = 1: failing as asked" in out


def test_a_real_output_cannot_feed_an_integer_input(tmp_path, test_fmus):
    from twin.core.errors import ScenarioError

    scenario = write_scenario(
        tmp_path, test_fmus["typed"], FMI2_PARAMS, {**FMI2_INPUTS, "u": "count_in"}
    )
    text = scenario.read_text().replace("  - source.count -> plant.count_in\n", "")
    scenario.write_text(text)
    with pytest.raises(
        ScenarioError, match="ports do not fit: kinds differ: the output is real, the input takes"
    ):
        load_scenario(scenario)


def test_an_extracted_fmu_folder_runs_as_the_fmu_file_does(tmp_path, test_fmus):
    import zipfile

    from twin.replay.resimulate import compare_messages

    folder = tmp_path / "typed-folder"
    with zipfile.ZipFile(test_fmus["typed"]) as zf:
        zf.extractall(folder)
    runs = {}
    for name, fmu in (("file", test_fmus["typed"]), ("folder", folder)):
        scenario = write_scenario(tmp_path / name, fmu, FMI2_PARAMS, FMI2_INPUTS)
        runs[name] = run_scenario(scenario, RunOptions(out_dir=tmp_path / name, foxglove=False))
    assert runs["folder"].status == "completed"
    identical, first, count, _ = compare_messages(
        open_recording(runs["file"].mcap), open_recording(runs["folder"].mcap)
    )
    assert identical, first
    assert count > 100


@pytest.mark.parametrize(
    ("what", "message"),
    [
        ("xml", "a model description alone cannot run; expected the .fmu file or the extracted"),
        ("no binary", "an FMU folder must hold this platform's binary binaries/linux64/typed.so"),
        ("sources", "it looks like FMU sources: build them (twin fmus build) and use the .fmu"),
    ],
)
def test_what_cannot_run_is_refused_at_validation(tmp_path, test_fmus, what, message):
    import re
    import shutil
    import zipfile

    from twin.core.errors import ScenarioError

    folder = tmp_path / "extracted"
    with zipfile.ZipFile(test_fmus["typed"]) as zf:
        zf.extractall(folder)
    shutil.rmtree(folder / "binaries")
    if what == "sources":
        (folder / "sources").mkdir(exist_ok=True)
    elif what == "no binary":
        shutil.rmtree(folder / "sources", ignore_errors=True)
    target = folder / "modelDescription.xml" if what == "xml" else folder
    scenario = write_scenario(tmp_path / "s", target, FMI2_PARAMS, FMI2_INPUTS)
    with pytest.raises(ScenarioError, match=r"line 7: plant: .*" + re.escape(message)):
        load_scenario(scenario)
