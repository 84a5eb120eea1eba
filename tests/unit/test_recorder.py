"""Recorder and recording: write-then-read round trips on real MCAP files, crash recovery, info."""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import mcap.writer
import numpy as np
import pytest
from mcap.records import Message
from mcap.stream_reader import StreamReader

from twin.cli import info
from twin.core.component import PortSpec
from twin.core.messages import EVENT_SCHEMA, PHASE_SCHEMA, encode_json, port_schema, value_encoder
from twin.recording.reader import (
    RESULT_METADATA,
    RUN_METADATA,
    RecordingError,
    _scanned_messages,
    open_recording,
)
from twin.recording.recorder import Recorder, package_versions, result_metadata, run_metadata

TIP = PortSpec("tip2em", ("x_mm", "y_mm", "z_mm"), "Position")
SHA = "ab" * 32


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _run_meta() -> dict[str, str]:
    return run_metadata(
        scenario_name="gelatin-6dof-smc",
        scenario_text="name: gelatin-6dof-smc\nseed: 7\n",
        seed=7,
        run_id="run-0001",
        fmu_sha256={"needle": SHA},
    )


def _write_sample(
    path: Path, clock: FakeClock | None = None, fast: bool = True
) -> list[tuple[str, int, bytes]]:
    """Three channels, interleaved, log times not sorted, a flush every 4 writes (several
    chunks); returns what was written."""
    clock = clock or FakeClock()
    written: list[tuple[str, int, bytes]] = []
    with Recorder(path, metadata=_run_meta(), flush_interval_s=1.0, clock=clock, fast=fast) as rec:
        tip = rec.add_channel("needle/tip2em", "twin.Position", port_schema(TIP))
        event = rec.add_channel("master/events", "twin.Event", EVENT_SCHEMA)
        phase = rec.add_channel("master/phase", "twin.Phase", PHASE_SCHEMA)
        for n in range(30):
            t_ns = n * 4_000_000
            payload = encode_json({"stamp_ns": t_ns, "x_mm": n * 0.1, "y_mm": 1e-300, "z_mm": -n})
            rec.write(tip, t_ns, payload)
            written.append(("needle/tip2em", t_ns, payload))
            if n % 10 == 0:
                late = t_ns - 1_000_000 if n else 0
                data = encode_json({"stamp_ns": late, "source": "x", "name": "e", "data": {}})
                rec.write(event, late, data)
                written.append(("master/events", late, data))
            if n % 4 == 3:
                clock.now += 1.0
        data = encode_json({"stamp_ns": 120_000_000, "phase": "done", "reason": "max insertion"})
        rec.write(phase, 120_000_000, data)
        written.append(("master/phase", 120_000_000, data))
        rec.add_metadata(RESULT_METADATA, result_metadata("completed", "max insertion", e=0.43))
    return written


def test_round_trip_preserves_topics_times_payloads_and_order(tmp_path):
    path = tmp_path / "deep" / "er" / "run.mcap"
    written = _write_sample(path)

    rec = open_recording(path)

    assert rec.complete and not rec.recovered and rec.recovery_note == ""
    assert [tuple(m) for m in rec.messages()] == written
    assert rec.message_count == len(written) == 34
    assert (rec.start_time_ns, rec.end_time_ns, rec.duration_ns) == (0, 120_000_000, 120_000_000)
    assert [(c.topic, c.schema_name, c.message_count) for c in rec.channels] == [
        ("needle/tip2em", "twin.Position", 30),
        ("master/events", "twin.Event", 3),
        ("master/phase", "twin.Phase", 1),
    ]
    assert {(c.schema_encoding, c.message_encoding) for c in rec.channels} == {
        ("jsonschema", "json")
    }
    only = [tuple(m) for m in rec.messages(["master/phase", "master/events"])]
    assert only == [m for m in written if m[0] != "needle/tip2em"]
    first = next(rec.decoded_messages(["needle/tip2em"]))
    assert first == ("needle/tip2em", 0, {"stamp_ns": 0, "x_mm": 0.0, "y_mm": 1e-300, "z_mm": 0})


