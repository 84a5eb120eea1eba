"""Recorded-session analysis on one recorded gelatin-5dof-ekf run: counterfactual re-estimation
and re-simulation, replay onto the bus, Foxglove channels in the file and live on loopback."""

from __future__ import annotations

import base64
import contextlib
import json
import queue
import struct
from pathlib import Path

import pytest
import zenoh

from twin.recording.reader import open_recording
from twin.replay.bus_replay import (
    BusPublisher,
    PauseControl,
    ReplayOptions,
    TopicFilter,
    iter_messages,
    replay,
)
from twin.replay.reestimate import reestimate
from twin.replay.resimulate import compare_messages, resimulate
from twin.replay.swaps import CounterfactualError
from twin.runner.run import Runner, RunOptions
from twin.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[2]
FIVE_DOF = ROOT / "scenarios" / "gelatin-5dof-ekf.yaml"


class _LiveClient:
    """Connects to the run's live server from the runner's progress hook (the master's thread,
    so the run waits while it reads): records what is advertised and the first message."""

    def __init__(self) -> None:
        self.stack = contextlib.ExitStack()
        self.ws = None
        self.advertised: dict[int, dict] = {}
        self.subscribed: dict | None = None
        self.first_message: tuple[int, bytes] | None = None

    def __call__(self, t_ns: int, runner: Runner) -> None:
        from websockets.sync.client import connect

        if self.first_message is not None:
            return
        if self.ws is None:
            url = f"ws://127.0.0.1:{runner.live_server.port}"
            self.ws = self.stack.enter_context(
                connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10)
            )
        while True:
            try:
                frame = self.ws.recv(timeout=0.05 if self.subscribed else 2.0)
            except TimeoutError:
                break
            if isinstance(frame, bytes):
                opcode, sub_id, log_time = struct.unpack_from("<BIQ", frame)
                assert opcode == 1 and sub_id == 1
                self.first_message = (log_time, frame[13:])
                self.stack.close()
                return
            message = json.loads(frame)
            if message["op"] == "advertise":
                self.advertised |= {c["id"]: c for c in message["channels"]}
        if self.subscribed is None:
            tip = next(
                (c for c in self.advertised.values() if c["topic"] == "foxglove/needle/tip2em"),
                None,
            )
            if tip is not None:
                self.subscribed = tip
                self.ws.send(
                    json.dumps(
                        {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": tip["id"]}]}
                    )
                )


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, built_fmus):
    """One recorded 5DOF EKF steer, served live while it ran."""
    out = tmp_path_factory.mktemp("recorded")
    client = _LiveClient()
    scenario = load_scenario(FIVE_DOF)
    result = Runner(scenario, RunOptions(out_dir=out, live_port=0), on_progress=client).run()
    assert result.status == "completed"
    return Path(result.mcap), client


@pytest.fixture(scope="module")
def swapped_same(recorded, tmp_path_factory):
    """The recording re-estimated with its own EKF, and the copy it wrote."""
    path, _ = recorded
    out = tmp_path_factory.mktemp("swap") / "swap-ekf.mcap"
    return reestimate(path, "estimator", "TipEKF", out_path=out), out


def test_swap_with_the_same_estimator_reproduces_its_estimates_exactly(recorded, swapped_same):
    path, _ = recorded
    result, out = swapped_same
    assert result.swap.component == "ekf" and result.swap.same_as_recorded
    assert result.steps == open_recording(path).channel("ekf/estimated_tip2em").message_count
    assert {d.topic for d in result.differences} == {"ekf/estimated_tip2em", "ekf/uncertainty"}
    assert result.identical
    for d in result.differences:
        assert d.identical == d.samples > 500
    # The copy holds the recording plus the new estimates, payload for payload the same.
    copy = open_recording(out)
    old = [m.payload for m in iter_messages(open_recording(path)) if m.topic == "ekf/uncertainty"]
    new = [m.payload for m in copy.messages(["swap/ekf/uncertainty"])]
    assert new == old
    assert copy.message_count == open_recording(path).message_count + 2 * result.steps
    assert copy.metadata["twin.swap"]["class"] == "components.estimators:TipEKF"


