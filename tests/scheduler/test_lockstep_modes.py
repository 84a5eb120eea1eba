"""Services at one instant, three ways: called directly (the default), over zenoh on threads and
as processes. Independent services are ticked together (they step in parallel); a service that
reads another's output of the same instant waits for it. All three record the same messages."""

from __future__ import annotations

import pytest

from twin.recording.reader import open_recording
from twin.runner.run import RunOptions, run_scenario

SCENARIO = """\
name: lockstep-modes
duration: 40 ms
seed: 5
components:
  source: {class: toys:Counter, period: 1 ms}
services:
  a: {class: toys:AddOne, period: 1 ms}
  chained: {class: toys:AddOne, period: 1 ms}
  seeded: {class: toys:Noise, period: 5 ms}
connections:
  - source.count -> a.x
  - a.y -> chained.x
"""


def messages(path):
    return [(m.topic, m.log_time_ns, m.payload) for m in open_recording(path).messages()]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("modes")
    path = folder / "lockstep-modes.yaml"
    path.write_text(SCENARIO, encoding="utf-8")
    out = {}
    for services in ("inprocess", "thread", "process"):
        result = run_scenario(path, RunOptions(out_dir=folder / services, services=services))
        assert result.status == "completed", result.reason
        out[services] = messages(result.mcap)
    return out


def test_the_three_modes_record_the_same_messages(recordings):
    assert recordings["thread"] == recordings["inprocess"]
    assert recordings["process"] == recordings["inprocess"]


def test_a_chained_service_sees_the_output_of_the_same_instant(recordings):
    import json

    by_topic: dict[str, dict[int, float]] = {}
    for topic, stamp, payload in recordings["inprocess"]:
        if topic in ("source/count", "a/y", "chained/y"):
            by_topic.setdefault(topic, {})[stamp] = json.loads(payload)["value"]
    # count at t is n+1 (stepped at t = n ms); a adds one, chained adds one more, same instant.
    for stamp, count in by_topic["source/count"].items():
        assert by_topic["a/y"][stamp] == count + 1
        assert by_topic["chained/y"][stamp] == count + 2
    assert len(by_topic["chained/y"]) == 40
