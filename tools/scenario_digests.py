"""Digests of what every shipped scenario records, to show that a change kept the messages.

Each ``scenarios/*.yaml`` runs for a bounded sim time (``SIM_TIME_S``, past homing into the
steer) with its own seed, services in-process, Foxglove channels on; every recorded message
(topic, log time, payload) goes into the digest of its channel. Payloads are decoded (JSON, or
protobuf for the Foxglove channels) and every float is rounded to ``DIGITS`` significant digits
(magnitudes under ``ZERO`` count as 0), so that an ulp of difference between CPUs (numpy's
OpenBLAS and torch pick kernels by CPU) does not change a digest. A channel's messages are
digested per window of ``WINDOW_S`` of log time, so a mismatch names the first window that
differs. Wall-clock fields (``realtime/<component>``'s step times and lateness) are left out.

    python tools/scenario_digests.py           # recompute and compare; exit 1 on a difference
    python tools/scenario_digests.py --write   # regenerate tests/data/scenario_digests.json
    python tools/scenario_digests.py --only gelatin-6dof-smc --show tracker/measured_tip2em --at 2

A change that alters scenario behaviour on purpose regenerates the file (``--write``) in the
same commit and says why in the commit message. ``--show`` prints the rounded messages of one
channel around a time: run it on the commit before and after a change to see the values.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from twin.recording.protobuf import Schema as ProtobufSchema
from twin.runner.run import Runner, RunOptions
from twin.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[1]
DIGESTS = ROOT / "tests" / "data" / "scenario_digests.json"

SIM_TIME_S = {
    "default": 3.0,
    "gelatin-3dof-fd": 4.0,
    "gelatin-3dof-quatnet3d": 4.0,
    "gelatin-5dof-axangnet": 4.0,
    "gelatin-dataset": 4.0,
}
"""Sim time each scenario runs for, s: homing ends at 0.86 s, then the steer starts (after a
1.24 s warm-up in the scenarios of the learned estimators); ``phases`` in the file shows it."""

DIGITS = {"default": 9, "gelatin-3dof-quatnet3d": 5, "gelatin-5dof-axangnet": 5}
"""Significant digits kept of every float. The torch scenarios keep fewer: a network's output
can differ in its last bits between CPUs (kernels chosen by instruction set)."""

SCHEDULE_ONLY = {"gelatin-6dof-smc-hil": ("events",)}
"""Scenarios whose values depend on the wall clock, digested by topic and log time alone (what
is recorded when), without the channels named. ``gelatin-6dof-smc-hil``'s tracker is an
emulated Aurora in its own process with its own 40 Hz frame loop on the wall clock, started with
the run: which noise sample a step receives, and whether the adapter raises a late-frame event,
depends on timing, as with the real device."""

ZERO = 1e-9
WINDOW_S = 1.0
WALL_FIELDS = {"realtime/": ("step_wall_us", "lateness_us", "missed")}
"""Per topic prefix, fields that measure the wall clock, not the simulation."""


def setting(table: dict[str, Any], name: str) -> Any:
    return table.get(name, table["default"])


def round_floats(value: Any, digits: int) -> Any:
    """``value`` with every float rounded to ``digits`` significant digits (tiny ones to 0)."""
    if isinstance(value, float):
        if not math.isfinite(value):
            return repr(value)
        if abs(value) < ZERO:
            return 0.0
        return float(f"{value:.{digits}g}")
    if isinstance(value, dict):
        return {k: round_floats(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [round_floats(v, digits) for v in value]
    return value


def _drop_wall_fields(topic: str, value: Any) -> Any:
    for prefix, fields in WALL_FIELDS.items():
        if topic.startswith(prefix) and isinstance(value, dict):
            return {k: v for k, v in value.items() if k not in fields}
    return value


def canonical_messages(
    path: Path, digits: int, schedule_only: Iterable[str] | None = None
) -> Iterator[tuple[str, int, str]]:
    """``(topic, log_time_ns, canonical payload text)`` for each message, in file order.

    With ``schedule_only`` (topics to leave out) the payload text is empty."""
    schemas: dict[int, ProtobufSchema] = {}
    with path.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            if schedule_only is not None:
                if channel.topic not in schedule_only:
                    yield channel.topic, message.log_time, ""
                continue
            if channel.message_encoding == "json":
                value = json.loads(message.data)
            elif channel.message_encoding == "protobuf":
                if schema.id not in schemas:
                    schemas[schema.id] = ProtobufSchema(schema.data)
                value = schemas[schema.id].decode(schema.name, message.data)
            else:
                value = message.data.hex()
            value = round_floats(_drop_wall_fields(channel.topic, value), digits)
            text = json.dumps(value, sort_keys=True, separators=(",", ":"))
            yield channel.topic, message.log_time, text


def digest_messages(messages: Iterable[tuple[str, int, str]]) -> dict[str, dict[str, str]]:
    """``{topic: {window start "SSS.mmm" s: "count:sha256 prefix"}}`` over the messages."""
    hashes: dict[str, dict[int, Any]] = {}
    counts: dict[str, dict[int, int]] = {}
    window_ns = int(WINDOW_S * 1e9)
    for topic, log_time_ns, text in messages:
        window = log_time_ns // window_ns
        h = hashes.setdefault(topic, {}).get(window)
        if h is None:
            h = hashes[topic][window] = hashlib.sha256()
            counts.setdefault(topic, {})[window] = 0
        h.update(f"{log_time_ns} {text}\n".encode())
        counts[topic][window] += 1
    return {
        topic: {
            f"{window * WINDOW_S:07.3f}": f"{counts[topic][window]}:{h.hexdigest()[:16]}"
            for window, h in sorted(windows.items())
        }
        for topic, windows in sorted(hashes.items())
    }


def phases(path: Path) -> list[str]:
    """``"<start s> <phase>"`` for each phase the run entered: the steer must be among them."""
    with path.open("rb") as stream:
        return [
            f"{message.log_time / 1e9:.3f} {json.loads(message.data).get('phase')}"
            for _, _, message in make_reader(stream).iter_messages(topics=["runner/phase"])
        ]


def record_scenario(path: Path, out_dir: Path) -> Path:
    """Run one scenario for its bounded sim time; the recording's path."""
    name = path.stem
    scenario = load_scenario(path)
    scenario = dataclasses.replace(
        scenario, duration_ns=int(round(setting(SIM_TIME_S, name) * 1e9))
    )
    result = Runner(scenario, RunOptions(out_dir=out_dir)).run()
    assert result.mcap is not None
    return Path(result.mcap)


