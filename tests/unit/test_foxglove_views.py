"""The Foxglove views of a recording draw what is known and skip what is not (NaN values)."""

from __future__ import annotations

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