def test_fast_append_writes_the_bytes_of_add_message(tmp_path):
    _write_sample(tmp_path / "fast.mcap", fast=True)
    _write_sample(tmp_path / "plain.mcap", fast=False)
    assert (tmp_path / "fast.mcap").read_bytes() == (tmp_path / "plain.mcap").read_bytes()
    # Past the writer's chunk size (chunks closed by size, not by flushes), times out of order.
    files = {}
    for fast in (True, False):
        path = tmp_path / f"big-{fast}.mcap"
        with Recorder(path, flush_interval_s=1e9, fast=fast) as rec:
            assert (rec._appender is not None) is fast
            tip = rec.add_channel("needle/tip2em", "twin.Position", port_schema(TIP))
            event = rec.add_channel("events", "twin.Event", EVENT_SCHEMA)
            for n in range(30_000):
                t_ns = (n ^ 5) * 4_000_000
                rec.write(tip if n % 7 else event, t_ns, encode_json({"stamp_ns": t_ns, "n": n}))
        files[fast] = path.read_bytes()
    assert files[True] == files[False]
    assert len(files[True]) > 100_000
    assert open_recording(tmp_path / "big-True.mcap").message_count == 30_000


def _write_ports(path: Path, mode: str) -> None:
    """Port values through ``port_writer`` (or ``write``, or mcap's ``add_message``), channels
    added mid-chunk, events between them, past the chunk size, with interval flushes."""
    encode = value_encoder(TIP)
    clock = FakeClock()
    fast = mode != "plain"
    with Recorder(path, flush_interval_s=1.0, clock=clock, fast=fast) as rec:
        channels = [rec.add_channel("needle/tip2em", "twin.Position", port_schema(TIP))]
        writers = [rec.port_writer(channels[0], encode)]
        event = rec.add_channel("events", "twin.Event", EVENT_SCHEMA)
        for n in range(40_000):
            t_ns = (n ^ 3) * 4_000_000
            if n % 9_000 == 0:  # a new channel in the chunk in progress
                channels.append(rec.add_channel(f"c{n}/tip2em", "twin.Position", port_schema(TIP)))
                writers.append(rec.port_writer(channels[-1], encode))
            k = n % len(channels)
            value = np.array([n * 0.1, 1e-300, -n])
            if mode == "ports":
                writers[k](t_ns, value)
            else:
                rec.write(channels[k], t_ns, encode(t_ns, value))
            if n % 13 == 0:
                rec.write(event, t_ns, encode_json({"stamp_ns": t_ns, "n": n}))
            if n % 5_000 == 4_999:
                clock.now += 1.0


def test_port_writers_write_the_bytes_of_add_message(tmp_path):
    files = {}
    for mode in ("ports", "write", "plain"):
        _write_ports(tmp_path / f"{mode}.mcap", mode)
        files[mode] = (tmp_path / f"{mode}.mcap").read_bytes()
    assert files["ports"] == files["write"] == files["plain"]
    assert open_recording(tmp_path / "ports.mcap").message_count == 40_000 + 3_077


def test_messages_read_from_the_chunks_are_the_stream_readers(tmp_path):
    path = tmp_path / "ports.mcap"
    _write_ports(path, "ports")
    rec = open_recording(path)
    topic_of = {c.channel_id: c.topic for c in rec.channels}
    for topics in (None, ["events"], ["needle/tip2em", "c9000/tip2em"], ["c36000/tip2em"]):
        wanted = None if topics is None else {rec.channel(t).channel_id for t in topics}
        fast = list(rec.messages(topics))
        scanned = list(_scanned_messages(path, wanted, topic_of, tolerate_truncation=False))
        assert fast == scanned and fast
    # a chunk without the wanted channel is skipped, one with it read
    assert len(list(rec.messages(["c36000/tip2em"]))) == rec.channel("c36000/tip2em").message_count


def test_a_finished_file_damaged_in_its_data_says_so(tmp_path):
    path = tmp_path / "ports.mcap"
    _write_ports(path, "ports")
    data = bytearray(path.read_bytes())
    data[5000:5016] = b"\xff" * 16  # inside the first chunk's compressed records
    path.write_bytes(bytes(data))
    rec = open_recording(path)
    assert rec.complete
    with pytest.raises(RecordingError, match="damaged record before byte .* has a summary"):
        list(rec.messages())


def test_a_damaged_chunk_compression_name_is_one_line_not_a_traceback(tmp_path):
    path = tmp_path / "ports.mcap"
    _write_ports(path, "ports")
    data = bytearray(path.read_bytes())
    at = min(i for i in (data.find(b"zstd"), data.find(b"lz4")) if i >= 0)  # the first chunk's
    data[at : at + 2] = b"\xff\xfe"  # not UTF-8
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="damaged record before byte"):
        list(open_recording(path).messages())


