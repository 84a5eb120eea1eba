"""Checkpoints on their own: our FMUs' saved state, checkpoints in a recording read back and
checked, a toy run resumed from each of its checkpoints in every service mode."""

import dataclasses
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
import zstandard

from twin.core.component import ComponentContext
from twin.core.errors import FmuError
from twin.core.state import CheckpointError
from twin.fmu.wrapper import FmuComponent
from twin.recording.checkpoints import (
    ATTACHMENT_PREFIX,
    MEDIA_TYPE,
    read_checkpoints,
    scenario_digest,
)
from twin.recording.reader import open_recording
from twin.recording.recorder import Recorder
from twin.replay.resimulate import compare_messages
from twin.replay.swaps import recorded_scenario
from twin.runner.checkpoints import Resume
from twin.runner.run import Runner, RunOptions
from twin.scenario.checkpoints import CheckpointPolicy
from twin.scenario.load import load_scenario

PERIOD_NS = 4_000_000
DRIVES = {
    "needle": lambda n: {"insertion_mm": [0.02 * n], "roll_rad": [0.01 * n]},
    "torsion": lambda n: {"base_roll_rad": [0.05 * n], "insertion_mm": [0.02 * n]},
    "transmission": lambda n: {"host_heartbeat": [float(n + 1)]},
    "lung": lambda n: {"breath_hold": [1.0 if 300 < n < 600 else 0.0]},
}
PARAMS = {"torsion": {"model": "stick_slip"}, "needle": {"model": "flexure"}}


def fmu(built_fmus, name, instance):
    params = {"fmu": str(built_fmus[name].path), **PARAMS.get(name, {})}
    return FmuComponent(instance, PERIOD_NS, params, ComponentContext(instance, 1))


def steps(component, drive, start, stop):
    out = []
    for n in range(start, stop):
        values = component.step(n * PERIOD_NS, {k: np.array(v) for k, v in drive(n).items()})
        out.append(np.concatenate([v for v in values.values()]))
    return np.array(out)


@pytest.mark.parametrize("name", sorted(DRIVES))
def test_each_of_our_fmus_continues_exactly_from_its_saved_state(built_fmus, name):
    first, second = fmu(built_fmus, name, "a"), fmu(built_fmus, name, "b")
    try:
        first.initialize(0)
        steps(first, DRIVES[name], 0, 400)
        saved = json.loads(json.dumps(first.save_state()))
        expected = steps(first, DRIVES[name], 400, 800)
        second.initialize(0)
        second.restore_state(saved)
        assert np.array_equal(steps(second, DRIVES[name], 400, 800), expected)
    finally:
        first.terminate()
        second.terminate()


def test_an_fmu_refuses_another_fmus_state_saying_why(built_fmus):
    torsion, needle = fmu(built_fmus, "torsion", "t"), fmu(built_fmus, "needle", "n")
    try:
        torsion.initialize(0)
        needle.initialize(0)
        saved = torsion.save_state()
        with pytest.raises(FmuError, match="the saved state is of FMI 2.0 GUID"):
            needle.restore_state(saved)
        forged = {**saved, "guid": needle._desc.guid}
        with pytest.raises(FmuError, match=r"\[Error\] deSerializeFMUstate: expected a state of"):
            needle.restore_state(forged)
    finally:
        torsion.terminate()
        needle.terminate()


TOY = """
name: toy
duration: 2 s
seed: 3
components:
  counter: {class: toys:Counter, period: 10 ms}
  noise: {class: toys:Noise, period: 7 ms}
  finish: {class: toys:FinishAt, period: 10 ms, parameters: {threshold: 150}}
services:
  add: {class: toys:AddOne, period: 20 ms}
  noisy: {class: toys:Noise, period: 30 ms}
connections:
  - counter.count -> add.x
  - add.y -> finish.x: {delay: 5 ms}
phases:
  - {name: warmup, until: "counter.count >= 40"}
  - {name: main, until: finish.done}
checkpoints: {events: [finish.done], every: 0.5 s}
"""


@pytest.fixture(scope="module")
def toy_recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("toy")
    path = folder / "toy.yaml"
    path.write_text(TOY)
    runner = Runner(load_scenario(path), RunOptions(out_dir=folder))
    result = runner.run()
    assert result.status == "completed"
    return open_recording(result.mcap)