def test_swap_with_another_estimator_reports_the_difference(recorded):
    path, _ = recorded
    result = reestimate(path, "estimator", "DeadbandLookup")
    assert result.swap.class_path == "components.estimators:DeadbandLookupEstimator"
    assert not result.swap.same_as_recorded and not result.identical
    (pose,) = [d for d in result.differences if d.topic == "ekf/estimated_tip2em"]
    assert pose.identical < pose.samples
    assert pose.angle_difference_deg[0] > 1.0
    (truth,) = result.truth
    assert truth.truth_topic == "needle/tip2em"
    # On the same data the lookup passes the measured position through, the EKF filters it; with
    # both on the calibrated deadband their rolls are within a degree on this seed (lookup 6.63,
    # EKF 6.79 deg over the run).
    assert truth.swapped_position_mm[0] > 5.0 * truth.recorded_position_mm[0]
    assert abs(truth.swapped_angle_deg[0] - truth.recorded_angle_deg[0]) < 1.0
    # A scenario component as NAME brings its class and its parameters (calibrated ones too).
    as_configured = reestimate(path, "ekf", "lookup")
    calibrated = {"calibrated": "../calibration/torsion-stick-slip.json"}
    assert as_configured.swap.params["left_deg"] == calibrated


def test_swap_in_the_learned_axangnet_reports_the_difference(recorded):
    path, _ = recorded
    result = reestimate(path, "estimator", "AxangNet")
    assert result.swap.class_path == "components.estimators.learned.services:AxangNetEstimator"
    (pose,) = [d for d in result.differences if d.topic == "ekf/estimated_tip2em"]
    assert pose.identical == 0 and pose.angle_difference_deg[0] > 0.5
    # its uncertainty port has another layout than the EKF's: not compared
    assert all(d.topic != "ekf/uncertainty" for d in result.differences)
    (truth,) = result.truth
    assert truth.truth_topic == "needle/tip2em"
    # on the recorded 5DOF measurements the learned roll beats the deadband EKF's
    assert truth.swapped_angle_deg[0] < truth.recorded_angle_deg[0]


def test_swap_targets_resolve_and_errors_name_what_was_expected(recorded):
    from twin.replay.swaps import recorded_scenario, resolve_target

    path, _ = recorded
    scenario = recorded_scenario(open_recording(path))
    # Three estimators in the scenario; the role picks the one in the loop (feeds the controller).
    assert resolve_target(scenario, "estimator").name == "ekf"
    assert resolve_target(scenario, "controller").name == "controller"
    assert resolve_target(scenario, "rigid").name == "rigid"
    with pytest.raises(CounterfactualError, match="no-such-thing.*TipEKF"):
        reestimate(path, "estimator", "no-such-thing")
    with pytest.raises(CounterfactualError, match="expected a component of gelatin-5dof-ekf"):
        reestimate(path, "planner", "TipEKF")
    with pytest.raises(CounterfactualError, match="runs in the master"):
        reestimate(path, "monitor", "components.needle.monitor:SteerMonitor")


def test_resimulate_with_the_same_controller_reproduces_every_message(
    recorded, swapped_same, tmp_path
):
    path, _ = recorded
    out = tmp_path / "resim.mcap"
    result = resimulate(path, {"controller": "SlidingModeController"}, out_path=out)
    assert result.swaps[0].component == "controller" and result.swaps[0].same_as_recorded
    assert result.identical, result.first_difference
    assert result.new_messages == result.recorded_messages == open_recording(path).message_count
    assert result.new_result["targeting_error_mm"] == result.recorded_result["targeting_error_mm"]
    assert not result.fmu_changes
    # The comparison itself sees a difference: the recording against its re-estimated copy.
    _, swapped = swapped_same
    same, first, _, _ = compare_messages(open_recording(path), open_recording(swapped))
    assert not same and "new swap/ekf/" in first


class _Collect:
    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []
        self.ticks: list[int] = []

    def channel(self, topic):
        return lambda payload: self.sent.append((topic, payload))

    def clock(self, t_ns):
        self.ticks.append(t_ns)


def test_replay_window_filter_loop_and_clock(recorded):
    path, _ = recorded
    recording = open_recording(path)
    every = list(iter_messages(recording))
    assert every == list(recording.messages())
    sink = _Collect()
    options = ReplayOptions(
        rate=0,
        topics=TopicFilter(("tracker/*",), r"^ekf/estimated"),
        start_offset_ns=2_000_000_000,
        end_ns=3_000_000_000,
        loop=True,
        loops=2,
        clock_period_ns=100_000_000,
    )
    stats = replay(recording, sink, options)
    wanted = [
        (m.topic, m.payload)
        for m in every
        if (m.topic.startswith("tracker/") or m.topic.startswith("ekf/estimated"))
        and 2_000_000_000 <= m.log_time_ns < 3_000_000_000
    ]
    assert len(wanted) == 4 * 40
    assert sink.sent == wanted + wanted
    assert stats.messages == 2 * len(wanted) and stats.passes == 2
    assert sink.ticks[:10] == [2_000_000_000 + k * 100_000_000 for k in range(10)]


