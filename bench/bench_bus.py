"""The lock-step bus: tick round trips and lock-step ticks/s, each beside its floor in one run.

- round trip: the master publishes an input stamped t, ticks a :class:`Relay` service and waits
  for its reply (``twin.bus.lockstep.BusMaster`` +
  ``twin.bus.service_host.ServiceHost``, real zenoh on the run's
  private bus), with the service on a thread of this process and in its own process; baselines: a
  ``queue.SimpleQueue`` ping-pong between two threads and a ``multiprocessing`` pipe ping-pong
  between two processes (the Python/OS floor for the same hop);
- lock-step: a scenario with a local 1 kHz counter feeding 4 :class:`Relay` services, run by
  ``twin.runner.run`` with the services as processes, as threads (the bus) and called directly;
  ticks/s is instants per wall second of the master's loop (startup excluded);
- ``--against REV``: the lock-step figure side by side with the twin of git revision ``REV``
  (``git archive`` into a temporary folder), each run in a fresh process, the two trees
  alternating ``--repeat`` times, so that both see the same machine load; prints each pair and
  the ratios. ``BASELINE_REV`` is the bus before issue 15/17's redesign (main at 9a8d7fc).

    python bench/bench_bus.py --round-trips 2000 --ticks 3000
    python bench/bench_bus.py --against 9a8d7fc --ticks 3000 --repeat 5
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import queue
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

BENCH = Path(__file__).resolve().parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))  # service processes import lockstep_bench:Relay

from lockstep_bench import (  # noqa: E402
    VALUE,
    Relay,
    lockstep_figures,
    lockstep_scenario,
)

from twin.bus.lockstep import BusMaster, new_run_id, source_key  # noqa: E402
from twin.bus.service_host import ServiceSpec, spawn_service_process, start_service_thread  # noqa: E402
from twin.core.component import PortSpec  # noqa: E402

ROOT = BENCH.parent
BASELINE_REV = "9a8d7fc"
"""main before the bus redesign of issues 15 and 17 (per-port messages, barrier in the service)."""


def percentiles_us(samples: list[float]) -> tuple[float, float]:
    array = np.asarray(samples) * 1e6
    return float(np.percentile(array, 50)), float(np.percentile(array, 99))


def tick_round_trips(n: int, process: bool) -> list[float]:
    """Seconds per publish + tick + wait of one Relay service (warm-up of 200 excluded)."""
    port = Relay.OUTPUTS[0]
    source = PortSpec("n", VALUE, "Scalar")
    run_id = new_run_id()
    with BusMaster(run_id) as bus:
        key = bus.register_service(
            "relay", Relay.describe({"class": "lockstep_bench:Relay"}), {"x": ("src", "n")}
        )
        spec = ServiceSpec(
            run_id=run_id,
            endpoint=bus.endpoint,
            name="relay",
            class_path="lockstep_bench:Relay",
            period_ns=1_000_000,
            inputs={"x": source_key(run_id, "src", "n")},
            security=bus.security.to_mapping(),
            key=key,
        )
        host: Any = spawn_service_process(spec) if process else start_service_thread(spec)
        try:
            bus.wait_alive(["relay"], timeout_s=60.0, hosts={"relay": host})
            samples = []
            for i in range(n + 200):
                t_ns = i * 1_000_000
                start = time.perf_counter()
                bus.publish("src", source, t_ns, np.array([float(i)]))
                bus.tick("relay", t_ns, "run", {"x": t_ns})
                outputs, _ = bus.wait("relay", t_ns, 5.0)
                samples.append(time.perf_counter() - start)
                assert outputs[port.name][0] == float(i)
            bus.stop("relay", 5.0)
        finally:
            if process:
                host.wait(timeout=10)
            else:
                host.join(timeout=10)
    return samples[200:]


def _pipe_echo(conn: Any) -> None:
    while True:
        message = conn.recv_bytes()
        if not message:
            return
        conn.send_bytes(message)


def pipe_round_trips(n: int) -> list[float]:
    """A multiprocessing pipe ping-pong with a spawned process (the cross-process floor)."""
    ours, theirs = multiprocessing.get_context("spawn").Pipe()
    child = multiprocessing.get_context("spawn").Process(target=_pipe_echo, args=(theirs,))
    child.start()
    payload = b'{"stamp_ns": 1000000, "value": 1.0}'
    samples = []
    for _ in range(n + 200):
        start = time.perf_counter()
        ours.send_bytes(payload)
        ours.recv_bytes()
        samples.append(time.perf_counter() - start)
    ours.send_bytes(b"")
    child.join(timeout=10)
    return samples[200:]


def thread_round_trips(n: int) -> list[float]:
    """A SimpleQueue ping-pong with another thread (the in-process floor)."""
    there: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    back: queue.SimpleQueue[bytes] = queue.SimpleQueue()

    def echo() -> None:
        while message := there.get():
            back.put(message)

    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    samples = []
    for _ in range(n + 200):
        start = time.perf_counter()
        there.put(b"x")
        back.get()
        samples.append(time.perf_counter() - start)
    there.put(b"")
    thread.join(timeout=10)
    return samples[200:]


def lockstep_ticks_per_s(scenario_path: Path, services: str) -> float:
    """Master instants per wall second (:func:`lockstep_figures`)."""
    return lockstep_figures(scenario_path, services)["ticks_per_s"]


# Runs in a fresh process with the twin of another tree first on PYTHONPATH: this file's
# measurement, that tree's twin.
_WORKER = """
import json, sys, tempfile
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import lockstep_bench
with tempfile.TemporaryDirectory() as tmp:
    path = lockstep_bench.lockstep_scenario(Path(tmp), int(sys.argv[2]))
    print(json.dumps({s: lockstep_bench.lockstep_figures(path, s) for s in sys.argv[3:]}))
