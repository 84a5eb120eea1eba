"""Replay speed of `twin replay` as fast as possible (rate 0): sim s replayed per wall s.

Records one gelatin-5dof-ekf run (or takes --recording), then replays every channel onto the
zenoh bus, N times each: with nobody listening, and with a subscriber to everything in another
process (a zenoh client of the replay's endpoint) that must receive every message. Prints the
median and the best real-time factor of each, by wall time and by the replaying process's CPU
time (robust to a machine shared with other jobs; the subscriber's own CPU is not counted).
"""

from __future__ import annotations

import argparse
import select
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from twin.recording.reader import open_recording
from twin.replay.bus_replay import BusPublisher, ReplayOptions, replay

ROOT = Path(__file__).resolve().parents[1]

LISTENER = r"""
import sys, queue, zenoh, json
endpoint, prefix = sys.argv[1], sys.argv[2]
config = zenoh.Config()
config.insert_json5("mode", '"client"')
config.insert_json5("connect/endpoints", json.dumps([endpoint]))
config.insert_json5("scouting/multicast/enabled", "false")
count = 0
done = queue.SimpleQueue()
def on_sample(sample):
    global count
    key = str(sample.key_expr)
    if key.endswith("/bench_probe"):
        print("ready", flush=True)
    elif key.endswith("/bench_done"):
        done.put(count)
    elif not key.endswith("/@clock"):
        count += 1
with zenoh.open(config) as session:
    session.declare_subscriber(prefix + "/**", on_sample)
    print("subscribed", flush=True)
    for line in sys.stdin:
        print(done.get(), flush=True)
"""


def _record(out: Path) -> Path:
    from twin.runner.run import RunOptions, run_scenario

    result = run_scenario(ROOT / "scenarios" / "gelatin-5dof-ekf.yaml", RunOptions(out_dir=out))
    assert result.mcap is not None
    return Path(result.mcap)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--recording", type=Path, help="an existing recording (default: record)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        path = args.recording or _record(Path(tmp))
        recording = open_recording(path)
        span = recording.duration_ns / 1e9
        print(
            f"recording  {path.name}: {recording.message_count} messages on "
            f"{len(recording.channels)} channels over {span:.3f} s sim"
        )
        options = ReplayOptions(rate=0)
        with BusPublisher(recording, "bench") as bus:
            alone, alone_cpu = [], []
            for _ in range(args.repeats):
                stats = replay(recording, bus, options)
                alone.append(stats.real_time_factor)
                alone_cpu.append(span / stats.cpu_s)
            listener = subprocess.Popen(
                [sys.executable, "-c", LISTENER, bus.endpoint, "twin/bench"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            assert listener.stdout is not None and listener.stdin is not None
            listener.stdout.readline()
            probe = bus.channel("bench_probe")
            while True:  # until the subscription has reached the replay's session
                probe(b"{}")
                time.sleep(0.02)
                if select.select([listener.stdout], [], [], 0.0)[0]:
                    listener.stdout.readline()
                    break
            listened, listened_cpu = [], []
            done = bus.channel("bench_done")
            before = 0
            for _ in range(args.repeats):
                start = time.perf_counter()
                stats = replay(recording, bus, options)
                done(b"{}")
                listener.stdin.write("count\n")
                listener.stdin.flush()
                received = int(listener.stdout.readline())  # after the last message arrived
                listened.append(span / (time.perf_counter() - start))
                listened_cpu.append(span / stats.cpu_s)
                if received - before != stats.messages:
                    raise SystemExit(
                        f"lost messages: sent {stats.messages}, got {received - before}"
                    )
                before = received
            listener.stdin.close()
            listener.wait(timeout=10)
    for name, values in (
        ("no subscriber, wall", alone),
        ("no subscriber, CPU", alone_cpu),
        ("one subscriber process, all delivered, wall", listened),
        ("one subscriber process, all delivered, CPU", listened_cpu),
    ):
        print(
            f"replay {name:<46} median {statistics.median(values):7.1f}x real time, "
            f"best {max(values):7.1f}x ({args.repeats} runs, {stats.messages} messages each)"
        )


if __name__ == "__main__":
    main()
