"""The benchmark suite: every figure of bench/README.md beside its baseline and target, one run.

Sections (``--only rtf,plant,...``; all by default):

- ``rtf``: real-time factor (sim s / wall s, startup included, as ``twin run`` reports it) of every
  scenario in the default mode (services called directly, MCAP recorded); gelatin-6dof-smc best
  of ``--repeat`` beside its baseline, the same run with the controller behind the zenoh bus on a
  thread (the previous default), and its master loop alone (startup excluded);
- ``plant``: the plant loop (transmission -> torsion -> needle, 4 ms) under
  twin.master.scheduler.Master and under plain FmuComponent calls, against libcosimpy's C++
  master (bench_plant_loop.py);
- ``bus``: tick round trip p50/p99 to a service on a thread and in another process, beside a
  thread-queue and a process-pipe ping-pong (bench_bus.py);
- ``lockstep``: ticks/s and CPU per tick with 4 services as processes and on threads, beside
  the bus before issue 15/17's redesign measured in the same run (bench_bus.py --against), and
  the same services called directly;
- ``recorder``: write throughput (ours, beside mcap's ``Writer.add_message``) and loss of a
  stream published from another process at 10,000 msgs/s over zenoh into the recorder;
- ``replay``: reading a gelatin recording back (decoded, ``twin.recording.reader``) beside mcap's
  raw reader on the same file;
- ``sweep``: a campaign with 1 and 2 workers, local processes and a local Dask cluster;
- ``memory``: peak RSS of a ``twin run`` process and of a campaign's worker processes, beside a
  process that only imports the twin;
- ``speed`` (issue 17): invivo-lung-breathhold and gelatin-6dof-smc recorded in the default
  mode, and Fig 3.6's campaign on two workers, beside the code issue 17 started from (a
  ``git archive`` of it, run interleaved in the same invocation; ``bench_speed.py``), with
  their recorded messages and campaign tables compared;
- ``suite`` (only when named in ``--only``: it runs the whole test suite twice): the README's
  test command beside the baseline's, wall and CPU seconds.

Prints one table (``--json``: the rows as one JSON line at the end)::

    python bench/run_all.py [--repeat 3] [--only rtf,plant]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

import numpy as np  # noqa: E402

from twin.runner.run import Runner, RunOptions, run_scenario  # noqa: E402
from twin.scenario.load import load_scenario  # noqa: E402

GELATIN = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"
SECTIONS = ("rtf", "plant", "bus", "lockstep", "recorder", "replay", "sweep", "memory", "speed")
ON_REQUEST = ("suite",)
"""Sections run only when ``--only`` names them."""


@dataclass
class Row:
    section: str
    figure: str
    value: float
    unit: str
    baseline: str = ""
    baseline_value: float | None = None
    target: str = ""
    met: bool | None = None


def _log(text: str) -> None:
    print(f"  .. {text}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- real-time factor


def _loop_rtf(path: Path, services: str, record: bool, out: Path) -> tuple[float, float]:
    """(RTF as twin run reports it, RTF of the master loop alone)."""
    started: list[float] = []

    def first(t_ns: int, runner: Runner) -> None:
        if not started:
            started.append(time.perf_counter())

    runner = Runner(
        load_scenario(path),
        RunOptions(out_dir=out, services=services, record=record),
        on_progress=first,
    )
    result = runner.run()
    assert result.status == "completed", result.reason
    assert runner.outcome is not None
    return result.real_time_factor, result.sim_time_s / (runner.outcome.ended_perf_s - started[0])


def _plain_mcap_rtf(out: Path) -> float:
    """RTF the way it ran before the fast paths: the controller over the bus on a thread, every
    message through mcap's ``Writer.add_message``."""
    from twin.recording import recorder

    attach = recorder._ChunkAppender.attach
    recorder._ChunkAppender.attach = classmethod(lambda cls, writer: None)  # type: ignore
    try:
        return _loop_rtf(GELATIN, "thread", True, out)[0]
    finally:
        recorder._ChunkAppender.attach = attach  # type: ignore