"""


def export_tree(rev: str, folder: Path) -> Path:
    """The twin of git revision ``rev`` (``git archive``), unpacked into ``folder``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", rev], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def tree_lockstep(tree: Path, ticks: int, modes: list[str]) -> dict[str, dict[str, float]]:
    """:func:`lockstep_figures` per mode, with the twin in ``tree``, in a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run(
        [sys.executable, "-c", _WORKER, str(BENCH), str(ticks), *modes],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if done.returncode != 0:
        raise RuntimeError(f"lock-step run in {tree} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def side_by_side(
    rev: str, ticks: int, repeat: int, modes: list[str]
) -> dict[str, dict[str, list[dict[str, float]]]]:
    """``{"baseline": {mode: [figures per round]}, "current": {...}}``, rounds interleaved."""
    out: dict[str, dict[str, list[dict[str, float]]]] = {"baseline": {}, "current": {}}
    with tempfile.TemporaryDirectory(prefix="bench-baseline-") as tmp:
        trees = {"baseline": export_tree(rev, Path(tmp)), "current": ROOT}
        for _ in range(repeat):
            for name, tree in trees.items():
                for mode, figures in tree_lockstep(tree, ticks, modes).items():
                    out[name].setdefault(mode, []).append(figures)
    return out


def ratios(figures: dict[str, dict[str, list[dict[str, float]]]], mode: str, key: str):
    """(baseline median, current median, median of the per-round ratios current/baseline)."""
    base = [f[key] for f in figures["baseline"][mode]]
    current = [f[key] for f in figures["current"][mode]]
    per_round = [c / b for c, b in zip(current, base, strict=True)]
    return statistics.median(base), statistics.median(current), per_round


def print_side_by_side(rev: str, figures: dict[str, dict[str, list[dict[str, float]]]]) -> None:
    print(f"lock-step, this tree beside {rev}, rounds interleaved (a fresh process each)")
    for mode in figures["current"]:
        for key, unit in (("ticks_per_s", "ticks/s"), ("cpu_us_per_tick", "CPU us per tick")):
            base, current, per_round = ratios(figures, mode, key)
            rounds = ", ".join(f"{r:.2f}" for r in per_round)
            print(
                f"  services={mode:<10} {unit:<16} median {base:7.0f} -> {current:7.0f}  "
                f"ratio median {statistics.median(per_round):.2f} (rounds: {rounds})"
            )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--round-trips", type=int, default=2000)
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--against", metavar="REV", help="lock-step beside git revision REV")
    parser.add_argument("--repeat", type=int, default=5, help="rounds of --against")
    parser.add_argument("--modes", default="process,thread,inprocess", help="for --against")
    args = parser.parse_args(argv)
    if args.against:
        modes = [m for m in args.modes.split(",") if m]
        figures = side_by_side(args.against, args.ticks, args.repeat, modes)
        print_side_by_side(args.against, figures)
        return 0
    print(f"tick round trip (publish + tick + reply), {args.round_trips} after warm-up, us")
    rows = [
        ("bus, service on a thread", tick_round_trips(args.round_trips, process=False)),
        ("bus, service as a process", tick_round_trips(args.round_trips, process=True)),
        ("floor: thread queue ping-pong", thread_round_trips(args.round_trips)),
        ("floor: process pipe ping-pong", pipe_round_trips(args.round_trips)),
    ]
    for label, samples in rows:
        p50, p99 = percentiles_us(samples)
        print(f"  {label:<32} p50 {p50:8.1f}  p99 {p99:8.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        path = lockstep_scenario(Path(tmp), args.ticks)
        print(f"\nlock-step, 1 kHz source -> 4 relay services, {args.ticks} instants: ticks/s")
        for services in ("process", "thread", "inprocess"):
            print(f"  services={services:<10} {lockstep_ticks_per_s(path, services):9.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
