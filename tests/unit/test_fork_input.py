"""`twin fork` on a recording whose phase and event messages are malformed (a forged or foreign
file), or that does not say which FMU build it ran: one ForkError, never a traceback."""

import json

import pytest

from twin.fmu.wrapper import fmu_digest
from twin.master.scheduler import EVENTS_TOPIC, PHASE_TOPIC
from twin.recording.reader import open_recording
from twin.recording.recorder import Recorder, run_metadata
from twin.runner.fork import ForkError, check_fmus, resolve_at
from twin.scenario.load import load_scenario


def recording(tmp_path, phases, events):
    path = tmp_path / "forged.mcap"
    with Recorder(path, metadata={"scenario_text": "name: toy\n", "seed": "0"}) as recorder:
        for topic, messages in ((PHASE_TOPIC, phases), (EVENTS_TOPIC, events)):
            channel = recorder.add_channel(topic, "Any", {"type": "object"})
            for i, message in enumerate(messages):
                recorder.write(channel, i * 1_000_000_000, json.dumps(message).encode())
    return open_recording(path)


GOOD_PHASES = [{"stamp_ns": 0, "phase": "home"}, {"stamp_ns": 5, "phase": "steer"}]
GOOD_EVENT = {"stamp_ns": 7, "source": "gate", "name": "open"}


@pytest.mark.parametrize(
    ("phases", "events", "at", "message"),
    [
        ([{"phase": "home"}], [], "home", r"runner/phase at 0.000 s: expected a non-negative"),
        ([{"stamp_ns": "0", "phase": "x"}], [], "x", "expected a non-negative integer 'stamp_ns'"),
        ([{"stamp_ns": 0, "phase": None}], [], "x", "expected a string 'phase'"),
        ([[1, 2]], [], "x", r"runner/phase at 0.000 s: expected a non-negative integer"),
        (GOOD_PHASES, [{"stamp_ns": 1, "name": "open"}], "open", "events at 0.000 s: .*'source'"),
        (GOOD_PHASES, [GOOD_EVENT, {"stamp_ns": 1, "source": 3}], "gate.open#2", "'source'"),
        (GOOD_PHASES, [{**GOOD_EVENT, "stamp_ns": None}], "gate.open", "'stamp_ns'"),
    ],
)
def test_malformed_phase_or_event_messages_give_one_fork_error(
    tmp_path, phases, events, at, message
):
    with pytest.raises(ForkError, match=rf"forged.mcap: .*{message}"):
        resolve_at(recording(tmp_path, phases, events), None, at)


def test_well_formed_phase_and_event_messages_resolve(tmp_path):
    rec = recording(tmp_path, GOOD_PHASES, [GOOD_EVENT])
    assert resolve_at(rec, None, "steer").t_ns == 5
    assert resolve_at(rec, None, "gate.open").t_ns == 7
    assert resolve_at(rec, None, "open").label == "event open#1"


def test_an_fmu_the_recording_holds_no_digest_of_is_refused(tmp_path, built_fmus):
    # the digest says the FMU is the build whose struct the saved state is: without one, refuse
    lung = built_fmus["lung"]
    text = f"name: toy\nduration: 1 s\ncomponents:\n  lung: {{fmu: {lung.path}, period: 10 ms}}\n"
    scenario_path = tmp_path / "toy.yaml"
    scenario_path.write_text(text)
    scenario = load_scenario(scenario_path)
    for digests, refused in (({}, True), ({"lung": fmu_digest(lung.path)}, False)):
        path = tmp_path / f"digests-{len(digests)}.mcap"
        metadata = run_metadata(
            scenario_name="toy", scenario_text=text, seed=0, run_id="r", fmu_sha256=digests
        )
        with Recorder(path, metadata=metadata):
            pass
        if refused:
            with pytest.raises(ForkError, match="lung: the recording holds no digest of its FMU"):
                check_fmus(open_recording(path), scenario)
        else:
            check_fmus(open_recording(path), scenario)