def bench_rtf(repeat: int, out: Path) -> list[Row]:
    rows = []
    best: dict[tuple[str, bool], tuple[float, float]] = {}
    before = 0.0
    for _ in range(repeat):
        for services in ("inprocess", "thread"):
            for record in (True, False):
                rtf, loop = _loop_rtf(GELATIN, services, record, out)
                old = best.get((services, record), (0.0, 0.0))
                best[(services, record)] = (max(old[0], rtf), max(old[1], loop))
        before = max(before, _plain_mcap_rtf(out))
    rows.append(
        Row(
            "rtf",
            f"gelatin-6dof-smc RTF, recorded, default mode / as before (best of {repeat})",
            best[("inprocess", True)][0] / before,
            "x",
            "bus on a thread + mcap add_message: RTF",
            before,
        )
    )
    for record in (True, False):
        label = "recorded" if record else "not recorded"
        direct, bus = best[("inprocess", record)], best[("thread", record)]
        rows.append(
            Row(
                "rtf",
                f"gelatin-6dof-smc RTF, default mode, {label} (best of {repeat})",
                direct[0],
                "x",
                "controller over the bus (thread)",
                bus[0],
                ">= 100" if record else "",
                direct[0] >= 100 if record else None,
            )
        )
        rows.append(
            Row(
                "rtf",
                f"gelatin-6dof-smc RTF of the master loop alone, {label}",
                direct[1],
                "x",
                "controller over the bus (thread)",
                bus[1],
            )
        )
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        _log(f"rtf {path.name}")
        result = run_scenario(path, RunOptions(out_dir=out))
        rows.append(
            Row(
                "rtf",
                f"{path.stem} RTF, default mode, recorded ({result.status}, "
                f"{result.sim_time_s:.1f} s sim)",
                result.real_time_factor,
                "x",
            )
        )
    return rows


# ----------------------------------------------------------------------------- plant loop


def bench_plant(repeat: int, sim_s: float) -> list[Row]:
    import bench_plant_loop as plant

    from twin.fmu.build import build_all

    n_steps = round(sim_s / plant.H_S)
    paths = {r.name: r.path for r in build_all(ROOT / "fmus")}
    with tempfile.TemporaryDirectory() as tmp:
        scenario = plant.write_scenario(paths, n_steps, Path(tmp))
        runs: dict[str, Callable[[], tuple[float, Any]]] = {
            "direct": lambda: plant.run_direct(paths, n_steps),
            "master": lambda: plant.run_master(paths, n_steps, scenario),
            "libcosim": lambda: plant.run_libcosim_python(paths, n_steps),
        }
        best: dict[str, float] = {}
        tips: dict[str, np.ndarray] = {}
        for _ in range(repeat):
            for name, run in runs.items():
                wall, tip = run()
                best[name] = min(best.get(name, np.inf), wall)
                tips[name] = np.asarray(tip, dtype=float)
    gap = max(float(np.max(np.abs(tips[n] - tips["libcosim"]))) for n in tips)
    us = {n: w / n_steps / 3 * 1e6 for n, w in best.items()}
    rows = [
        Row(
            "plant",
            "plant loop, twin.master.scheduler.Master / libcosimpy wall time "
            f"({us['master']:.1f} vs {us['libcosim']:.1f} us per FMU step)",
            best["master"] / best["libcosim"],
            "ratio",
            "libcosimpy (C++ master, Python-driven steps)",
            1.0,
            "<= 1.0",
            best["master"] / best["libcosim"] <= 1.0,
        ),
        Row(
            "plant",
            f"plant loop, FmuComponent calls in the master's order / libcosimpy "
            f"({us['direct']:.1f} us per FMU step); final tips agree to {gap:.0e}",
            best["direct"] / best["libcosim"],
            "ratio",
            "libcosimpy",
            1.0,
            "<= 1.0",
            best["direct"] / best["libcosim"] <= 1.0,
        ),
    ]
    return rows


# ----------------------------------------------------------------------------- bus