def scenario_paths(only: Iterable[str] | None = None) -> list[Path]:
    paths = sorted((ROOT / "scenarios").glob("*.yaml"))
    if only:
        wanted = set(only)
        unknown = wanted - {p.stem for p in paths}
        if unknown:
            raise SystemExit(f"no scenario {', '.join(sorted(unknown))} in scenarios/")
        paths = [p for p in paths if p.stem in wanted]
    return paths


def deterministic_torch() -> None:
    """Seed torch, ask for its deterministic kernels and one thread (a reduction's order can
    depend on the thread count); the learned estimators run in this process."""
    import torch

    torch.manual_seed(0)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(1)


def compute(paths: Iterable[Path], out_dir: Path) -> dict[str, Any]:
    """The digests of each scenario, keyed by scenario file stem."""
    deterministic_torch()
    found: dict[str, Any] = {}
    for path in paths:
        mcap = record_scenario(path, out_dir)
        name = path.stem
        found[name] = {
            "sim_time_s": setting(SIM_TIME_S, name),
            "digits": setting(DIGITS, name),
            "phases": phases(mcap),
            "schedule_only": name in SCHEDULE_ONLY,
            "channels": digest_messages(
                canonical_messages(mcap, setting(DIGITS, name), SCHEDULE_ONLY.get(name))
            ),
        }
    return found