def test_a_payload_that_is_not_bytes_is_refused_when_written(tmp_path):
    rec = Recorder(tmp_path / "run.mcap")
    channel = rec.add_channel("needle/tip2em", "twin.Position", port_schema(TIP))
    with pytest.raises(RecordingError, match="expected the message payload as bytes, got str"):
        rec.write(channel, 0, "not bytes")
    rec.write(channel, 0, value_encoder(TIP)(0, np.zeros(3)))
    rec.close()
    assert open_recording(tmp_path / "run.mcap").complete


def test_port_writer_refuses_unknown_channels_and_writes_after_close(tmp_path):
    rec = Recorder(tmp_path / "run.mcap")
    tip = rec.add_channel("needle/tip2em", "twin.Position", port_schema(TIP))
    writer = rec.port_writer(tip, value_encoder(TIP))
    with pytest.raises(RecordingError, match="expected a channel id from add_channel"):
        rec.port_writer(tip + 7, value_encoder(TIP))
    with pytest.raises(RecordingError, match="expected log_time_ns >= 0, got -1"):
        writer(-1, np.zeros(3))
    rec.close()
    with pytest.raises(RecordingError, match="the recorder is closed"):
        writer(0, np.zeros(3))


def test_messages_carry_publish_time_and_increasing_sequence(tmp_path):
    path = tmp_path / "run.mcap"
    _write_sample(path)
    with path.open("rb") as f:
        messages = [r for r in StreamReader(f).records if isinstance(r, Message)]
    assert [m.sequence for m in messages] == list(range(len(messages)))
    assert all(m.publish_time == m.log_time for m in messages)


def test_flush_interval_closes_chunks(tmp_path):
    path = tmp_path / "run.mcap"
    _write_sample(path)
    with path.open("rb") as f:
        chunks = [
            r for r in StreamReader(f, emit_chunks=True).records if type(r).__name__ == "Chunk"
        ]
    assert len(chunks) == 8  # 7 interval flushes during 30 writes, then the rest at close
    assert {c.compression for c in chunks} == {"zstd"}


def test_metadata_round_trip(tmp_path):
    path = tmp_path / "run.mcap"
    _write_sample(path)

    meta = open_recording(path).metadata

    assert meta[RUN_METADATA] == _run_meta()
    assert meta[RUN_METADATA]["scenario_text"] == "name: gelatin-6dof-smc\nseed: 7\n"
    assert meta[RUN_METADATA]["version.mcap"] == "1.6.0"
    assert meta[RUN_METADATA]["fmu_sha256.needle"] == SHA
    assert meta[RESULT_METADATA] == {"status": "completed", "reason": "max insertion", "e": "0.43"}


def test_package_versions_names_missing_packages():
    versions = package_versions(("mcap", "no-such-package-xyz"))
    assert versions["mcap"] == "1.6.0"
    assert versions["no-such-package-xyz"] == "not installed"
    assert versions["python"].startswith("3.")


def test_same_topic_and_schema_gives_same_channel(tmp_path):
    with Recorder(tmp_path / "r.mcap") as rec:
        a = rec.add_channel("needle/tip2em", "twin.Position", port_schema(TIP))
        b = rec.add_channel("needle/tip2em", "twin.Position", port_schema(TIP))
        c = rec.add_channel("tracker/tip2em", "twin.Position", port_schema(TIP))
    assert a == b != c
    assert [ch.topic for ch in open_recording(tmp_path / "r.mcap").channels] == [
        "needle/tip2em",
        "tracker/tip2em",
    ]


def test_same_topic_with_other_schema_is_an_error(tmp_path):
    other = PortSpec("tip2em", ("x_mm", "y_mm"), "Position")
    with Recorder(tmp_path / "r.mcap") as rec:
        rec.add_channel("needle/tip2em", "twin.Position", port_schema(TIP))
        with pytest.raises(RecordingError) as err:
            rec.add_channel("needle/tip2em", "twin.Position", port_schema(other))
    assert str(err.value) == (
        f"{tmp_path / 'r.mcap'}: topic 'needle/tip2em' is already recorded with schema "
        "'twin.Position' (jsonschema, json); expected the same schema again, got "
        "'twin.Position' (jsonschema, json) with different content"
    )