def bench_bus_rows(n: int) -> list[Row]:
    import bench_bus as bus

    floors = {
        False: bus.percentiles_us(bus.thread_round_trips(n)),
        True: bus.percentiles_us(bus.pipe_round_trips(n)),
    }
    rows = []
    for process in (False, True):
        p50, p99 = bus.percentiles_us(bus.tick_round_trips(n, process=process))
        where = "cross-process" if process else "in-process (thread)"
        floor = "process pipe ping-pong" if process else "thread queue ping-pong"
        rows.append(
            Row("bus", f"tick round trip p50, {where}", p50, "us", floor, floors[process][0])
        )
        rows.append(
            Row(
                "bus",
                f"tick round trip p99, {where}",
                p99,
                "us",
                floor,
                floors[process][1],
                "< 2000" if process else "",
                p99 < 2000 if process else None,
            )
        )
    return rows


def bench_lockstep(ticks: int, repeat: int) -> list[Row]:
    """Lock-step beside the bus before issue 15/17's redesign (bench_bus.BASELINE_REV), both
    measured in this run, rounds interleaved (bench_bus.py --against)."""
    import statistics

    import bench_bus as bus

    rev = bus.BASELINE_REV
    figures = bus.side_by_side(rev, ticks, repeat, ["process", "thread", "inprocess"])
    baseline = f"main at {rev} (before the redesign), same run, interleaved"
    rows = []
    for mode, label in (("process", "as processes"), ("thread", "on threads (bus)")):
        base, current, per_round = bus.ratios(figures, mode, "ticks_per_s")
        rows.append(
            Row(
                "lockstep",
                f"lock-step ticks/s, 4 services {label} (median of {repeat})",
                current,
                "ticks/s",
                baseline,
                base,
                ">= 1000" if mode == "process" else "",
                current >= 1000 if mode == "process" else None,
            )
        )
        rows.append(
            Row(
                "lockstep",
                f"lock-step ticks/s ratio to the baseline, 4 services {label} (median of rounds)",
                statistics.median(per_round),
                "x",
                baseline,
                1.0,
            )
        )
        base, current, per_round = bus.ratios(figures, mode, "cpu_us_per_tick")
        rows.append(
            Row(
                "lockstep",
                f"lock-step CPU per tick, master + 4 services {label}",
                current,
                "us",
                baseline,
                base,
            )
        )
    base, current, _ = bus.ratios(figures, "inprocess", "ticks_per_s")
    rows.append(
        Row(
            "lockstep",
            "lock-step ticks/s, the same 4 services called directly",
            current,
            "ticks/s",
            baseline,
            base,
        )
    )
    return rows


# ----------------------------------------------------------------------------- recorder