def differences(expected: dict[str, Any], found: dict[str, Any]) -> list[str]:
    """One line per scenario that differs: its first differing channel and window."""
    lines = []
    for name in sorted(set(expected) | set(found)):
        if name not in found:
            lines.append(f"{name}: in the digest file but not recomputed (scenario removed?)")
            continue
        if name not in expected:
            lines.append(f"{name}: not in the digest file (new scenario? regenerate with --write)")
            continue
        want, got = expected[name], found[name]
        settings = ("sim_time_s", "digits", "schedule_only")
        if [want.get(k) for k in settings] != [got.get(k) for k in settings]:
            lines.append(f"{name}: digested with other settings; regenerate with --write")
            continue
        want_ch, got_ch = want["channels"], got["channels"]
        if set(want_ch) != set(got_ch):
            gone = sorted(set(want_ch) - set(got_ch))
            new = sorted(set(got_ch) - set(want_ch))
            lines.append(f"{name}: channels differ: missing {gone or 'none'}, new {new or 'none'}")
            continue
        first = None
        for topic in want_ch:
            for window in sorted(set(want_ch[topic]) | set(got_ch[topic]), key=float):
                a, b = want_ch[topic].get(window), got_ch[topic].get(window)
                if a != b:
                    if first is None or float(window) < first[1]:
                        first = (topic, float(window), a, b)
                    break
        if first is not None:
            topic, start, a, b = first
            lines.append(
                f"{name}: channel {topic!r} first differs in [{start:.3f} s, "
                f"{start + WINDOW_S:.3f} s) (messages:digest expected {a}, got {b}); "
                f"its values: python tools/scenario_digests.py --only {name} --show {topic} "
                f"--at {start:.3f}"
            )
        elif want.get("phases") != got.get("phases"):
            lines.append(f"{name}: phases differ: expected {want['phases']}, got {got['phases']}")
    return lines


def show(path: Path, topic: str, at_s: float, out_dir: Path, count: int = 6) -> list[str]:
    """The rounded messages of ``topic`` from the window holding ``at_s`` on."""
    deterministic_torch()
    mcap = record_scenario(path, out_dir)
    window_ns = int(WINDOW_S * 1e9)
    start = int(at_s * 1e9) // window_ns * window_ns
    lines = []
    for t, text in (
        (t, text)
        for top, t, text in canonical_messages(mcap, setting(DIGITS, path.stem))
        if top == topic and t >= start
    ):
        lines.append(f"{t / 1e9:.6f} s  {text}")
        if len(lines) >= count:
            break
    return lines or [f"no message on {topic!r} at or after {start / 1e9:.3f} s"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"rewrite {DIGESTS.relative_to(ROOT)}")
    parser.add_argument("--only", nargs="+", metavar="SCENARIO", help="scenario file stems")
    parser.add_argument("--show", metavar="TOPIC", help="print the rounded messages of a channel")
    parser.add_argument("--at", type=float, default=0.0, metavar="SECONDS", help="with --show")
    args = parser.parse_args(argv)
    paths = scenario_paths(args.only)
    with tempfile.TemporaryDirectory() as tmp:
        if args.show:
            if len(paths) != 1:
                raise SystemExit("--show needs --only with one scenario")
            print("\n".join(show(paths[0], args.show, args.at, Path(tmp))))
            return 0
        found = compute(paths, Path(tmp))
    if args.write:
        if args.only and DIGESTS.exists():
            found = {**json.loads(DIGESTS.read_text()), **found}
        DIGESTS.parent.mkdir(parents=True, exist_ok=True)
        DIGESTS.write_text(json.dumps(found, indent=1, sort_keys=True) + "\n")
        print(f"wrote {DIGESTS.relative_to(ROOT)} ({len(found)} scenarios)")
        return 0
    expected = json.loads(DIGESTS.read_text())
    if args.only:
        expected = {k: v for k, v in expected.items() if k in found}
    lines = differences(expected, found)
    print("\n".join(lines) if lines else f"{len(found)} scenarios: digests equal")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