def test_a_run_stores_its_phase_and_periodic_checkpoints(toy_recording):
    # finish.done ends the last phase, so the run: no checkpoint after it
    labels = [(c.t_ns, c.label) for c in read_checkpoints(toy_recording.path)]
    assert labels == [
        (390_000_000, "phase main"),
        (500_000_000, "time 0.5 s"),
        (1_000_000_000, "time 1 s"),
    ]
    assert toy_recording.metadata["twin.checkpoints"]["count"] == "3"


def test_checkpoints_are_found_in_a_file_with_bytes_after_its_end(toy_recording, tmp_path):
    # garbage after the footer: mcap's summary reader fails there, the scan does not
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(toy_recording.path.read_bytes() + bytes(range(185)))
    assert [(c.t_ns, c.label) for c in read_checkpoints(damaged)] == [
        (c.t_ns, c.label) for c in read_checkpoints(toy_recording.path)
    ]


@pytest.mark.parametrize("services", ["inprocess", "thread", "process"])
def test_resuming_from_each_checkpoint_records_every_message_again(toy_recording, services):
    scenario = recorded_scenario(toy_recording)
    checkpoints = read_checkpoints(toy_recording.path)
    if services != "inprocess":
        checkpoints = checkpoints[1:2]  # the bus modes: one (a process start costs seconds)
    for checkpoint in checkpoints:
        runner = Runner(
            scenario,
            RunOptions(services=services, resume=Resume(checkpoint, parent=toy_recording.path)),
        )
        runner.mcap_path = toy_recording.path.with_name(f"resumed-{services}.mcap")
        runner.run()
        identical, first, count, _ = compare_messages(
            toy_recording, open_recording(runner.mcap_path)
        )
        assert identical, (checkpoint.label, first)
        assert count == 491


def recording_with(tmp_path, name, media_type, data, text="name: toy\n"):
    path = tmp_path / f"{name}.mcap"
    with Recorder(path, metadata={"scenario_text": text, "seed": "0"}) as recorder:
        recorder.add_attachment(f"{ATTACHMENT_PREFIX}0", media_type, data, 0)
    return path


def packed(content):
    return zstandard.ZstdCompressor().compress(json.dumps(content).encode())


GOOD = {
    "format": 1,
    "t_ns": 5,
    "label": "phase x",
    "messages": 0,
    "scenario_sha256": scenario_digest("name: toy\n"),
    "seed": 0,
    "master": {},
    "components": {},
    "services": {},
    "views": None,
}


@pytest.mark.parametrize(
    ("media_type", "data", "message"),
    [
        ("application/octet-stream", packed(GOOD), "expected media type application/vnd"),
        (MEDIA_TYPE, b"\x80\x04\x95 pickle", "not a zstd-compressed checkpoint"),
        (MEDIA_TYPE, zstandard.ZstdCompressor().compress(b"{nan"), "not a JSON checkpoint"),
        (MEDIA_TYPE, packed({**GOOD, "extra": 1}), "expected the keys components, format"),
        (MEDIA_TYPE, packed({**GOOD, "format": 2}), "checkpoint format 2; this needle-twin"),
        (MEDIA_TYPE, packed({**GOOD, "t_ns": -1}), "expected 't_ns' to be a non-negative"),
        (MEDIA_TYPE, packed({**GOOD, "master": []}), "expected 'master' to be a mapping"),
        (MEDIA_TYPE, packed({**GOOD, "scenario_sha256": "0" * 64}), "another scenario"),
    ],
)
def test_a_malformed_or_foreign_checkpoint_is_refused_naming_it(
    tmp_path, media_type, data, message
):
    path = recording_with(tmp_path, "bad", media_type, data)
    with pytest.raises(
        CheckpointError, match=rf"bad.mcap: checkpoint twin.checkpoint/0: .*{message}"
    ):
        read_checkpoints(path)


def test_a_well_formed_checkpoint_reads_back(tmp_path):
    path = recording_with(tmp_path, "good", MEDIA_TYPE, packed(GOOD))
    (checkpoint,) = read_checkpoints(path)
    assert (checkpoint.t_ns, checkpoint.label, checkpoint.messages) == (5, "phase x", 0)


def test_runs_with_hardware_or_checkpoints_off_say_why_they_have_none(tmp_path):
    path = tmp_path / "off.yaml"
    path.write_text(
        TOY.replace("checkpoints: {events: [finish.done], every: 0.5 s}", "checkpoints: false")
    )
    result = Runner(load_scenario(path), RunOptions(out_dir=tmp_path)).run()
    recording = open_recording(result.mcap)
    assert recording.metadata["twin.checkpoints"] == {
        "count": "0",
        "disabled": "checkpoints: false",
    }
    assert read_checkpoints(result.mcap) == []
    assert CheckpointPolicy().enabled and not CheckpointPolicy(phases=False).enabled


