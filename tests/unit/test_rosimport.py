"""ROS bags written with rosbags import into twin recordings that replay and report."""

from __future__ import annotations

import json

import pytest

from twin.recording.reader import open_recording
from twin.recording.ros_import import BagImportError, import_bag, parse_mapping, twin_topic
from twin.replay.bus_replay import ReplayOptions, replay

N = 40
PERIOD_NS = 25_000_000
START_NS = 1_700_000_000_000_000_000


def _poses(typestore):
    types = typestore.types
    for k in range(N):
        stamp = START_NS + k * PERIOD_NS
        extra = {"seq": k} if "seq" in types["std_msgs/msg/Header"].__dataclass_fields__ else {}
        header = types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9),
            frame_id="em",
            **extra,
        )
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=0.001 * k, y=-0.002, z=0.05 + 0.0005 * k),
            orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8),
        )
        yield stamp, types["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)


def _write_ros2(path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=8) as writer:
        pose = writer.add_connection(
            "/aurora/tool0/pose", "geometry_msgs/msg/PoseStamped", typestore=store
        )
        flag = writer.add_connection("/gate/enable", "std_msgs/msg/Bool", typestore=store)
        text = writer.add_connection("/log", "std_msgs/msg/String", typestore=store)
        for k, (stamp, message) in enumerate(_poses(store)):
            writer.write(
                pose, stamp + 1000, store.serialize_cdr(message, "geometry_msgs/msg/PoseStamped")
            )
            if k % 10 == 0:
                data = store.serialize_cdr(
                    store.types["std_msgs/msg/Bool"](data=k % 20 == 0), "std_msgs/msg/Bool"
                )
                writer.write(flag, stamp + 2000, data)
                note = store.serialize_cdr(
                    store.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"
                )
                writer.write(text, stamp + 3000, note)


def _write_ros1(path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as writer:
        pose = writer.add_connection(
            "/aurora/tool0/pose", "geometry_msgs/msg/PoseStamped", typestore=store
        )
        for stamp, message in _poses(store):
            writer.write(
                pose, stamp + 1000, store.serialize_ros1(message, "geometry_msgs/msg/PoseStamped")
            )


@pytest.mark.parametrize("version", ["ros2", "ros1"])
def test_a_bag_imports_and_replays(tmp_path, version):
    bag = tmp_path / ("bag2" if version == "ros2" else "run.bag")
    (_write_ros2 if version == "ros2" else _write_ros1)(bag)
    out = tmp_path / "imported.mcap"
    result = import_bag(bag, out, mapping={"/aurora/tool0/pose": "tracker/measured_tip2em"})
    assert result.topics["/aurora/tool0/pose"] == "tracker/measured_tip2em"
    recording = open_recording(out)
    poses = [json.loads(m.payload) for m in recording.messages(["tracker/measured_tip2em"])]
    assert len(poses) == N
    # Header stamps, from the bag's first message; metres to mm.
    assert [p["stamp_ns"] for p in poses] == [k * PERIOD_NS for k in range(N)]
    assert poses[7]["x_mm"] == pytest.approx(7.0) and poses[7]["z_mm"] == pytest.approx(53.5)
    assert poses[7]["qz"] == 0.6 and poses[7]["qw"] == 0.8
    assert recording.channel("foxglove/tracker/measured_tip2em").schema_name == (
        "foxglove.FrameTransform"
    )
    assert recording.metadata["twin.import"]["start_time_ns"] == str(START_NS)
    if version == "ros2":
        assert result.topics["/gate/enable"] == "gate/enable"
        assert result.skipped == {"/log": "std_msgs/msg/String"}
        flags = [json.loads(m.payload)["value"] for m in recording.messages(["gate/enable"])]
        assert flags == [1.0, 0.0, 1.0, 0.0]

    sent = []

    class Collect:
        def channel(self, topic):
            return lambda payload: sent.append((topic, payload))

        def clock(self, t_ns):
            pass

    stats = replay(recording, Collect(), ReplayOptions(rate=0))
    assert stats.messages == recording.message_count == len(sent)
    assert [p for t, p in sent if t == "tracker/measured_tip2em"] == [
        m.payload for m in recording.messages(["tracker/measured_tip2em"])
    ]


def test_import_errors_name_what_was_expected(tmp_path):
    with pytest.raises(BagImportError, match="does not exist"):
        import_bag(tmp_path / "nope.bag", tmp_path / "x.mcap")
    with pytest.raises(BagImportError, match="expected /ROS/TOPIC=component/port"):
        parse_mapping(["tool0=tracker"])
    bag = tmp_path / "bag2"
    _write_ros2(bag)
    with pytest.raises(BagImportError, match="--map /missing: not in .*/aurora/tool0/pose"):
        import_bag(bag, tmp_path / "x.mcap", mapping={"/missing": "a/b"})
    assert twin_topic("/aurora/tool0/pose") == "aurora_tool0/pose"
    assert twin_topic("/pose") == "ros/pose"