def _write_throughput(n: int, fast: bool) -> float:
    from twin.core.component import PortSpec
    from twin.core.messages import encode_value, port_schema
    from twin.recording.recorder import Recorder

    port = PortSpec("tip2em", ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw"), "Pose")
    rng = np.random.default_rng(0)
    payloads = [encode_value(port, i, rng.normal(size=7)) for i in range(1000)]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        with Recorder(Path(tmp) / "w.mcap", fast=fast) as rec:
            ids = [
                rec.add_channel(f"c{i}/tip2em", "twin.Pose", port_schema(port)) for i in range(8)
            ]
            for i in range(n):
                rec.write(ids[i % 8], i * 100_000, payloads[i % 1000])
        return n / (time.perf_counter() - start)


def _paced_publisher(endpoint: str, run_id: str, rate: float, seconds: float) -> None:
    """Say hello until the recorder answers (the route exists), stream ``rate * seconds``
    samples at ``rate``, then say how many until the recorder acknowledges."""
    import queue as queues

    from twin.bus.lockstep import (
        declare_json_publisher,
        declare_value_publisher,
        enqueue,
        open_session,
    )
    from twin.bus.lockstep import source_key as key
    from twin.core.component import PortSpec
    from twin.core.messages import encode_json, encode_value

    port = PortSpec("sample", ("value",), "Scalar")
    session, _ = open_session(listen=False, connect=[endpoint])
    inbox: queues.SimpleQueue = queues.SimpleQueue()
    replies = session.declare_subscriber(key(run_id, "rec", "reply"), enqueue(inbox, "reply"))
    control = declare_json_publisher(session, key(run_id, "src", "control"))
    publisher = declare_value_publisher(session, key(run_id, "src", "sample"), port)

    def until_reply(message: dict) -> None:
        while True:
            control.put(encode_json(message))
            try:
                inbox.get(timeout=0.1)
                return
            except queues.Empty:
                continue

    until_reply({"hello": True})
    n = int(rate * seconds)
    start = time.perf_counter()
    for i in range(n):
        while time.perf_counter() < start + i / rate:
            pass
        publisher.put(encode_value(port, i * 100_000, np.array([float(i)])))
    until_reply({"sent": n})
    for entity in (publisher, control, replies):
        entity.undeclare()
    session.close()


def recorder_loss(rate: float, seconds: float) -> tuple[int, int, float]:
    """(sent, recorded, achieved msgs/s): a spawned process publishes at ``rate`` over zenoh
    (reliable, congestion control BLOCK), this process records every sample it receives."""
    import multiprocessing
    import queue as queues

    from twin.bus.lockstep import (
        declare_json_publisher,
        enqueue,
        new_run_id,
        open_session,
        source_key,
    )
    from twin.core.messages import decode_json, encode_json
    from twin.recording.reader import open_recording
    from twin.recording.recorder import Recorder

    run_id = new_run_id()
    session, endpoint = open_session(listen=True)
    inbox: queues.SimpleQueue = queues.SimpleQueue()
    subs = [
        session.declare_subscriber(source_key(run_id, "src", "sample"), enqueue(inbox, "s")),
        session.declare_subscriber(source_key(run_id, "src", "control"), enqueue(inbox, "c")),
    ]
    reply = declare_json_publisher(session, source_key(run_id, "rec", "reply"))
    child = multiprocessing.get_context("spawn").Process(
        target=_paced_publisher, args=(endpoint, run_id, rate, seconds)
    )
    child.start()
    sent = -1
    first = last = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "loss.mcap"
        with Recorder(path) as rec:
            channel = rec.add_channel("src/sample", "twin.Scalar", {"type": "object"})
            deadline = time.monotonic() + seconds + 120
            while sent < 0 and time.monotonic() < deadline:
                try:
                    tag, _, _, payload, _ = inbox.get(timeout=1.0)
                except queues.Empty:
                    continue
                if tag == "c":
                    message = decode_json(payload)
                    sent = int(message.get("sent", -1))
                    reply.put(encode_json({"ok": True}))
                    continue
                now = time.perf_counter()
                first = first or now
                last = now
                rec.write(channel, int(decode_json(payload)["stamp_ns"]), payload)
        recorded = open_recording(path).message_count
    child.join(timeout=30)
    for entity in (*subs, reply):
        entity.undeclare()
    session.close()
    return sent, recorded, recorded / max(last - first, 1e-9)


def bench_recorder(n: int, rate: float, seconds: float) -> list[Row]:
    ours = max(_write_throughput(n, True) for _ in range(2))
    plain = max(_write_throughput(n, False) for _ in range(2))
    sent, recorded, achieved = recorder_loss(rate, seconds)
    return [
        Row(
            "recorder",
            "recorder write throughput, 110 B JSON messages, zstd chunks",
            ours,
            "msgs/s",
            "mcap Writer.add_message",
            plain,
        ),
        Row(
            "recorder",
            f"recorder loss, {sent} msgs published at {rate:,.0f}/s from another process over "
            f"zenoh (received at {achieved:,.0f}/s)",
            float(sent - recorded),
            "msgs lost",
            "messages sent",
            float(sent),
            "0",
            sent > 0 and sent == recorded,
        ),
    ]


# ----------------------------------------------------------------------------- replay


def bench_replay(out: Path) -> list[Row]:
    from mcap.reader import make_reader

    from twin.recording.reader import open_recording

    result = run_scenario(GELATIN, RunOptions(out_dir=out))
    path = Path(str(result.mcap))
    best_ours = best_raw = np.inf
    count = 0
    for _ in range(3):
        start = time.perf_counter()
        count = sum(1 for _ in open_recording(path).decoded_messages())
        best_ours = min(best_ours, time.perf_counter() - start)
        start = time.perf_counter()
        with path.open("rb") as f:  # the same JSON channels (not the Foxglove views)
            raw = sum(
                1
                for _, channel, _ in make_reader(f).iter_messages()
                if channel.message_encoding == "json"
            )
        best_raw = min(best_raw, time.perf_counter() - start)
    assert raw == count
    return [
        Row(
            "replay",
            f"replay read speed, gelatin recording ({count} msgs, decoded JSON): sim s per wall s",
            result.sim_time_s / best_ours,
            "x",
            "mcap make_reader, raw bytes",
            result.sim_time_s / best_raw,
        ),
        Row(
            "replay",
            "replay read speed, decoded messages",
            count / best_ours,
            "msgs/s",
            "mcap make_reader, raw bytes",
            count / best_raw,
        ),
    ]


# ----------------------------------------------------------------------------- sweep


SWEEP_CAMPAIGN = """\
name: bench-scaling
scenario: {scenario}
seeds: {{start: 1, count: {runs}}}
services: inprocess
record: false
"""


def bench_sweep(runs: int, repeat: int, out: Path) -> list[Row]:
    import distributed

    from twin.campaigns.campaign import load_campaign
    from twin.campaigns.sweep import run_campaign

    path = out / "bench-scaling.yaml"
    path.write_text(SWEEP_CAMPAIGN.format(scenario=GELATIN, runs=runs), encoding="utf-8")
    campaign = load_campaign(path)

    def timed(jobs: int, scheduler: str | None) -> float:
        folder = out / f"sweep-{jobs}-{'dask' if scheduler else 'local'}"
        start = time.perf_counter()
        result = run_campaign(campaign, folder, jobs=jobs, restart=True, scheduler=scheduler)
        assert result.n_failed == 0
        return time.perf_counter() - start

    local: dict[int, float] = {}
    dask: dict[int, float] = {}
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        timed(2, cluster.scheduler_address)  # warm the workers (imports, bundle)
        for _ in range(repeat):  # interleaved, best of: others' load hits both alike
            for jobs in (1, 2):
                local[jobs] = min(local.get(jobs, np.inf), timed(jobs, None))
                dask[jobs] = min(dask.get(jobs, np.inf), timed(jobs, cluster.scheduler_address))
    return [
        Row(
            "sweep",
            f"sweep scaling 1 -> 2 workers, local processes ({runs} runs: "
            f"{local[1]:.1f} s -> {local[2]:.1f} s)",
            local[1] / local[2],
            "x",
            "1 worker",
            1.0,
            ">= 1.8",
            local[1] / local[2] >= 1.8,
        ),
        Row(
            "sweep",
            f"sweep scaling 1 -> 2 runs in flight, local Dask cluster of 2 workers "
            f"({dask[1]:.1f} s -> {dask[2]:.1f} s)",
            dask[1] / dask[2],
            "x",
            "1 in flight",
            1.0,
            ">= 1.8",
            dask[1] / dask[2] >= 1.8,
        ),
    ]


# ----------------------------------------------------------------------------- memory


def _peak_rss_mb(command: list[str]) -> float:
    """Peak RSS of a child process, sampled every 20 ms (``ru_maxrss`` from ``wait4`` would
    carry this parent's size over from the fork)."""
    import psutil

    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    child = psutil.Popen(command, env=env, stdout=subprocess.DEVNULL, cwd=ROOT)
    peak = 0.0
    while child.poll() is None:
        with contextlib.suppress(psutil.Error):  # it may have just exited
            peak = max(peak, child.memory_info().rss / 2**20)
        time.sleep(0.02)
    assert child.returncode == 0, command
    return peak


def _campaign_worker_peak_mb(runs: int, out: Path) -> float:
    import psutil

    from twin.campaigns.campaign import load_campaign
    from twin.campaigns.sweep import run_campaign

    path = out / "bench-memory.yaml"
    path.write_text(SWEEP_CAMPAIGN.format(scenario=GELATIN, runs=runs), encoding="utf-8")
    peak = 0.0
    stop = threading.Event()

    def poll() -> None:
        nonlocal peak
        me = psutil.Process()
        while not stop.is_set():
            for child in me.children(recursive=True):
                with contextlib.suppress(psutil.Error):  # it may have just exited
                    peak = max(peak, child.memory_info().rss / 2**20)
            stop.wait(0.02)

    watcher = threading.Thread(target=poll, daemon=True)
    watcher.start()
    try:
        run_campaign(load_campaign(path), out / "memory", jobs=2, restart=True)
    finally:
        stop.set()
        watcher.join()
    return peak


def bench_memory(out: Path) -> list[Row]:
    python = sys.executable
    floor = _peak_rss_mb([python, "-c", "import twin.runner.run"])
    run = _peak_rss_mb([python, "-m", "twin", "run", str(GELATIN), "--out", str(out), "--json"])
    worker = _campaign_worker_peak_mb(4, out)
    return [
        Row(
            "memory",
            "peak RSS of `twin run gelatin-6dof-smc`",
            run,
            "MiB",
            "python -c 'import twin.runner.run'",
            floor,
        ),
        Row(
            "memory",
            "peak RSS of a campaign worker process (local, 2 workers)",
            worker,
            "MiB",
            "python -c 'import twin.runner.run'",
            floor,
        ),
    ]


# ----------------------------------------------------------------------------- speed


def bench_speed_rows(sections: tuple[str, ...], repeat: int, baseline: str | None) -> list[Row]:
    import bench_speed

    found = bench_speed.run_sections(sections, repeat, baseline or bench_speed.BASELINE)
    return [Row(**row) for row in found]


# ----------------------------------------------------------------------------- main


def format_table(rows: list[Row]) -> str:
    lines = [f"{'figure':<96} {'value':>12} {'baseline':>12}  target     met"]
    for r in rows:
        base = "" if r.baseline_value is None else f"{r.baseline_value:,.1f}"
        met = "" if r.met is None else ("yes" if r.met else "NO")
        lines.append(
            f"{r.figure[:96]:<96} {r.value:>12,.2f} {base:>12}  {r.target:<10} {met}"
            + (f"   [{r.unit}; baseline: {r.baseline}]" if r.baseline else f"   [{r.unit}]")
        )
    return "\n".join(lines)


def machine() -> str:
    load = os.getloadavg()
    return (
        f"{platform.node()}: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"load average {load[0]:.1f} at start"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(SECTIONS), help="comma-separated sections")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many, where timed")
    parser.add_argument("--round-trips", type=int, default=2000)
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument(
        "--sweep-runs", type=int, default=20, help="runs of the scaling campaign (amortizes spawn)"
    )
    parser.add_argument(
        "--baseline", default=None, help="git revision the speed section compares with"
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON at the end")
    args = parser.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = sorted(set(only) - set(SECTIONS) - set(ON_REQUEST))
    if unknown:
        parser.error(f"--only: unknown section(s) {', '.join(unknown)} (known: {SECTIONS})")
    print(machine())
    rows: list[Row] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-all-") as tmp:
        out = Path(tmp)
        steps: dict[str, Callable[[], list[Row]]] = {
            "rtf": lambda: bench_rtf(args.repeat, out),
            "plant": lambda: bench_plant(args.repeat, 10.0),
            "bus": lambda: bench_bus_rows(args.round_trips),
            "lockstep": lambda: bench_lockstep(args.ticks, args.repeat),
            "recorder": lambda: bench_recorder(100_000, 10_000.0, 3.0),
            "replay": lambda: bench_replay(out),
            "sweep": lambda: bench_sweep(args.sweep_runs, min(args.repeat, 2), out),
            "memory": lambda: bench_memory(out),
            "speed": lambda: bench_speed_rows(("rtf", "campaign"), args.repeat, args.baseline),
            "suite": lambda: bench_speed_rows(("suite",), args.repeat, args.baseline),
        }
        failed: list[str] = []
        for name in (*SECTIONS, *ON_REQUEST):
            if name in only:
                _log(f"{name} ({time.perf_counter() - started:.0f} s)")
                try:
                    rows += steps[name]()
                except Exception:  # one broken section must not lose the others' figures
                    traceback.print_exc()
                    failed.append(name)
    print(format_table(rows))
    print(f"({time.perf_counter() - started:.0f} s; load average now {os.getloadavg()[0]:.1f})")
    if failed:
        print(f"failed sections (traceback above): {', '.join(failed)}")
    if args.json:
        print(json.dumps([asdict(r) for r in rows]))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