def test_replay_pause_from_another_thread_holds_the_stream(recorded):
    path, _ = recorded
    recording = open_recording(path)
    control = PauseControl()
    seen: list[str] = []

    class Pausing(_Collect):
        def channel(self, topic):
            def put(payload):
                seen.append(topic)
                if len(seen) == 10:
                    control.toggle()
                    assert control.paused
                    import threading

                    threading.Timer(0.05, control.toggle).start()

            return put

    stats = replay(recording, Pausing(), ReplayOptions(rate=0, end_ns=500_000_000), control=control)
    assert stats.paused_s > 0.0
    assert stats.messages == len(seen) > 10


def test_replay_publishes_on_the_bus(recorded):
    path, _ = recorded
    recording = open_recording(path)
    topic = "tracker/measured_tip2em"
    with BusPublisher(recording, "replaytest") as bus:
        inbox: queue.SimpleQueue = queue.SimpleQueue()
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([bus.endpoint]))
        config.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(config) as listener:
            sub = listener.declare_subscriber(
                "twin/replaytest/**",
                lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes(), str(s.encoding))),
            )
            # Probe until the subscription has reached the replay's session.
            probe = bus.channel("probe")
            while True:
                probe(b"{}")
                try:
                    inbox.get(timeout=0.05)
                    break
                except queue.Empty:
                    pass
            stats = replay(recording, bus, ReplayOptions(rate=0, topics=TopicFilter((topic,))))
            got = []
            while len(got) < stats.messages:
                item = inbox.get(timeout=5)
                if item[0].endswith(topic):
                    got.append(item)
            sub.undeclare()
    recorded_payloads = [m.payload for m in recording.messages([topic])]
    assert [g[1] for g in got] == recorded_payloads
    assert got[0][0] == f"twin/replaytest/{topic}"
    assert got[0][2] == "application/json;twin.Pose"


def test_foxglove_channels_decode_with_the_plain_mcap_reader(recorded):
    from mcap.reader import make_reader

    from twin.recording.protobuf import Schema

    path, _ = recorded
    poses = {
        m.log_time_ns: json.loads(m.payload)
        for m in open_recording(path).messages(["ekf/estimated_tip2em"])
    }
    frames = {}
    scene = paths = 0
    with path.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            if not channel.topic.startswith("foxglove/"):
                continue
            assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
            decoded = Schema(schema.data).decode(schema.name, message.data)
            if channel.topic == "foxglove/ekf/estimated_tip2em":
                assert schema.name == "foxglove.FrameTransform"
                frames[message.log_time] = decoded
            elif channel.topic == "foxglove/scene":
                names = {e["id"] for e in decoded["entities"]}
                assert "workspace-ring-0" in names
                scene += 1
            elif channel.topic == "foxglove/needle/tip2em/path":
                (entity,) = decoded["entities"]
                assert entity["frame_id"] == "em" and entity["lines"][0]["points"]
                paths += 1
    assert scene == 1 and paths > 50
    assert sorted(frames) == sorted(poses)
    t, frame = sorted(frames.items())[-1]
    pose = poses[t]
    assert frame["parent_frame_id"] == "em" and frame["child_frame_id"] == "estimated_tip"
    assert frame["translation"]["x"] == pytest.approx(pose["x_mm"] * 1e-3, abs=1e-15)
    assert frame["rotation"]["w"] == pose["qw"]
    assert frame["timestamp"]["seconds"] * 10**9 + frame["timestamp"]["nanos"] == t


def test_live_server_serves_the_view_on_loopback(recorded):
    from twin.recording.protobuf import Schema

    _, client = recorded
    topics = {c["topic"]: c for c in client.advertised.values()}
    assert topics["foxglove/needle/tip2em"]["schemaName"] == "foxglove.FrameTransform"
    assert "foxglove/scene" in topics
    assert client.first_message is not None
    log_time, payload = client.first_message
    schema = Schema(base64.b64decode(client.subscribed["schema"]))
    frame = schema.decode("foxglove.FrameTransform", payload)
    assert frame["parent_frame_id"] == "em" and frame["child_frame_id"] == "tip"
    assert frame["timestamp"]["seconds"] * 10**9 + frame["timestamp"]["nanos"] == log_time