def test_misuse_errors(tmp_path):
    path = tmp_path / "r.mcap"
    rec = Recorder(path)
    channel = rec.add_channel("a/b", "twin.Event", EVENT_SCHEMA)
    with pytest.raises(RecordingError, match=r"expected a channel id from add_channel \(\[1\]\)"):
        rec.write(99, 0, b"{}")
    with pytest.raises(RecordingError, match="expected log_time_ns >= 0, got -1"):
        rec.write(channel, -1, b"{}")
    with pytest.raises(RecordingError, match=r"expected str keys and values, got 'seed': int"):
        rec.add_metadata(RUN_METADATA, {"seed": 7})  # type: ignore[dict-item]
    rec.close()
    with pytest.raises(RecordingError, match="the recorder is closed"):
        rec.write(channel, 0, b"{}")
    with pytest.raises(RecordingError, match="the recorder is closed"):
        rec.add_channel("c/d", "twin.Event", EVENT_SCHEMA)
    with pytest.raises(RecordingError, match=r"flush_interval_s: expected >= 0, got -1"):
        Recorder(tmp_path / "s.mcap", flush_interval_s=-1)


def test_close_finishes_once_and_is_idempotent(tmp_path, monkeypatch):
    calls = []
    finish = mcap.writer.Writer.finish

    def counting_finish(self):
        calls.append(self)
        finish(self)

    monkeypatch.setattr(mcap.writer.Writer, "finish", counting_finish)
    path = tmp_path / "r.mcap"
    with Recorder(path) as rec:
        rec.write(rec.add_channel("a/b", "twin.Event", EVENT_SCHEMA), 5, b"{}")
    size = path.stat().st_size
    rec.close()
    rec.close()
    assert len(calls) == 1
    assert rec.closed
    assert path.stat().st_size == size
    assert open_recording(path).complete


def test_context_manager_finishes_on_exception(tmp_path):
    path = tmp_path / "r.mcap"
    with pytest.raises(RuntimeError, match="boom"), Recorder(path) as rec:
        rec.write(rec.add_channel("a/b", "twin.Event", EVENT_SCHEMA), 5, b"{}")
        raise RuntimeError("boom")
    rec = open_recording(path)
    assert rec.complete
    assert list(rec.messages()) == [("a/b", 5, b"{}")]


def test_empty_recording(tmp_path):
    path = tmp_path / "r.mcap"
    Recorder(path).close()
    rec = open_recording(path)
    assert rec.complete
    assert (rec.message_count, rec.start_time_ns, rec.end_time_ns, rec.duration_ns) == (
        0,
        None,
        None,
        0,
    )
    assert list(rec.messages()) == []
    assert "no messages" in info.render_text(info.describe(rec))


_CHILD = textwrap.dedent(
    """
    import sys
    from twin.core.messages import EVENT_SCHEMA, encode_json
    from twin.recording.recorder import Recorder, run_metadata

    class Clock:
        now = 0.0
        def __call__(self):
            return self.now

    clock = Clock()
    rec = Recorder(sys.argv[1], metadata=run_metadata(scenario_name="s", scenario_text="",
                   seed=3, run_id="r"), flush_interval_s=1.0, clock=clock)
    channel = rec.add_channel("master/events", "twin.Event", EVENT_SCHEMA)
    for n in range(int(sys.argv[2]) + int(sys.argv[3])):
        if n == int(sys.argv[2]) - 1:
            clock.now = 1.0  # this write is the last one that finds the interval passed
        rec.write(channel, n * 1000, encode_json({"n": n}))
    print("READY", flush=True)
    sys.stdin.read()
    """
)


