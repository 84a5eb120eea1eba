"""Every reader takes every recording: info, replay, replay --swap, --resimulate, report and
import on a complete, a recovered (truncated), an imported and a foreign MCAP file give a
result, or one line saying what is missing (issue 15)."""

from __future__ import annotations

import importlib
import re
import sys
import threading
import time
from pathlib import Path

import pytest

from twin.cli import main as twin_main
from twin.recording.reader import open_recording

ROOT = Path(__file__).resolve().parents[2]
KINDS = ("complete", "truncated", "imported", "foreign")
NO_SCENARIO = (
    "CounterfactualError: {path}: expected a 'twin.run' metadata record with the scenario text "
    "(written by `twin run`), found none\n"
)


def _fuzz_tool():
    """tools/fuzz.py, importable by name (its worker processes import it again)."""
    tools = str(ROOT / "tools")
    if tools not in sys.path:
        sys.path.insert(0, tools)
    return importlib.import_module("fuzz")


@pytest.fixture(scope="module")
def recordings(built_fmus, tmp_path_factory) -> dict[str, Path]:
    """A run of the 5DOF EKF scenario (estimators behind the bus), its first two thirds as a
    killed writer leaves them, an imported ROS 2 bag and an MCAP file of another tool."""
    from twin.recording.ros_import import import_bag
    from twin.runner.run import RunOptions, run_scenario

    fuzz = _fuzz_tool()
    folder = tmp_path_factory.mktemp("recordings")
    text = (ROOT / "scenarios/gelatin-5dof-ekf.yaml").read_text()
    text = re.sub(r"(?m)^duration:.*$", "duration: 1.5 s", text)
    text = text.replace("../fmus/", f"{ROOT}/fmus/")
    text = text.replace("../calibration/", f"{ROOT}/calibration/")
    scenario = folder / "ekf.yaml"
    scenario.write_text(text)
    complete = Path(run_scenario(scenario, RunOptions(out_dir=folder / "runs")).mcap)
    data = complete.read_bytes()
    truncated = folder / "truncated.mcap"
    truncated.write_bytes(data[: len(data) * 2 // 3])
    bag = folder / "bag"
    fuzz.write_ros2_bag(bag)
    imported = folder / "imported.mcap"
    import_bag(bag, imported)
    foreign = folder / "foreign.mcap"
    fuzz.write_foreign_mcap(foreign)
    return {"complete": complete, "truncated": truncated, "imported": imported, "foreign": foreign}


@pytest.mark.parametrize("kind", KINDS)
def test_info_describes_every_kind(recordings, capsys, kind):
    assert twin_main(["info", str(recordings[kind]), "--json"]) == 0
    out = capsys.readouterr().out
    assert ('"recovered": true' in out) == (kind == "truncated")


@pytest.mark.parametrize("kind", KINDS)
def test_replay_publishes_every_kind_on_valid_keys(recordings, kind):
    """On the bus, with a subscriber: topics that start with ``/`` (ROS) are keys too."""
    import zenoh

    from twin.replay.bus_replay import BusPublisher, ReplayOptions, replay

    recording = open_recording(recordings[kind])
    received: list[str] = []
    with BusPublisher(recording, "readers") as bus:
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", f'["{bus.endpoint}"]')
        config.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(config) as session:
            lock = threading.Lock()

            def take(sample) -> None:
                with lock:
                    received.append(str(sample.key_expr))

            subscriber = session.declare_subscriber("twin/readers/**", take)
            time.sleep(0.3)  # the subscription reaches the publisher's peer
            stats = replay(recording, bus, ReplayOptions(rate=0, clock_period_ns=0))
            deadline = time.monotonic() + 10
            while len(received) < stats.messages and time.monotonic() < deadline:
                time.sleep(0.05)
            subscriber.undeclare()
    assert stats.messages == recording.message_count
    assert len(received) == stats.messages
    if kind == "foreign":
        assert "twin/readers/aurora/pose" in received


@pytest.mark.parametrize("kind", KINDS)
def test_replay_swap_reestimates_or_says_what_is_missing(recordings, tmp_path, capsys, kind):
    path = recordings[kind]
    out = tmp_path / "swap.mcap"
    rc = twin_main(["replay", str(path), "--swap", "estimator=TipEKF", "--out", str(out)])
    captured = capsys.readouterr()
    if kind in ("imported", "foreign"):
        assert rc == 1
        assert captured.err == NO_SCENARIO.format(path=path)
        return
    assert rc == 0
    steps = int(re.search(r"steps +(\d+)", captured.out).group(1))
    assert steps > 20
    assert re.search(rf"ekf/estimated_tip2em +{steps}/{steps} identical", captured.out)
    assert open_recording(out).complete


@pytest.mark.parametrize("kind", KINDS)
def test_resimulate_reruns_or_says_what_is_missing(recordings, tmp_path, capsys, kind):
    path = recordings[kind]
    out = tmp_path / "resim.mcap"
    rc = twin_main(["replay", str(path), "--resimulate", "--out", str(out)])
    captured = capsys.readouterr()
    if kind in ("imported", "foreign"):
        assert rc == 1
        assert captured.err == NO_SCENARIO.format(path=path)
        return
    assert rc == 0, captured.err
    if kind == "complete":
        assert "identical  every message (topic, time, payload) and their order" in captured.out
    else:  # the run is whole again; the recording held the first part of it
        assert "recovered recording: compared up to its end" in captured.out
        assert "identical  every message of the recovered part" in captured.out


@pytest.mark.parametrize("kind", KINDS)
def test_fork_continues_every_kind_or_says_what_is_missing(recordings, tmp_path, capsys, kind):
    path = recordings[kind]
    at = "0.5 s" if kind == "truncated" else "1 s"  # the truncated file ends before 1 s
    rc = twin_main(["fork", str(path), "--at", at, "--out", str(tmp_path)])
    captured = capsys.readouterr()
    if kind == "imported":
        assert (rc, captured.err) == (1, NO_SCENARIO.format(path=path))
        return
    if kind == "foreign":
        assert (rc, captured.err) == (
            1,
            f"ForkError: {path}: expected a recording written by `twin run`\n",
        )
        return
    assert rc == 0, captured.err
    assert "identical  every message of the parent" in captured.out
    if kind == "truncated":
        assert "recovered  the parent recording was recovered: compared up to its end" in (
            captured.out
        )
        assert twin_main(["fork", str(path), "--at", "1 s", "--out", str(tmp_path)]) == 1
        assert capsys.readouterr().err.startswith("ForkError: --at '1 s': the recording ends at ")


def test_report_takes_every_kind_side_by_side(recordings, tmp_path, capsys):
    paths = [str(recordings[k]) for k in KINDS]
    assert twin_main(["report", *paths, "--out", str(tmp_path / "report")]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "report" / "report.html").stat().st_size > 10_000
    assert "messages left out (not fitting their schema)" in out  # the foreign file's nulls


def test_a_recording_is_not_a_bag(recordings, tmp_path, capsys):
    for kind in KINDS:
        path = recordings[kind]
        assert twin_main(["import", str(path), "--out", str(tmp_path / "x.mcap")]) == 1
        assert capsys.readouterr().err.startswith(
            f"BagImportError: {path}: cannot read it as a ROS 1 or ROS 2 bag ("
        )
    assert not (tmp_path / "x.mcap").exists()


def test_a_ros1_bag_with_nothing_to_convert_is_one_line_and_leaves_no_file(tmp_path, capsys):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    bag = tmp_path / "log.bag"
    with Writer(bag) as writer:
        log = writer.add_connection("/log", "std_msgs/msg/String", typestore=store)
        message = store.serialize_ros1(
            store.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"
        )
        writer.write(log, 1_000_000_000, message)
    out = tmp_path / "out.mcap"
    assert twin_main(["import", str(bag), "--out", str(out)]) == 1
    assert capsys.readouterr().err.startswith(
        f"BagImportError: {bag}: nothing to import: no topic has a type that becomes a twin "
        "signal (topics: /log (std_msgs/msg/String); convertible: geometry_msgs PoseStamped"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.bag"]


def test_a_ros2_bag_without_message_definitions_imports_with_the_default_types(tmp_path, capsys):
    fuzz = _fuzz_tool()
    bag = tmp_path / "humble"
    fuzz.write_ros2_bag(bag)
    fuzz.strip_message_definitions(bag)
    out = tmp_path / "out.mcap"
    assert twin_main(["import", str(bag), "--out", str(out)]) == 0
    assert "imported   36 messages over 0.725 s" in capsys.readouterr().out
    assert open_recording(out).channel("aurora_tool0/pose").message_count == 30


def test_map_onto_a_type_that_cannot_be_converted_is_an_error(tmp_path, capsys):
    fuzz = _fuzz_tool()
    bag = tmp_path / "poses.bag"
    fuzz.write_ros1_bag(bag)
    out = tmp_path / "out.mcap"
    assert twin_main(["import", str(bag), "--out", str(out), "--map", "/log=tracker/log"]) == 1
    assert capsys.readouterr().err.startswith(
        "BagImportError: --map /log=tracker/log: its type std_msgs/msg/String has no twin "
        "message type (convertible: "
    )
    assert not out.exists()


def test_a_damaged_complete_recording_is_one_line_for_every_reader(recordings, tmp_path, capsys):
    data = bytearray(recordings["complete"].read_bytes())
    chunk = data.index(b"zstd")  # the first chunk's compression, then its data
    data[chunk + 40 : chunk + 60] = bytes(20)
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    for argv in (
        ["replay", str(path), "--rate", "0"],
        ["replay", str(path), "--swap", "estimator=TipEKF", "--out", str(tmp_path / "s.mcap")],
        ["report", str(path), "--out", str(tmp_path / "report")],
    ):
        assert twin_main(argv) == 1
        *_, last = capsys.readouterr().err.splitlines()  # a replay first says where it goes
        assert re.match(rf"RecordingError: {path}: damaged record at byte \d+ \(ZstdError: ", last)
        assert last.endswith("; the messages before it were read")


def test_replay_options_that_would_flood_the_bus_or_pace_by_nan_are_one_line(recordings, capsys):
    path = str(recordings["complete"])
    assert twin_main(["replay", path, "--rate", "nan"]) == 1
    assert capsys.readouterr().err == (
        "RecordingError: --rate: expected a finite number >= 0 (0: as fast as possible), got nan\n"
    )
    assert twin_main(["replay", path, "--clock-period", "1 ns"]) == 1
    assert capsys.readouterr().err == (
        "RecordingError: --clock-period: expected at least 1 ms (or --no-clock), got 1 ns\n"
    )


def _copy(src: Path, dst: Path, *, run: dict | None = None, payload=None) -> None:
    """A copy of a recording with its ``twin.run`` record replaced and each payload passed
    through ``payload(topic, data)``."""
    from mcap.writer import Writer

    from twin.recording.reader import RUN_METADATA, channel_schemas
    from twin.replay.bus_replay import iter_messages

    recording = open_recording(src)
    with dst.open("wb") as f:
        writer = Writer(f)
        writer.start()
        ids = {}
        for topic, name, encoding, data, message_encoding in channel_schemas(recording).values():
            schema = writer.register_schema(name, encoding, data) if name else 0
            ids[topic] = writer.register_channel(topic, message_encoding, schema)
        for message in iter_messages(recording):
            data = message.payload if payload is None else payload(message.topic, message.payload)
            writer.add_message(ids[message.topic], message.log_time_ns, data, message.log_time_ns)
        writer.add_metadata(RUN_METADATA, run or recording.metadata[RUN_METADATA])
        writer.finish()


def test_a_recorded_seed_that_is_no_integer_is_one_line(recordings, tmp_path, capsys):
    from twin.recording.reader import RUN_METADATA

    path = tmp_path / "seed.mcap"
    run = {**open_recording(recordings["complete"]).metadata[RUN_METADATA], "seed": "nan"}
    _copy(recordings["complete"], path, run=run)
    assert twin_main(["replay", str(path), "--resimulate", "--out", str(tmp_path / "r.mcap")]) == 1
    assert capsys.readouterr().err == (
        f"CounterfactualError: {path}: metadata seed: expected a non-negative integer, got 'nan'\n"
    )


def test_a_payload_that_is_not_its_channels_message_is_one_line(recordings, tmp_path, capsys):
    path = tmp_path / "payload.mcap"

    def damage(topic: str, data: bytes) -> bytes:
        return (
            data.replace(b'"x_mm":', b'"x_mm":null,"was":')
            if topic == "tracker/measured_tip2em"
            else data
        )

    _copy(recordings["complete"], path, payload=damage)
    out = tmp_path / "s.mcap"
    assert twin_main(["replay", str(path), "--swap", "estimator=TipEKF", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(
        "PortError: measured_tip2em: expected a message with stamp_ns and x_mm, y_mm, z_mm, qx, "
        "qy, qz, qw, got b'{"
    )
    assert len(err.splitlines()) == 1


def test_a_record_whose_length_field_lies_is_read_up_to_it(recordings, tmp_path, capsys):
    import struct

    data = bytearray(recordings["complete"].read_bytes())
    pos = 8  # after the magic: walk the records, note the chunks
    chunks = []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            chunks.append(pos)
        if opcode == 0x0F:  # data end: the summary follows
            break
        pos += 9 + length
    assert len(chunks) >= 2
    data[chunks[-1] + 1 : chunks[-1] + 9] = struct.pack("<Q", 2**63)
    del data[pos:]  # no summary: the file is read by a scan, as a killed writer's
    path = tmp_path / "lies.mcap"
    path.write_bytes(bytes(data))
    assert twin_main(["info", str(path), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"recovered": true' in out
    assert re.search(r'"recovery_note": "damaged record before byte \d+ \(', out), out
    assert twin_main(["report", str(path), "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "report.html").exists()