def test_a_component_that_cannot_save_its_state_leaves_the_run_going_without_checkpoints(
    tmp_path,
):
    path = tmp_path / "unsaveable.yaml"
    path.write_text(
        TOY.replace("toys:Noise, period: 7 ms", "toys:Unsaveable, period: 7 ms").replace(
            "checkpoints: {events: [finish.done], every: 0.5 s}", "checkpoints: {every: 0.5 s}"
        )
    )
    result = Runner(load_scenario(path), RunOptions(out_dir=tmp_path)).run()
    assert result.status == "completed"
    index = open_recording(result.mcap).metadata["twin.checkpoints"]
    assert index["count"] == "0"
    assert index["failed"].startswith("at 0.39 s (phase main): noise: Unsaveable.handle: cannot")


@pytest.mark.parametrize(("moved", "into"), [("counter", "services"), ("add", "components")])
def test_a_component_saved_in_the_other_section_is_refused_in_one_line(
    toy_recording, tmp_path, moved, into
):
    # a forged checkpoint: an in-master component under services (or a service under components)
    checkpoint = read_checkpoints(toy_recording.path)[0]
    data = json.loads(json.dumps(checkpoint.data))
    source = "components" if into == "services" else "services"
    data[into][moved] = data[source].pop(moved)
    forged = dataclasses.replace(checkpoint, data=data)
    options = RunOptions(out_dir=tmp_path, resume=Resume(forged, parent=toy_recording.path))
    with pytest.raises(
        CheckpointError, match=rf"does not fit this scenario: (components|services) .*{moved}"
    ):
        Runner(recorded_scenario(toy_recording), options).run()


# where the transmission's state bytes hold n_per_pid and r[0] (after the 88-byte header): the
# struct from FmuBase.mode (x86-64: mode, start_time, time; r[270]; 7 axes of 136 bytes; h_sub,
# t_pid, n_sub, n_per_pid). The test reads each first, so a layout change fails here, not later.
STATE_HEADER = 88
R0_AT = STATE_HEADER + 20
N_PER_PID_AT = STATE_HEADER + 3156
FORGE_SCRIPT = """
import base64, json, struct, sys
import numpy as np
from twin.core.component import ComponentContext
from twin.core.errors import FmuError
from twin.fmu.wrapper import FmuComponent
path, at, fmt = sys.argv[1], int(sys.argv[2]), sys.argv[3]
expected, forged = map(float, sys.argv[4:])
def make(name):
    c = FmuComponent(name, 4_000_000, {"fmu": path}, ComponentContext(name, 1))
    c.initialize(0)
    return c
drive = {"host_heartbeat": np.array([1.0])}
first = make("a")
first.step(0, drive)
saved = first.save_state()
raw = bytearray(base64.b64decode(saved["state_b64"]))
assert struct.unpack_from(fmt, raw, at)[0] == expected, struct.unpack_from(fmt, raw, at)
struct.pack_into(fmt, raw, at, type(struct.unpack_from(fmt, raw, at)[0])(forged))
second = make("b")
try:
    second.restore_state({**saved, "state_b64": base64.b64encode(bytes(raw)).decode()})
except FmuError as exc:
    print("REFUSED", exc)
    sys.exit(0)
second.step(4_000_000, drive)
print("TOOK IT")
"""


@pytest.mark.parametrize(
    ("at", "fmt", "expected", "forged", "message"),
    [
        (N_PER_PID_AT, "<q", 10, 0, "expected n_per_pid >= 1, n_sub >= 0, hb_tick >= 0; got 0"),
        (R0_AT, "<d", 0.0, math.nan, r"r\[0\] is nan"),
        (STATE_HEADER, "<i", 2, 9, "mode 9 is not one of 0 to 4"),
    ],
)
def test_a_forged_transmission_state_is_refused_by_the_fmu_with_its_reason(
    built_fmus, at, fmt, expected, forged, message
):
    # n_per_pid 0 crashed the whole process (SIGFPE in the PID tick) before the FMU checked
    path = str(built_fmus["transmission"].path)
    args = [path, str(at), fmt, str(expected), str(forged)]
    done = subprocess.run(
        [sys.executable, "-c", FORGE_SCRIPT, *args], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "REFUSED" in done.stdout
    assert "deSerializeFMUstate: the state breaks an invariant of transmission" in done.stdout
    assert re.search(message, done.stdout), done.stdout
