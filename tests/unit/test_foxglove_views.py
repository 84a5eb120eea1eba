"""The Foxglove views of a recording draw what is known and skip what is not (NaN values on a
port whose NaN means "not known"); such a NaN is read back as NaN, an infinity still aborts."""

from __future__ import annotations

import math

from toys import Appears

from twin.core.messages import decode_value
from twin.recording.reader import open_recording
from twin.runner.run import Runner, RunOptions
from twin.scenario.load import load_scenario

SCENARIO = """\
name: appears
duration: 40 ms
components:
  src: {class: "toys:Appears", period: 4 ms}
"""


def test_a_point_not_known_yet_is_not_drawn_and_the_run_completes(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO)
    result = Runner(load_scenario(path), RunOptions(out_dir=tmp_path)).run()
    assert result.status == "completed"
    recording = open_recording(result.mcap)
    nan_steps = [m for m in recording.decoded_messages(["src/point"]) if m[2]["x_mm"] is None]
    assert len(nan_steps) == 3  # 0, 4 and 8 ms
    views = [c for c in recording.channels if c.topic.startswith("foxglove/") and "src" in c.topic]
    assert views and all(c.message_count == 1 for c in views)  # drawn once, when it appeared


def test_a_not_known_value_is_read_back_as_nan(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO)
    result = Runner(load_scenario(path), RunOptions(out_dir=tmp_path)).run()
    port = Appears.OUTPUTS[0]
    values = [
        decode_value(port, m.payload)[1]
        for m in open_recording(result.mcap).messages(["src/point"])
    ]
    assert [all(math.isnan(v) for v in value) for value in values[:3]] == [True] * 3
    assert values[3].tolist() == [1.0, 2.0, 3.0]


def test_an_infinity_on_a_not_known_port_aborts_the_run(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO.replace("period: 4 ms}", "period: 4 ms, parameters: {before: inf}}"))
    result = Runner(load_scenario(path), RunOptions(out_dir=tmp_path)).run()
    assert result.status == "aborted"
    assert result.reason.startswith("src.point: non-finite output x_mm = inf at t = 0 s")


def test_nan_on_a_port_that_does_not_say_it_means_not_known_aborts_the_run(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO.replace("toys:Appears", "toys:AppearsOnAPlainPort"))
    result = Runner(load_scenario(path), RunOptions(out_dir=tmp_path)).run()
    assert result.status == "aborted"
    assert result.reason.startswith("src.point: non-finite output x_mm = nan at t = 0 s")
