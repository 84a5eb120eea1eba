"""``twin run SCENARIO``: run one scenario, print a summary (or one JSON line), record MCAP."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from twin.cli import interrupt_pending
from twin.core.errors import TwinError
from twin.runner.run import SERVICE_MODES, Runner, RunOptions, RunResult
from twin.scenario.load import load_scenario, parse_overrides

PROGRESS_AFTER_S = 2.0


def register(sub: Any) -> None:
    p = sub.add_parser("run", help="run a scenario and record it", description=__doc__)
    p.add_argument("scenario", type=Path, help="scenario YAML file")
    p.add_argument("--seed", type=int, help="replace the scenario's seed")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="COMPONENT.PARAM=VALUE",
        help="override a parameter (repeatable); VALUE is read as YAML",
    )
    p.add_argument("--out", type=Path, help="directory for the recording")
    p.add_argument(
        "--services",
        choices=SERVICE_MODES,
        default="inprocess",
        help="call services directly in this process (default), or behind the zenoh bus on "
        "threads of this process or one OS process each",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--no-record", action="store_true", help="do not write an MCAP recording")
    p.add_argument(
        "--bus-config",
        type=Path,
        metavar="FILE",
        help="YAML with the bus's listen endpoint, TLS, auth and writers (replaces the "
        "scenario's; see docs/hil.md)",
    )
    p.add_argument(
        "--live",
        nargs="?",
        type=int,
        const=8765,
        metavar="PORT",
        help="serve the Foxglove view on ws://127.0.0.1:PORT while it runs (default 8765)",
    )
    p.add_argument(
        "--no-foxglove", action="store_true", help="leave the Foxglove channels out of the MCAP"
    )
    p.set_defaults(func=main)


class _Progress:
    """A progress bar on stderr that appears only when a run lasts more than a couple of s."""

    def __init__(self, duration_ns: int, enabled: bool):
        self.duration_ns = duration_ns
        self.enabled = enabled and sys.stderr.isatty()
        self.bar: Any = None
        self.task: Any = None
        self.started: float | None = None

    def __call__(self, t_ns: int, runner: Runner) -> None:
        if not self.enabled:
            return
        import time

        now = time.perf_counter()
        if self.started is None:
            self.started = now
        if self.bar is None and now - self.started >= PROGRESS_AFTER_S:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                TextColumn("sim {task.completed:.1f}/{task.total:.1f} s"),
                TextColumn("phase {task.fields[phase]}"),
                TimeRemainingColumn(),
                transient=True,
            )
            self.bar.start()
            self.task = self.bar.add_task(
                runner.scenario.name, total=self.duration_ns / 1e9, phase=""
            )
        if self.bar is not None:
            phase = runner.master.phase if runner.master else ""
            self.bar.update(self.task, completed=t_ns / 1e9, phase=phase)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def format_summary(result: RunResult) -> str:
    err = result.targeting_error_mm
    lines = [
        f"scenario   {result.scenario} (seed {result.seed}, run {result.run_id})",
        f"status     {result.status}: {result.reason}",
        f"targeting  {err:.3f} mm" if err is not None else "targeting  n/a",
        f"time       {result.sim_time_s:.3f} s simulated in {result.wall_time_s:.2f} s wall "
        f"(real-time factor {result.real_time_factor:.1f})",
        f"recording  {result.mcap}" if result.mcap else "recording  none",
    ]
    if result.oracle_connections:
        lines.append(
            f"ORACLE     the truth feeds a decision on purpose ({len(result.oracle_connections)}): "
            + "; ".join(result.oracle_connections)
        )
    if "realtime.deadline_misses" in result.metrics:
        misses = result.metrics["realtime.deadline_misses"]
        hard = result.metrics["realtime.hard_deadline_misses"]
        lines.append(f"real time  {misses:.0f} deadline misses, {hard:.0f} of them hard")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    options = RunOptions(
        seed=args.seed,
        overrides=parse_overrides(args.overrides),
        out_dir=args.out,
        services=args.services,
        record=not args.no_record,
        foxglove=not args.no_foxglove,
        live_port=args.live,
    )
    scenario = load_scenario(args.scenario, seed=options.seed, overrides=options.overrides)
    if args.bus_config is not None:
        from twin.bus.security import with_bus_config

        scenario = with_bus_config(scenario, args.bus_config)
    progress = _Progress(scenario.duration_ns, enabled=not args.json)
    hook: Any = progress
    if args.live is not None:
        announced: list[int] = []

        def hook(t_ns: int, runner: Runner) -> None:
            if not announced and runner.live_server is not None:
                announced.append(runner.live_server.port)
                print(
                    f"live view on ws://127.0.0.1:{runner.live_server.port} "
                    "(Foxglove: Open connection, Foxglove WebSocket)",
                    file=sys.stderr,
                )
            progress(t_ns, runner)

    def checked_hook(t_ns: int, runner: Runner) -> None:
        if interrupt_pending():
            raise KeyboardInterrupt  # a Ctrl-C that a C extension swallowed: stop now
        hook(t_ns, runner)

    try:
        result = Runner(scenario, options, on_progress=checked_hook).run()
    except TwinError:
        raise
    finally:
        progress.close()
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(format_summary(result))
    return 0 if result.status == "completed" else 2
