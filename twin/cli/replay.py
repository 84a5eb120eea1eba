"""``twin replay RUN.mcap``: republish a recording on the bus, or run a counterfactual.

Plain replay publishes every message on ``twin/<run>/<topic>`` at ``--rate`` times real time
(0: as fast as possible), with a ``twin/<run>/@clock`` of sim time; space pauses and resumes,
q stops (only when stdin is a terminal).

``--swap TARGET=NAME`` runs another estimator (or any service) open loop on the recorded inputs
and prints how its outputs differ; ``--resimulate`` runs the recorded scenario and seed again,
closed loop, with the swaps applied (``--swap controller=NAME``), and prints both runs side by
side.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
from pathlib import Path
from typing import Any

from twin.core.errors import TwinError
from twin.core.timebase import parse_duration
from twin.scenario.load import parse_overrides


def register(sub: Any) -> None:
    p = sub.add_parser("replay", help="replay a recording on the bus, or a counterfactual")
    p.description = __doc__
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("recording", type=Path, help="an MCAP file written by `twin run`")
    p.add_argument("--rate", type=float, default=1.0, help="x real time (default 1; 0 = max)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until stopped")
    p.add_argument(
        "--topics",
        action="append",
        default=[],
        metavar="GLOB",
        help="replay only topics matching this glob (repeatable), e.g. 'tracker/*'",
    )
    p.add_argument("--regex", help="replay only topics matching this regex (re.search)")
    p.add_argument("--start", default="0 s", help="start offset from the recording's start")
    p.add_argument("--end", help="end of the window, from the recording's start (e.g. '10 s')")
    p.add_argument("--no-clock", action="store_true", help="do not publish twin/<run>/@clock")
    p.add_argument("--clock-period", default="10 ms", help="sim-time period of the clock")
    p.add_argument("--run-id", help="key chunk of the replay (default: the recording's run id)")
    p.add_argument(
        "--listen", help="zenoh endpoint to listen on (default a free tcp/127.0.0.1 port)"
    )
    p.add_argument(
        "--connect", action="append", default=[], help="zenoh endpoint to connect to too"
    )
    p.add_argument(
        "--swap",
        action="append",
        default=[],
        metavar="TARGET=NAME",
        help="counterfactual: TARGET (component or role: estimator, controller) runs NAME",
    )
    p.add_argument(
        "--resimulate",
        action="store_true",
        help="re-run the recorded scenario and seed, closed loop, with the swaps applied",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="COMPONENT.PARAM=VALUE",
        help="parameter of a swapped-in service (TARGET.PARAM works too), or any component",
    )
    p.add_argument(
        "--truth",
        action="append",
        default=[],
        metavar="PORT=TOPIC",
        help="with --swap: compare the output PORT with TOPIC (default: found from a monitor)",
    )
    p.add_argument("--out", type=Path, help="counterfactual recording to write")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.resimulate:
        return _resimulate(args)
    if args.swap:
        return _reestimate(args)
    return _replay(args)


def _reestimate(args: argparse.Namespace) -> int:
    from twin.replay.reestimate import format_reestimate, reestimate
    from twin.replay.swaps import parse_swaps

    swaps = parse_swaps(args.swap)
    if len(swaps) != 1:
        raise TwinError(f"--swap without --resimulate: expected one swap, got {len(swaps)}")
    ((target, name),) = swaps.items()
    truth = None
    if args.truth:
        truth = dict(item.partition("=")[::2] for item in args.truth)
    out = args.out
    if out is None:
        out = args.recording.with_suffix(f".swap-{target}-{name.replace(':', '_')}.mcap")
    result = reestimate(
        args.recording,
        target,
        name,
        overrides=parse_overrides(args.overrides),
        out_path=out,
        truth=truth,
        progress=_progress_printer("re-estimating"),
    )
    print(format_reestimate(result))
    return 0


def _resimulate(args: argparse.Namespace) -> int:
    from twin.replay.resimulate import format_resimulate, resimulate
    from twin.replay.swaps import parse_swaps

    result = resimulate(
        args.recording,
        parse_swaps(args.swap),
        overrides=parse_overrides(args.overrides),
        out_path=args.out,
    )
    print(format_resimulate(result))
    return 0


def _progress_printer(what: str) -> Any:
    def show(done: int, total: int) -> None:
        if sys.stderr.isatty():
            print(f"\r{what} {done}/{total} steps", end="", file=sys.stderr, flush=True)

    return show


def _replay(args: argparse.Namespace) -> int:
    from twin.recording.reader import RUN_METADATA, open_recording
    from twin.replay.bus_replay import (
        BusPublisher,
        PauseControl,
        ReplayOptions,
        TopicFilter,
        replay,
    )

    recording = open_recording(args.recording)
    options = ReplayOptions(
        rate=args.rate,
        loop=args.loop,
        topics=TopicFilter(tuple(args.topics), args.regex),
        start_offset_ns=parse_duration(args.start),
        end_ns=parse_duration(args.end) if args.end else None,
        clock_period_ns=0 if args.no_clock else parse_duration(args.clock_period),
    )
    run_id = args.run_id or recording.metadata.get(RUN_METADATA, {}).get("run_id", "replay")
    control = PauseControl()
    with BusPublisher(recording, run_id, listen=args.listen, connect=args.connect) as bus:
        print(
            f"replaying {recording.path} on {bus.endpoint} as twin/{run_id}/... "
            f"at {'max' if args.rate == 0 else f'{args.rate:g}x'}"
            + (" (space: pause/resume, q: stop)" if sys.stdin.isatty() else ""),
            file=sys.stderr,
        )
        with _keyboard(control):
            try:
                stats = replay(recording, bus, options, control=control)
            except KeyboardInterrupt:
                control.stop()
                raise
    print(
        f"replayed   {stats.messages} messages, {stats.passes} pass(es), "
        f"{stats.sim_span_ns / 1e9:.3f} s sim in {stats.wall_s:.3f} s wall "
        f"({stats.real_time_factor:.1f}x real time, paused {stats.paused_s:.1f} s)"
    )
    return 0


@contextlib.contextmanager
def _keyboard(control: Any) -> Any:
    """Space toggles pause, q stops; only when stdin is a terminal (cbreak mode, restored)."""
    if not sys.stdin.isatty():
        yield
        return
    import select
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    done = threading.Event()

    def listen() -> None:
        while not done.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                continue
            key = sys.stdin.read(1)
            if key == " ":
                paused = control.toggle()
                print("paused" if paused else "resumed", file=sys.stderr, flush=True)
            elif key in ("q", "Q"):
                control.stop()

    tty.setcbreak(fd)
    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join(timeout=1.0)
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