def test_report_writes_pngs_and_a_self_contained_html(recorded, tmp_path):
    from html.parser import HTMLParser

    from twin.replay.report import PLOTS, write_report

    path, _ = recorded
    recording = open_recording(path)
    report = write_report([path, path], tmp_path / "report")
    assert report.html_path == tmp_path / "report" / "report.html"
    assert [p.name for p in report.plots] == list(PLOTS)

    class Images(HTMLParser):
        def __init__(self):
            super().__init__()
            self.images = {}

        def handle_starttag(self, tag, attrs):
            if tag == "img":
                attrs = dict(attrs)
                self.images[attrs["alt"]] = base64.b64decode(attrs["src"].partition(",")[2])

    parser = Images()
    parser.feed(report.html_path.read_text())
    for plot in report.plots:
        assert plot.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
        assert parser.images[plot.stem] == plot.read_bytes()
    first, second = report.metrics
    assert first == second
    expected = float(recording.metadata["twin.result"]["targeting_error_mm"])
    assert float(first["targeting_error_mm (mm)"]) == pytest.approx(expected, rel=1e-3)
    assert first["deadline misses"] == "0"
    ekf = first["ekf/estimated_tip2em vs needle/tip2em: angular error mean / p95 / max (deg)"]
    rigid = first["rigid/estimated_tip2em vs needle/tip2em: angular error mean / p95 / max (deg)"]
    assert float(ekf.split(" / ")[0]) < float(rigid.split(" / ")[0])


def test_replay_options_and_filters_name_what_was_expected(recorded):
    from twin.recording.reader import RecordingError

    path, _ = recorded
    with pytest.raises(RecordingError, match="--rate: expected a finite number >= 0"):
        ReplayOptions(rate=-1)
    with pytest.raises(RecordingError, match=r"--end: expected after --start \(2 s\), got 1 s"):
        ReplayOptions(start_offset_ns=2_000_000_000, end_ns=1_000_000_000)
    with pytest.raises(RecordingError, match="--regex '\\(': not a valid regex"):
        TopicFilter(regex="(")
    with pytest.raises(RecordingError, match="no topic matches the filter"):
        replay(open_recording(path), _Collect(), ReplayOptions(topics=TopicFilter(("nope/*",))))


def test_cli_replay_and_swap(recorded, tmp_path, capsys):
    from twin.cli import main

    path, _ = recorded
    assert main(["replay", str(path), "--rate", "0", "--topics", "tracker/*", "--no-clock"]) == 0
    out = capsys.readouterr().out
    count = sum(
        c.message_count for c in open_recording(path).channels if c.topic.startswith("tracker/")
    )
    assert f"replayed   {count} messages, 1 pass(es)" in out
    swapped = tmp_path / "rigid.mcap"
    assert main(["replay", str(path), "--swap", "estimator=rigid", "--out", str(swapped)]) == 0
    out = capsys.readouterr().out
    assert "ekf: components.estimators:RigidRollEstimator (counterfactual)" in out
    assert "vs truth" in out and swapped.exists()
    assert main(["replay", str(path), "--swap", "estimator"]) == 1
    assert "--swap: expected TARGET=NAME, got 'estimator'" in capsys.readouterr().err


def test_keyboard_pauses_and_stops_only_on_a_terminal(monkeypatch):
    import os
    import pty
    import sys
    import time

    from twin.cli.replay import _keyboard

    control = PauseControl()
    main_fd, terminal_fd = pty.openpty()
    terminal = os.fdopen(terminal_fd, "r")
    monkeypatch.setattr(sys, "stdin", terminal)

    def wait_for(condition):
        deadline = time.monotonic() + 10
        while not condition() and time.monotonic() < deadline:
            time.sleep(0.01)
        return condition()

    try:
        with _keyboard(control):
            os.write(main_fd, b" ")
            assert wait_for(lambda: control.paused)
            os.write(main_fd, b" ")
            assert wait_for(lambda: not control.paused)
            os.write(main_fd, b"q")
            assert wait_for(lambda: control.stopped)
    finally:
        terminal.close()
        os.close(main_fd)
    # Not a terminal: nothing listens.
    with open(os.devnull) as null:
        monkeypatch.setattr(sys, "stdin", null)
        other = PauseControl()
        with _keyboard(other):
            assert not other.paused


def test_decoded_messages_are_the_json_channels_and_name_a_protobuf_one(recorded):
    from twin.recording.reader import RecordingError

    path, _ = recorded
    rec = open_recording(path)
    json_topics = {c.topic for c in rec.channels if c.message_encoding == "json"}
    assert json_topics and len(json_topics) < len(rec.channels)  # Foxglove views recorded too
    decoded = list(rec.decoded_messages())
    assert {t for t, _, _ in decoded} <= json_topics
    assert len(decoded) == sum(c.message_count for c in rec.channels if c.topic in json_topics)
    with pytest.raises(RecordingError, match="'foxglove/scene' holds protobuf messages, not JSON"):
        next(rec.decoded_messages(["foxglove/scene"]))