def _killed_writer(path: Path, flushed: int, unflushed: int) -> None:
    """Run a writer in a subprocess, SIGKILL it once it has written, never letting it finish."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), str(flushed), str(unflushed)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        assert ready, "writer subprocess did not get ready in 60 s"
        assert proc.stdout.readline() == b"READY\n", proc.stderr.read().decode()
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            pipe.close()


def test_sigkilled_writer_loses_only_what_was_not_flushed(tmp_path):
    path = tmp_path / "killed.mcap"
    _killed_writer(path, flushed=500, unflushed=37)

    rec = open_recording(path)

    assert rec.recovered and not rec.complete
    assert rec.recovery_note.startswith("truncated record at byte ")
    assert [m.payload for m in rec.messages()] == [encode_json({"n": n}) for n in range(500)]
    assert [m.log_time_ns for m in rec.messages()] == [n * 1000 for n in range(500)]
    assert [(c.topic, c.message_count) for c in rec.channels] == [("master/events", 500)]
    assert (rec.start_time_ns, rec.end_time_ns) == (0, 499_000)
    assert rec.metadata[RUN_METADATA]["seed"] == "3"


def test_every_truncation_of_a_flushed_file_recovers_a_prefix(tmp_path):
    path = tmp_path / "full.mcap"
    with Recorder(path, flush_interval_s=0) as rec:
        channel = rec.add_channel("a/b", "twin.Event", EVENT_SCHEMA)
        for n in range(20):
            rec.write(channel, n, encode_json({"n": n}))
    data = path.read_bytes()
    full = [tuple(m) for m in open_recording(path).messages()]
    cut = tmp_path / "cut.mcap"
    seen_counts = set()
    for length in range(8, len(data), 5):
        cut.write_bytes(data[:length])
        rec = open_recording(cut)
        got = [tuple(m) for m in rec.messages()]
        assert rec.recovered
        assert got == full[: len(got)]
        assert rec.message_count == len(got)
        seen_counts.add(len(got))
    assert seen_counts == set(range(21))


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("hello, this is not MCAP")
    with pytest.raises(RecordingError) as err:
        open_recording(path)
    assert str(err.value) == (
        f"{path} is not an MCAP recording: expected it to start with the MCAP magic "
        "b'\\x89MCAP0\\r\\n', got b'hello, t'"
    )
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match="not an MCAP recording.*got b''"):
        open_recording(empty)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(RecordingError, match=r"recording .*nope\.mcap does not exist"):
        open_recording(tmp_path / "nope.mcap")
    with pytest.raises(RecordingError, match="expected an MCAP file, got a directory"):
        open_recording(tmp_path)


def test_unknown_topic(tmp_path):
    path = tmp_path / "run.mcap"
    _write_sample(path)
    with pytest.raises(RecordingError, match=r"has no channel 'x/y' \(channels: needle/tip2em"):
        list(open_recording(path).messages(["x/y"]))


def test_info_on_complete_recording(tmp_path):
    path = tmp_path / "run.mcap"
    _write_sample(path)

    d = info.describe(open_recording(path))

    assert (d["complete"], d["recovered"], d["message_count"]) == (True, False, 34)
    assert d["duration_s"] == pytest.approx(0.12)
    assert d["run"]["scenario_name"] == "gelatin-6dof-smc"
    assert (d["run"]["seed"], d["run"]["run_id"]) == ("7", "run-0001")
    assert d["run"]["versions"]["mcap"] == "1.6.0"
    assert d["run"]["fmu_sha256"] == {"needle": SHA}
    assert d["result"] == {"status": "completed", "reason": "max insertion", "e": "0.43"}
    assert d["channels"][0] == {
        "topic": "needle/tip2em",
        "schema": "twin.Position",
        "message_encoding": "json",
        "message_count": 30,
        "rate_hz": pytest.approx(250.0),
    }
    text = info.render_text(d)
    assert "complete" in text and "recovered" not in text
    assert "gelatin-6dof-smc" in text and "run-0001" in text
    assert f"needle {SHA[:12]}" in text and SHA not in text
    assert "completed: max insertion" in text
    assert "needle/tip2em" in text and "250.0" in text
    assert "0.120 s sim" in text


def test_info_on_recovered_recording(tmp_path):
    path = tmp_path / "killed.mcap"
    _killed_writer(path, flushed=10, unflushed=3)

    d = info.describe(open_recording(path))

    assert (d["complete"], d["recovered"], d["message_count"]) == (False, True, 10)
    assert d["result"] is None
    text = info.render_text(d)
    assert "recovered, not finished (truncated record at byte" in text
    assert "master/events" in text


def test_info_cli_json_and_text(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    _write_sample(path)
    parser = argparse.ArgumentParser()
    info.register(parser.add_subparsers())

    args = parser.parse_args(["info", str(path), "--json"])
    assert args.func(args) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["file"] == str(path)
    assert [c["topic"] for c in printed["channels"]] == [
        "needle/tip2em",
        "master/events",
        "master/phase",
    ]

    args = parser.parse_args(["info", str(path)])
    assert args.func(args) == 0
    assert "needle/tip2em" in capsys.readouterr().out
