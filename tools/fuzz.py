"""Fuzz every twin verb with malformed scenarios, campaigns, recordings and bags.

Usage::

    python tools/fuzz.py [--seed 1] [--scenarios 700] [--campaigns 300] [--recordings 300]
                         [--bags 60] [--budget-s 0] [--timeout-s 90] [--work DIR] [--json]

The inputs start from the real thing (the shipped scenarios and campaigns cut to a fraction of
a second, recordings of a real run, bags written with rosbags, MCAP files of another tool) and
are broken at the YAML level (keys removed, values replaced by hostile ones: NaN, 1e400 s,
``../``, alias bombs, deep nesting...) or at the byte level (truncations at random offsets, bit
flips, inserted bytes, foreign channels, garbage metadata). Each case goes through the verbs
that take it (``validate``, ``run``, ``sweep``, ``info``, ``replay``, ``replay --swap``,
``replay --resimulate``, ``report``, ``import``, ``calibrate``, ``fork``; the three slow ones,
``report``, ``--resimulate`` and ``fork``, on every third recording each), in a worker process,
through the CLI's entry point, with its stdout and stderr captured at the file-descriptor level.

A case counts as a **traceback** when the entry point raises, or its output holds a Python
traceback (``Traceback (most recent call last)``, ``Exception ignored``); as a **hang** when it
runs past ``--timeout-s`` (the worker is killed and replaced). Every case is generated from
``(seed, kind, index)`` and the base files, which stay in ``--work`` (the base recording
carries a run id of its own): ``--only KIND:INDEX --work SAME`` reruns one, and the failing
cases' files stay there too. The exit status is 1 when any case tracebacks or hangs.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import multiprocessing
import os
import random
import re
import shutil
import signal
import struct
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TRACEBACK_MARKS = ("Traceback (most recent call last)", "Exception ignored")
BASE_SCENARIOS = ("gelatin-6dof-smc", "gelatin-5dof-ekf", "gelatin-6dof-piecewise")
RUN_DURATION = "0.3 s"
RECORD_DURATION = "1.5 s"

# ---------------------------------------------------------------------------------- values

HOSTILE_SCALARS = (
    None,
    "",
    "x" * 5000,
    -1,
    0,
    1,
    2**63,
    10**40,
    -1e308,
    1e308,
    float("nan"),
    float("inf"),
    float("-inf"),
    True,
    "../../../../etc/passwd",
    "{name.__class__}",
    "{seed!r:>99999999}",
    "1 ns",
    "0 s",
    "-5 ms",
    "1" + "0" * 400 + " s",
    "25 parsecs",
    "1e-3",
    "NaN",
    "os:system",
    "..relative:Import",
    ":Nothing",
    "twin.__main__:Main",
    "components.tracking:NoSuchClass",
    "twin.component:Component",
    "a.b -> c.d",
    "\u202e\u0000\ufffd",
    "\U0001f600" * 50,
    "*",
    "/",
    "//",
)


def hostile_value(rng: random.Random) -> Any:
    roll = rng.random()
    if roll < 0.65:
        return rng.choice(HOSTILE_SCALARS)
    if roll < 0.75:
        return [rng.choice(HOSTILE_SCALARS) for _ in range(rng.randint(0, 4))]
    if roll < 0.82:
        return {str(rng.choice(HOSTILE_SCALARS))[:20]: rng.choice(HOSTILE_SCALARS)}
    if roll < 0.88:
        nested: Any = 1
        for _ in range(rng.randint(10, 90)):
            nested = [nested]
        return nested
    if roll < 0.94:
        return [0.5] * rng.randint(100, 3000)
    return {f"k{i}": i for i in range(rng.randint(100, 2000))}


def hostile_duration(rng: random.Random) -> Any:
    return rng.choice(
        (
            "1 ns",
            "999 ns",
            "0 s",
            "0.5 ns",
            "-1 s",
            "1" + "0" * rng.randint(20, 500) + " s",
            "31 s",
            "1e3 s",
            "1e400 s",
            1e400,
            float("nan"),
            "nan s",
            None,
            [],
            "4 ms ",
            "\t25ms",
            "25 MS",
            "8 days",
            "10000 min",
            rng.randint(-(10**6), 10**6),
        )
    )


# -------------------------------------------------------------------------- YAML mutations


def _paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(data, dict):
        for k, v in data.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += _paths(v, (*prefix, i))
    return out


def _get(data: Any, path: tuple) -> Any:
    for key in path:
        data = data[key]
    return data


def _set(data: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    _get(data, path[:-1])[path[-1]] = value
    return data


def _delete(data: Any, path: tuple) -> Any:
    if not path:
        return None
    parent = _get(data, path[:-1])
    del parent[path[-1]]
    return data


def mutate_data(data: Any, rng: random.Random, duration_keys: tuple[str, ...]) -> Any:
    """One to three structural mutations of parsed YAML."""
    import copy

    data = copy.deepcopy(data)
    for _ in range(rng.randint(1, 3)):
        paths = _paths(data)
        path = rng.choice(paths)
        action = rng.random()
        try:
            if action < 0.2 and path:
                data = _delete(data, path)
            elif action < 0.35 and path and path[-1] in duration_keys:
                data = _set(data, path, hostile_duration(rng))
            elif action < 0.5:
                durable = [p for p in paths if p and p[-1] in duration_keys]
                if durable:
                    data = _set(data, rng.choice(durable), hostile_duration(rng))
                else:
                    data = _set(data, path, hostile_value(rng))
            elif action < 0.8:
                data = _set(data, path, hostile_value(rng))
            elif action < 0.9 and isinstance(_get(data, path), dict):
                target = _get(data, path)
                target[str(rng.choice(HOSTILE_SCALARS))[:30] or "k"] = hostile_value(rng)
            elif isinstance(_get(data, path), dict) and _get(data, path):
                target = _get(data, path)
                key = rng.choice(list(target))
                target[f"{key}_copy"] = copy.deepcopy(target[key])
            else:
                data = _set(data, path, hostile_value(rng))
        except (KeyError, IndexError, TypeError):
            continue
    return data


def flip_bits(data: bytes, rng: random.Random, most: int) -> bytes:
    """1 to ``most`` random bits of ``data`` flipped."""
    out = bytearray(data)
    for _ in range(rng.randint(1, most)):
        i = rng.randrange(len(out))
        out[i] ^= 1 << rng.randrange(8)
    return bytes(out)


def insert_junk(data: bytes, rng: random.Random, most: int) -> bytes:
    """1 to ``most`` random bytes inserted at a random offset of ``data``."""
    i = rng.randint(0, len(data))
    junk = bytes(rng.randrange(256) for _ in range(rng.randint(1, most)))
    return data[:i] + junk + data[i:]


def mutate_text(text: str, rng: random.Random) -> bytes:
    """A byte-level mutation of a YAML file."""
    raw = text.encode("utf-8")
    roll = rng.random()
    if roll < 0.2:
        return raw[: rng.randint(0, len(raw))]
    if roll < 0.4:
        return flip_bits(raw, rng, 12)
    if roll < 0.5:
        return insert_junk(raw, rng, 40)
    if roll < 0.65:
        lines = text.splitlines(keepends=True)
        i = rng.randrange(len(lines))
        if rng.random() < 0.5:
            lines.insert(i, lines[rng.randrange(len(lines))])
        else:
            del lines[i]
        return "".join(lines).encode("utf-8")
    return rng.choice(SPECIAL_FILES)(text, rng)


def _alias_bomb(text: str, rng: random.Random) -> bytes:
    width = rng.randint(6, 12)
    lines = ['a0: &a0 ["lol"' + ', "lol"' * (width - 1) + "]"]
    for level in range(1, rng.randint(6, 10)):
        refs = ", ".join(f"*a{level - 1}" for _ in range(width))
        lines.append(f"a{level}: &a{level} [{refs}]")
    return ("\n".join(lines) + "\n" + text).encode("utf-8")


def _deep(text: str, rng: random.Random) -> bytes:
    n = rng.choice((100, 1000, 10_000, 50_000))
    if rng.random() < 0.5:
        return ("components: " + "[" * n + "]" * n + "\n").encode()
    return "".join(f"{'  ' * i}k{i}:\n" for i in range(min(n, 3000))).encode()


def _recursive_alias(text: str, rng: random.Random) -> bytes:
    return (text + "\nloop: &loop {self: *loop}\nlist: &l [*l, *l]\n").encode()


def _binary(text: str, rng: random.Random) -> bytes:
    return bytes(rng.randrange(256) for _ in range(rng.randint(1, 4000)))


def _huge(text: str, rng: random.Random) -> bytes:
    return text.encode() + b"\n# " + b"x" * 1_100_000 + b"\n"


def _two_docs(text: str, rng: random.Random) -> bytes:
    return (text + "\n---\n" + text).encode()


def _bom_crlf_tabs(text: str, rng: random.Random) -> bytes:
    choice = rng.randrange(3)
    if choice == 0:
        return b"\xef\xbb\xbf" + text.encode()
    if choice == 1:
        return text.replace("\n", "\r\n").encode()
    return text.replace("  ", "\t", 3).encode()


def _tags(text: str, rng: random.Random) -> bytes:
    return (
        text
        + rng.choice(
            (
                "\nx: !!python/object/apply:os.system ['true']\n",
                "\nx: !!binary '%%%'\n",
                "\nx: 2001-02-30\n",
                "\nx: !!timestamp 2001-13-45\n",
                "\nx: " + "9" * 5000 + "\n",
                "\nx: !custom 3\n",
                "\n? [a, b]\n: complex key\n",
                "\n? {a: 1}\n: complex key\n",
                "\nx: !!set {a, b}\n",
                "\nx: !!omap [a: 1]\n",
                "\n<<: {name: merged}\n",
            )
        )
    ).encode()


SPECIAL_FILES = (
    _alias_bomb,
    _deep,
    _recursive_alias,
    _binary,
    _huge,
    _two_docs,
    _bom_crlf_tabs,
    _tags,
    lambda text, rng: b"",
    lambda text, rng: b"\x00" * rng.randint(1, 100),
    lambda text, rng: b"- just\n- a\n- list\n",
    lambda text, rng: b"42\n",
)

# ------------------------------------------------------------------------------ the inputs


@dataclass
class Case:
    kind: str  # scenario, campaign, recording, bag
    index: int
    verb: str
    argv: list[str]
    files: list[Path] = field(default_factory=list)
    note: str = ""

    @property
    def ident(self) -> str:
        return f"{self.kind}:{self.index}"


class Inputs:
    """The base files every case is made from, written once under ``work/base``."""

    def __init__(self, work: Path):
        import yaml

        self.work = work
        self.base = work / "base"
        self.base.mkdir(parents=True, exist_ok=True)
        self.yaml = yaml
        self.scenarios: dict[str, str] = {}
        for name in BASE_SCENARIOS:
            text = (ROOT / "scenarios" / f"{name}.yaml").read_text(encoding="utf-8")
            text = text.replace("../fmus/", f"{ROOT}/fmus/")
            text = text.replace("../calibration/", f"{ROOT}/calibration/")
            self.scenarios[name] = re.sub(
                r"(?m)^duration:.*$", f"duration: {RUN_DURATION}", text, count=1
            )
        for name, text in self.scenarios.items():
            (self.base / f"{name}.yaml").write_text(text, encoding="utf-8")
        self.campaigns: dict[str, str] = {}
        for path in sorted((ROOT / "campaigns").glob("*.yaml")):
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
            data["scenario"] = str(self.base / "gelatin-6dof-smc.yaml")
            data["seeds"] = [1]
            data["record"] = False
            data.pop("random", None)
            if isinstance(data.get("grid"), dict):
                key, values = next(iter(data["grid"].items()))
                data["grid"] = {key: values[:2]}
            self.campaigns[path.stem] = yaml.safe_dump(data, sort_keys=False)
        self.recordings: dict[str, Path] = {}
        self.bags: dict[str, Path] = {}

    def make_recordings(self) -> None:
        """A real recording (with services: --swap and --resimulate work on it), its
        truncation, an imported bag and MCAP files of another tool."""
        from twin.recording.reader import open_recording
        from twin.runner.run import RunOptions, run_scenario

        text = self.scenarios["gelatin-5dof-ekf"].replace(
            f"duration: {RUN_DURATION}", f"duration: {RECORD_DURATION}"
        )
        scenario = self.base / "recorded.yaml"
        scenario.write_text(text, encoding="utf-8")
        # kept in --work: a recording carries a fresh run id, so the byte-level mutations of
        # ``--only`` repeat only on the same base recording
        complete = self.base / "runs" / "gelatin-5dof-ekf-1.mcap"
        if not complete.exists():
            result = run_scenario(scenario, RunOptions(out_dir=self.base / "runs"))
            assert Path(result.mcap or "") == complete, result.mcap
        self.recordings["complete"] = complete
        data = complete.read_bytes()
        truncated = self.base / "truncated.mcap"
        truncated.write_bytes(data[: len(data) * 2 // 3])
        self.recordings["truncated"] = truncated
        assert open_recording(truncated).recovered
        self.make_bags()
        from twin.recording.ros_import import import_bag

        imported = self.base / "imported.mcap"
        import_bag(self.bags["ros2"], imported)
        self.recordings["imported"] = imported
        foreign = self.base / "foreign.mcap"
        write_foreign_mcap(foreign)
        self.recordings["foreign"] = foreign

    def make_bags(self) -> None:
        ros1 = self.base / "poses.bag"
        write_ros1_bag(ros1)
        self.bags["ros1"] = ros1
        ros2 = self.base / "ros2"
        write_ros2_bag(ros2)
        self.bags["ros2"] = ros2
        humble = self.base / "humble"
        write_ros2_bag(humble)
        strip_message_definitions(humble)
        self.bags["humble"] = humble


def write_foreign_mcap(path: Path, rng: random.Random | None = None) -> None:
    """An MCAP file another tool could have written: ROS-style topics, JSON without schema,
    CDR, a value that does not fit its schema, no twin metadata."""
    from mcap.writer import CompressionType, Writer

    rng = rng or random.Random(0)
    compression = rng.choice((CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE))
    with path.open("wb") as f:
        writer = Writer(f, compression=compression, use_chunking=rng.random() < 0.8)
        writer.start(profile="ros2", library="another-tool")
        pose_schema = {
            "type": "object",
            "properties": {k: {"type": "number"} for k in ("x", "y", "z")},
            "required": ["x", "y", "z"],
        }
        pose = writer.register_channel(
            "/aurora/pose",
            "json",
            writer.register_schema("Pose", "jsonschema", json.dumps(pose_schema).encode()),
        )
        bare = writer.register_channel("/no/schema", "json", 0)
        cdr = writer.register_channel(
            "/chatter",
            "cdr",
            writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data"),
        )
        scalar_schema = {
            "type": "object",
            "properties": {"stamp_ns": {"type": "integer"}, "value": {"type": "number"}},
            "required": ["stamp_ns", "value"],
        }
        scalar = writer.register_channel(
            "odd/value",
            "json",
            writer.register_schema("twin.Scalar", "jsonschema", json.dumps(scalar_schema).encode()),
        )
        for k in range(60):
            t = 10**9 + k * 10**7
            writer.add_message(pose, t, json.dumps({"x": k, "y": 1, "z": 2}).encode(), t)
            writer.add_message(bare, t, b'{"a": [1, 2]}', t)
            writer.add_message(cdr, t, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", t)
            value = b"null" if k % 7 == 0 else str(k).encode()
            writer.add_message(scalar, t, b'{"stamp_ns": %d, "value": %s}' % (t, value), t)
        writer.add_metadata("another.tool", {"version": "3"})
        writer.finish()


def _poses(store: Any, n: int = 30) -> Any:
    types = store.types
    header_fields = types["std_msgs/msg/Header"].__dataclass_fields__
    for k in range(n):
        stamp = 1_700_000_000_000_000_000 + k * 25_000_000
        extra = {"seq": k} if "seq" in header_fields else {}
        header = types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9),
            frame_id="em",
            **extra,
        )
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=0.001 * k, y=-0.002, z=0.05),
            orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8),
        )
        yield stamp, types["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)


def write_ros1_bag(path: Path) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    path.unlink(missing_ok=True)
    with Writer(path) as writer:
        pose = writer.add_connection(
            "/aurora/tool0/pose", "geometry_msgs/msg/PoseStamped", typestore=store
        )
        text = writer.add_connection("/log", "std_msgs/msg/String", typestore=store)
        for stamp, message in _poses(store):
            writer.write(
                pose, stamp, store.serialize_ros1(message, "geometry_msgs/msg/PoseStamped")
            )
            note = store.types["std_msgs/msg/String"](data="hi")
            writer.write(text, stamp + 1, store.serialize_ros1(note, "std_msgs/msg/String"))


def write_ros2_bag(path: Path) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    shutil.rmtree(path, ignore_errors=True)
    with Writer(path, version=8) as writer:
        pose = writer.add_connection(
            "/aurora/tool0/pose", "geometry_msgs/msg/PoseStamped", typestore=store
        )
        flag = writer.add_connection("/gate/enable", "std_msgs/msg/Bool", typestore=store)
        for k, (stamp, message) in enumerate(_poses(store)):
            writer.write(pose, stamp, store.serialize_cdr(message, "geometry_msgs/msg/PoseStamped"))
            if k % 5 == 0:
                data = store.serialize_cdr(
                    store.types["std_msgs/msg/Bool"](data=True), "std_msgs/msg/Bool"
                )
                writer.write(flag, stamp + 1, data)


def strip_message_definitions(bag: Path) -> None:
    """Make a rosbags-written sqlite3 bag look like one of ROS 2 Humble: no stored message
    definitions, no type hashes, metadata version 5."""
    import sqlite3

    db = next(bag.glob("*.db3"))
    with contextlib.closing(sqlite3.connect(db)) as con:
        con.executescript(
            """
            DROP TABLE message_definitions;
            DROP TABLE IF EXISTS metadata;
            CREATE TABLE topics2(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
            INSERT INTO topics2 SELECT id, name, type, serialization_format, offered_qos_profiles
                FROM topics;
            DROP TABLE topics;
            ALTER TABLE topics2 RENAME TO topics;
            UPDATE schema SET schema_version = 3, ros_distro = 'humble';
            """
        )
        con.commit()
    meta = bag / "metadata.yaml"
    text = meta.read_text(encoding="utf-8")
    text = re.sub(r"\n\s+type_description_hash:\s*\n?\s*RIHS01_[0-9a-f]+", "", text)
    text = re.sub(r"(?m)^\s*(custom_data|ros_distro):.*\n", "", text)
    meta.write_text(text.replace("version: 8", "version: 5"), encoding="utf-8")


# ------------------------------------------------------------------------- byte mutations


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    roll = rng.random()
    if roll < 0.35:
        return data[: rng.randint(0, len(data))]
    if roll < 0.65:
        return flip_bits(data, rng, 20)
    if roll < 0.75:
        return insert_junk(data, rng, 64)
    if roll < 0.85:
        # a record length field made huge or zero: the readers must not trust it
        out = bytearray(data)
        i = rng.randrange(8, max(9, len(out) - 9))
        out[i + 1 : i + 9] = struct.pack("<Q", rng.choice((0, 1, 2**32, 2**63, 2**64 - 1)))
        return bytes(out)
    if roll < 0.92:
        return data + bytes(rng.randrange(256) for _ in range(rng.randint(1, 500)))
    i = rng.randrange(len(data))
    return data[:i] + b"\x00" * rng.randint(1, 4096) + data[i:]


def mutate_recording_metadata(src: Path, dst: Path, rng: random.Random) -> None:
    """A copy of a recording with foreign channels and garbage metadata added."""
    from mcap.writer import Writer

    from twin.recording.reader import RUN_METADATA, channel_schemas, open_recording
    from twin.replay.bus_replay import iter_messages

    recording = open_recording(src)
    run = dict(recording.metadata.get(RUN_METADATA, {}))
    choice = rng.randrange(7)
    if choice == 0 and "scenario_text" in run:
        run["scenario_text"] = _alias_bomb("", rng).decode() + run["scenario_text"]
    elif choice == 1:
        run["seed"] = rng.choice(("abc", "-1", "1e400", "nan", ""))
    elif choice == 2:
        run["overrides"] = rng.choice(("__import__('os').system('true')", "{1: 2}", "[", "{}" * 9))
    elif choice == 3 and "scenario_text" in run:
        text = run["scenario_text"]
        run["scenario_text"] = text[: rng.randint(0, len(text))]
    elif choice == 4:
        run["scenario_path"] = rng.choice(("/nonexistent/x.yaml", "", "../" * 30))
    elif choice == 5:
        run = {}
    schemas = channel_schemas(recording)
    with dst.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="fuzz")
        ids = {}
        for topic, name, encoding, data, message_encoding in schemas.values():
            schema_id = writer.register_schema(name, encoding, data) if name else 0
            ids[topic] = writer.register_channel(topic, message_encoding, schema_id)
        odd = rng.choice(("/", "a//b", "*", "$x/#", "x" * 3000, "events", "runner/phase"))
        ids[odd] = writer.register_channel(odd, "json", 0)
        for k, message in enumerate(iter_messages(recording)):
            writer.add_message(
                ids[message.topic], message.log_time_ns, message.payload, message.log_time_ns
            )
            if k % 97 == 0:
                writer.add_message(
                    ids[odd],
                    message.log_time_ns,
                    rng.choice((b"{}", b"[", b"\xff", b'{"phase": 1}')),
                    message.log_time_ns,
                )
        if run:
            writer.add_metadata(RUN_METADATA, {str(k): str(v) for k, v in run.items()})
        writer.add_metadata(
            "twin.result", {"status": "completed", "sim_time_s": rng.choice(("x", "nan", "1"))}
        )
        writer.finish()


# ------------------------------------------------------------------------------- the cases


def _rng(seed: int, kind: str, index: int) -> random.Random:
    digest = hashlib.sha256(f"{seed}:{kind}:{index}".encode()).digest()
    return random.Random(int.from_bytes(digest[:8], "little"))


def scenario_case(inputs: Inputs, seed: int, index: int) -> list[Case]:
    rng = _rng(seed, "scenario", index)
    name = rng.choice(BASE_SCENARIOS)
    text = inputs.scenarios[name]
    folder = inputs.work / "scenario" / str(index)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "s.yaml"
    if rng.random() < 0.6:
        data = mutate_data(
            inputs.yaml.safe_load(text), rng, ("duration", "period", "offset", "delay", "deadline")
        )
        try:
            path.write_text(inputs.yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        except inputs.yaml.YAMLError:
            path.write_bytes(mutate_text(text, rng))
    else:
        path.write_bytes(mutate_text(text, rng))
    cases = [Case("scenario", index, "validate", ["validate", str(path)], [path], name)]
    overrides: list[str] = []
    if rng.random() < 0.3:
        value = rng.choice(("1e-3", "nan", ".inf", "1e400", "-1", "[1, 2]", "{a: 1}", "", "x"))
        param = rng.choice(("tracker.noise_std_mm", "needle.radius_mm", "controller.x", "a.b"))
        overrides = ["--set", f"{param}={value}"]
    record = ["--no-record"] if rng.random() < 0.5 else ["--out", str(folder / "runs")]
    run_path = _short_run(path)
    cases.append(
        Case("scenario", index, "run", ["run", str(run_path), *overrides, *record], [path], name)
    )
    return cases


def _short_run(path: Path) -> Path:
    """The scenario to run: ``path`` itself, or a copy cut to RUN_DURATION when the mutation
    left a valid but long duration (``10000 min`` with its stop condition gone is a legitimate
    week-long simulation, not a hang; ``validate`` has seen the duration itself)."""
    from twin.core.timebase import parse_duration

    raw = path.read_bytes()
    match = re.search(rb"(?m)^duration: *(.+)$", raw)
    if match is None:
        return path
    try:
        duration_ns = parse_duration(match.group(1).decode("utf-8").strip().strip("'\""))
    except (ValueError, UnicodeDecodeError):
        return path
    if duration_ns <= parse_duration(RUN_DURATION):
        return path
    short = path.with_name("run.yaml")
    short.write_bytes(
        raw[: match.start()] + f"duration: {RUN_DURATION}".encode() + raw[match.end() :]
    )
    return short


def campaign_case(inputs: Inputs, seed: int, index: int) -> list[Case]:
    rng = _rng(seed, "campaign", index)
    name = rng.choice(sorted(inputs.campaigns))
    text = inputs.campaigns[name]
    folder = inputs.work / "campaign" / str(index)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "c.yaml"
    if rng.random() < 0.75:
        data = inputs.yaml.safe_load(text)
        extra = rng.randrange(5)
        if extra == 0:
            data["random"] = {
                "draws": rng.choice((1, 2, 10**9, 0, -1, 1.5, "x")),
                "parameters": {
                    "controller.insertion_speed_mm_per_s": rng.choice(
                        (
                            {"uniform": [4, 6]},
                            {"normal": [5, float("nan")]},
                            {"uniform": [float("-inf"), float("inf")]},
                            {"choice": []},
                            {"choice": [float("nan")]},
                            {"beta": [1, 2]},
                        )
                    )
                },
            }
        elif extra == 1:
            data["seeds"] = rng.choice(
                ({"start": 0, "count": 10**11}, {"start": -1}, [1, 1], [], "x", [2**70])
            )
        elif extra == 2:
            data["grid"] = {
                rng.choice(
                    ("tracker.noise_std_mm", "needle.radius_mm", "x.y", "tracker")
                ): rng.choice(
                    (
                        [float("nan")],
                        [0.1, 0.1],
                        [],
                        [0.0, 1e308],
                        list(range(2000)),
                        [[1]],
                        [0, -100],
                    )
                )
            }
        data = mutate_data(data, rng, ("scenario",))
        try:
            path.write_text(inputs.yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        except inputs.yaml.YAMLError:
            path.write_bytes(mutate_text(text, rng))
    else:
        path.write_bytes(mutate_text(text, rng))
    out = folder / "out"
    return [
        Case(
            "campaign",
            index,
            "sweep",
            ["sweep", str(path), "--out", str(out), "--jobs", "1"],
            [path],
            name,
        )
    ]


RECORDING_VERBS = ("info", "replay", "swap", "resimulate", "report", "calibrate", "fork")
SLOW_VERBS = {"report": 0, "resimulate": 1, "fork": 2}


def recording_case(inputs: Inputs, seed: int, index: int) -> list[Case]:
    rng = _rng(seed, "recording", index)
    name = rng.choice(sorted(inputs.recordings))
    src = inputs.recordings[name]
    folder = inputs.work / "recording" / str(index)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "r.mcap"
    roll = rng.random()
    if roll < 0.1:
        mutate_recording_metadata(src, path, rng)
    elif roll < 0.14:
        path.write_bytes(
            rng.choice(
                (b"", b"\x89MCAP0\r\n", b"not an mcap at all", b"\x89MCAP0\r\n" + b"\x00" * 100)
            )
        )
    elif roll < 0.16:
        path.mkdir()
    elif roll < 0.2 and name != "foreign":
        write_foreign_mcap(path, rng)
    else:
        path.write_bytes(mutate_bytes(src.read_bytes(), rng))
    argvs = {
        "info": ["info", str(path), *(["--json"] if rng.random() < 0.5 else [])],
        "replay": [
            "replay",
            str(path),
            "--rate",
            "0",
            *(["--no-clock"] if rng.random() < 0.5 else []),
            *(
                ["--topics", rng.choice(("tracker/*", "/*", "*", "[", "nothing"))]
                if rng.random() < 0.3
                else []
            ),
        ],
        "swap": [
            "replay",
            str(path),
            "--swap",
            rng.choice(
                (
                    "estimator=DeadbandLookup",
                    "estimator=TipEKF",
                    "ekf=x:y",
                    "controller=NoSuch",
                    "=",
                    "monitor=TipEKF",
                )
            ),
            "--out",
            str(folder / "swap.mcap"),
        ],
        "resimulate": ["replay", str(path), "--resimulate", "--out", str(folder / "resim.mcap")],
        "report": ["report", str(path), "--out", str(folder / "report")],
        "calibrate": ["calibrate", str(path)],
        "fork": [
            "fork",
            str(path),
            "--at",
            rng.choice(("1 s", "0.5 s", "steer", "homing", "ekf.nothing#2", "-1 s", "1e400 s")),
            *(["--swap", "estimator=TipEKF"] if rng.random() < 0.3 else []),
            "--out",
            str(folder / "fork"),
        ],
    }
    # report, resimulate and fork take seconds each: every third recording goes through each
    verbs = [v for v in RECORDING_VERBS if v not in SLOW_VERBS or SLOW_VERBS[v] == index % 3]
    return [Case("recording", index, verb, argvs[verb], [path], name) for verb in verbs]


def bag_case(inputs: Inputs, seed: int, index: int) -> list[Case]:
    rng = _rng(seed, "bag", index)
    name = rng.choice(sorted(inputs.bags))
    src = inputs.bags[name]
    folder = inputs.work / "bag" / str(index)
    folder.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        bag = folder / "bag"
        shutil.copytree(src, bag)
        targets = sorted(p for p in bag.iterdir() if p.is_file())
        victim = rng.choice(targets)
        if rng.random() < 0.1:
            victim.unlink()
        elif victim.suffix == ".yaml" and rng.random() < 0.7:
            victim.write_bytes(mutate_text(victim.read_text(encoding="utf-8"), rng))
        else:
            victim.write_bytes(mutate_bytes(victim.read_bytes(), rng))
    else:
        bag = folder / "b.bag"
        bag.write_bytes(mutate_bytes(src.read_bytes(), rng))
    out = folder / "imported.mcap"
    extra: list[str] = []
    if rng.random() < 0.4:
        extra = [
            "--map",
            rng.choice(
                (
                    "/aurora/tool0/pose=tracker/measured_tip2em",
                    "/log=a/b",
                    "/gate/enable=gate/steer_enable",
                    "/nope=a/b",
                    "x=y",
                )
            ),
        ]
        if rng.random() < 0.5:
            extra.append("--only-mapped")
    if rng.random() < 0.2:
        extra += ["--length-scale-to-mm", rng.choice(("nan", "inf", "0", "-1", "1e308"))]
    return [
        Case("bag", index, "import", ["import", str(bag), "--out", str(out), *extra], [bag], name),
        Case("bag", index, "info", ["info", str(out)], [out], name),
    ]


MAKERS = {
    "scenario": scenario_case,
    "campaign": campaign_case,
    "recording": recording_case,
    "bag": bag_case,
}

# ----------------------------------------------------------------------------- the worker


def _worker(conn: Any, work: str) -> None:
    """Run cases through ``twin.cli.main``; send back exit code, output and any exception."""
    os.setsid()  # a hang kills the worker's whole group (sweep workers, service processes)
    os.chdir(work)
    import twin.cli

    out_fd, err_fd = os.dup(1), os.dup(2)
    while True:
        job = conn.recv()
        if job is None:
            return
        capture = tempfile.TemporaryFile()  # noqa: SIM115 (its fd is dup2'ed, then closed)
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(capture.fileno(), 1)
        os.dup2(capture.fileno(), 2)
        raised = ""
        started = time.perf_counter()
        try:
            rc = twin.cli.main(job)
        except SystemExit as exc:  # argparse: a usage error
            rc = exc.code if isinstance(exc.code, int) else 2
        except BaseException as exc:
            import traceback

            rc = -1
            raised = "".join(traceback.format_exception(exc))
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(out_fd, 1)
            os.dup2(err_fd, 2)
        seconds = time.perf_counter() - started
        capture.seek(0)
        output = capture.read().decode("utf-8", "replace")
        capture.close()
        conn.send((rc, output[-4000:], raised, seconds))


class Pool:
    """One worker process; a case that runs past its timeout kills it (a hang)."""

    def __init__(self, work: Path):
        self.work = work
        self.context = multiprocessing.get_context("spawn")
        self.proc: Any = None
        self.conn: Any = None

    def _start(self) -> None:
        parent, child = self.context.Pipe()
        # not a daemon: a sweep in the worker starts worker processes of its own
        self.proc = self.context.Process(target=_worker, args=(child, str(self.work)))
        self.proc.start()
        self.conn = parent

    def run(self, argv: list[str], timeout_s: float) -> tuple[int | None, str, str, float]:
        if self.proc is None or not self.proc.is_alive():
            self._start()
        self.conn.send(argv)
        if not self.conn.poll(timeout_s):
            self._kill()
            return None, "", "", timeout_s
        try:
            return self.conn.recv()
        except (EOFError, OSError):  # the worker died (a crash in C code): no traceback
            self.proc = None
            return -9, "", "the worker process died", 0.0

    def _kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.join()
        self.proc = None

    def close(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            with contextlib.suppress(OSError):
                self.conn.send(None)
            self.proc.join(timeout=10)
            if self.proc.is_alive():
                self._kill()


# ----------------------------------------------------------------------------- the driver


@dataclass
class Outcome:
    case: Case
    rc: int | None
    seconds: float
    traceback: bool
    hang: bool
    output: str


@dataclass
class Summary:
    outcomes: list[Outcome]
    inputs: Counter
    wall_s: float
    stopped_by_budget: bool

    @property
    def tracebacks(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.traceback]

    @property
    def hangs(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.hang]

    def table(self) -> str:
        rows: dict[tuple[str, str], list[Outcome]] = {}
        for o in self.outcomes:
            rows.setdefault((o.case.kind, o.case.verb), []).append(o)
        lines = [
            f"{'input':<10} {'verb':<11} {'cases':>6} {'exit 0':>7} {'exit 1':>7} {'exit 2':>7} "
            f"{'other':>6} {'tracebacks':>11} {'hangs':>6} {'slowest s':>10}"
        ]
        for (kind, verb), outs in sorted(rows.items()):
            codes = Counter(o.rc for o in outs)
            other = len(outs) - codes[0] - codes[1] - codes[2]
            lines.append(
                f"{kind:<10} {verb:<11} {len(outs):>6} {codes[0]:>7} {codes[1]:>7} {codes[2]:>7} "
                f"{other:>6} {sum(o.traceback for o in outs):>11} {sum(o.hang for o in outs):>6} "
                f"{max(o.seconds for o in outs):>10.2f}"
            )
        inputs = ", ".join(f"{n} {k}s" for k, n in sorted(self.inputs.items()))
        lines.append(
            f"{inputs}; {len(self.outcomes)} verb runs in {self.wall_s:.0f} s; "
            f"{len(self.tracebacks)} tracebacks, {len(self.hangs)} hangs"
            + (" (stopped by the time budget)" if self.stopped_by_budget else "")
        )
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        return {
            "inputs": dict(self.inputs),
            "verb_runs": len(self.outcomes),
            "tracebacks": [o.case.ident + " " + o.case.verb for o in self.tracebacks],
            "hangs": [o.case.ident + " " + o.case.verb for o in self.hangs],
            "wall_s": self.wall_s,
            "stopped_by_budget": self.stopped_by_budget,
        }


def fuzz(
    work: Path,
    *,
    seed: int = 1,
    counts: dict[str, int] | None = None,
    budget_s: float = 0.0,
    timeout_s: float = 90.0,
    only: str | None = None,
    log: Any = None,
) -> Summary:
    """Generate and run the cases; see the module docstring.

    ``counts`` is the number of inputs per kind; the kinds are interleaved so that a time
    ``budget_s`` (0: none) that stops the run early still leaves every verb exercised.
    """
    counts = counts or {"scenario": 700, "campaign": 300, "recording": 300, "bag": 60}
    work.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    inputs = Inputs(work)
    if counts.get("recording") or counts.get("bag"):
        inputs.make_recordings()
    order: list[tuple[str, int]] = []
    longest = max(counts.values(), default=0)
    for index in range(longest):
        for kind in MAKERS:
            if index < counts.get(kind, 0):
                order.append((kind, index))
    if only is not None:
        kind, _, index = only.partition(":")
        order = [(kind, int(index))]
    pool = Pool(work)
    outcomes: list[Outcome] = []
    seen: Counter = Counter()
    stopped = False
    try:
        for kind, index in order:
            if budget_s and time.perf_counter() - started > budget_s:
                stopped = True
                break
            seen[kind] += 1
            for case in MAKERS[kind](inputs, seed, index):
                rc, output, raised, seconds = pool.run(case.argv, timeout_s)
                text = output + raised
                outcome = Outcome(
                    case,
                    rc,
                    seconds,
                    traceback=bool(raised) or any(m in text for m in TRACEBACK_MARKS),
                    hang=rc is None,
                    output=text,
                )
                outcomes.append(outcome)
                if log is not None and (outcome.traceback or outcome.hang):
                    what = "HANG" if outcome.hang else "TRACEBACK"
                    print(f"{what} {case.ident} {case.verb}: {' '.join(case.argv)}", file=log)
                    print(text[-3000:], file=log)
            if seen[kind] % 25 == 0 and log is not None:
                print(f"... {dict(seen)} inputs, {len(outcomes)} verb runs", file=log, flush=True)
    finally:
        pool.close()
    return Summary(outcomes, seen, time.perf_counter() - started, stopped)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scenarios", type=int, default=700)
    parser.add_argument("--campaigns", type=int, default=300)
    parser.add_argument("--recordings", type=int, default=300)
    parser.add_argument("--bags", type=int, default=60)
    parser.add_argument("--budget-s", type=float, default=0.0, help="stop after (0: never)")
    parser.add_argument("--timeout-s", type=float, default=90.0, help="a case's hang limit")
    parser.add_argument("--work", type=Path, help="where the cases go (default: a temp dir)")
    parser.add_argument("--only", help="rerun one input, KIND:INDEX (e.g. scenario:17)")
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")
    args = parser.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="twin-fuzz-"))
    counts = {
        "scenario": args.scenarios,
        "campaign": args.campaigns,
        "recording": args.recordings,
        "bag": args.bags,
    }
    summary = fuzz(
        work,
        seed=args.seed,
        counts=counts,
        budget_s=args.budget_s,
        timeout_s=args.timeout_s,
        only=args.only,
        log=sys.stderr,
    )
    print(summary.table())
    print(f"cases in {work}")
    if args.json:
        print(json.dumps(summary.to_json()))
    return 1 if summary.tracebacks or summary.hangs else 0


if __name__ == "__main__":
    sys.exit(main())
