"""The lock-step bus: tick round trips and lock-step ticks/s, each beside its floor in one run.

- round trip: the master publishes an input stamped t, ticks a :class:`Relay` service and waits
  for its output and ack (``twin.bus.lockstep.BusMaster`` + ``twin.bus.service_host.ServiceHost``,
  real zenoh), with the service on a thread of this process and in its own process; baselines: a
  ``queue.SimpleQueue`` ping-pong between two threads and a ``multiprocessing`` pipe ping-pong
  between two processes (the Python/OS floor for the same hop);
- lock-step: a scenario with a local 1 kHz counter feeding 4 :class:`Relay` services, run by
  ``twin.runner.run`` with the services as processes, as threads (the bus) and called directly;
  ticks/s is instants per wall second of the master's loop (startup excluded).

    python bench/bench_bus.py --round-trips 2000 --ticks 3000
"""

from __future__ import annotations

import argparse
import multiprocessing
import queue
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

BENCH = Path(__file__).resolve().parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))  # service processes import bench_bus:Relay

from twin.bus.lockstep import BusMaster, new_run_id, source_key  # noqa: E402
from twin.bus.service_host import ServiceSpec, spawn_service_process, start_service_thread  # noqa: E402
from twin.core.component import Component, PortSpec  # noqa: E402
from twin.runner.run import Runner, RunOptions  # noqa: E402
from twin.scenario.load import load_scenario  # noqa: E402

VALUE = ("value",)


class Relay(Component):
    """Passes its input through. Inputs: ``x`` (value). Outputs: ``y`` (value). Any rate."""

    INPUTS = (PortSpec("x", VALUE, "Scalar"),)
    OUTPUTS = (PortSpec("y", VALUE, "Scalar"),)

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Any]:
        return {"y": inputs["x"]}


class Count(Component):
    """Counts its steps. Outputs: ``n`` (value)."""

    OUTPUTS = (PortSpec("n", VALUE, "Scalar"),)

    def initialize(self, start_ns: int) -> Mapping[str, Any]:
        self._n = 0.0
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Any]:
        self._n += 1.0
        return {"n": [self._n]}


def percentiles_us(samples: list[float]) -> tuple[float, float]:
    array = np.asarray(samples) * 1e6
    return float(np.percentile(array, 50)), float(np.percentile(array, 99))


def tick_round_trips(n: int, process: bool) -> list[float]:
    """Seconds per publish + tick + wait of one Relay service (warm-up of 200 excluded)."""
    port = Relay.OUTPUTS[0]
    source = PortSpec("n", VALUE, "Scalar")
    run_id = new_run_id()
    with BusMaster(run_id) as bus:
        bus.register_service("relay", Relay.describe({"class": "bench_bus:Relay"}))
        spec = ServiceSpec(
            run_id=run_id,
            endpoint=bus.endpoint,
            name="relay",
            class_path="bench_bus:Relay",
            period_ns=1_000_000,
            inputs={"x": source_key(run_id, "src", "n")},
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


LOCKSTEP = """\
name: bench-lockstep
duration: {duration_ms} ms
components:
  source: {{class: bench_bus:Count, period: 1 ms}}
services:
{services}
connections:
{connections}
"""


def lockstep_scenario(folder: Path, ticks: int, n_services: int = 4) -> Path:
    names = [f"relay{i}" for i in range(n_services)]
    text = LOCKSTEP.format(
        duration_ms=ticks,
        services="\n".join(f"  {n}: {{class: bench_bus:Relay, period: 1 ms}}" for n in names),
        connections="\n".join(f"  - source.n -> {n}.x" for n in names),
    )
    path = folder / "bench-lockstep.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def lockstep_ticks_per_s(scenario_path: Path, services: str) -> float:
    """Master instants per wall second, from the loop's first progress call to its end."""
    started: list[float] = []

    def first(t_ns: int, runner: Runner) -> None:
        if not started:
            started.append(time.perf_counter())

    scenario = load_scenario(scenario_path)
    runner = Runner(scenario, RunOptions(services=services, record=False), on_progress=first)
    result = runner.run()
    assert result.status == "completed", result.reason
    assert runner.outcome is not None
    instants = scenario.duration_ns // 1_000_000
    return instants / (runner.outcome.ended_perf_s - started[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--round-trips", type=int, default=2000)
    parser.add_argument("--ticks", type=int, default=3000)
    args = parser.parse_args(argv)
    print(f"tick round trip (publish + tick + outputs + ack), {args.round_trips} after warm-up, us")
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
