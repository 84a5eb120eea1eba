"""The ``twin`` command: one module per verb; a verb turns arguments into options and calls the
library. Library code never prints or exits; this package does both.

The framework's own verbs are the modules named in :data:`VERBS`. A system built on the
framework adds its verbs through entry points of the group :data:`VERB_GROUP`, each naming a
``register(subparsers)`` function, e.g. in its ``pyproject.toml``::

    [project.entry-points."twin.verbs"]
    calibrate = "components.cli.calibrate:register"

A plug-in that cannot be loaded or registered costs one line on stderr naming its entry point;
the other verbs work, and the broken verb itself exits 1 with that line.
"""

from __future__ import annotations

import signal
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import argparse
    import importlib.metadata

# Nothing else is imported at module level: a Ctrl-C while the verbs' modules load must reach
# main()'s handler, not end in a traceback from the console script's import.

VERBS = (
    "run",
    "validate",
    "info",
    "fmus",
    "serve",
    "sweep",
    "replay",
    "report",
    "import",
    "emulate",
    "export",
    "fork",
)
VERB_GROUP = "twin.verbs"

_interrupted = False


def _latch_interrupt(signum: int, frame: Any) -> None:
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def interrupt_pending() -> bool:
    """Whether Ctrl-C has been pressed since the command started.

    The KeyboardInterrupt that Ctrl-C raises can be swallowed by a C extension (lxml's module
    initialisation does, when Ctrl-C lands while fmpy imports it), so the handler also leaves
    this flag, and the long verbs check it between steps.
    """
    return _interrupted


def plugin_verbs() -> list[importlib.metadata.EntryPoint]:
    """The entry points of :data:`VERB_GROUP` of every installed distribution, by name."""
    import importlib.metadata

    return sorted(importlib.metadata.entry_points(group=VERB_GROUP), key=lambda ep: ep.name)


def _describe(ep: importlib.metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    origin = f" of {dist.name}" if dist is not None and getattr(dist, "name", None) else ""
    return f"entry point {ep.name} = {ep.value} (group {VERB_GROUP}{origin})"


def _broken_verb(sub: Any, name: str, message: str) -> None:
    # no option prefix: whatever follows the verb is taken, so the verb can say what is wrong
    p = sub.add_parser(name, help="(not available, see above)", add_help=False, prefix_chars="\0")
    p.add_argument("rest", nargs="*")

    def fail(args: argparse.Namespace) -> int:
        print(f"twin: {message}", file=sys.stderr)
        return 1

    p.set_defaults(func=fail)


def _register_plugin(sub: Any, ep: importlib.metadata.EntryPoint) -> str | None:
    """Register one plug-in verb; the one-line reason when it cannot be."""
    if ep.name in VERBS:
        return f"{_describe(ep)}: '{ep.name}' is a verb of the framework; the plug-in is ignored"
    if ep.name in sub.choices:
        return f"{_describe(ep)}: another plug-in already registered '{ep.name}'; ignored"
    try:
        register = ep.load()
        register(sub)
    except Exception as exc:
        reason = " ".join(f"{type(exc).__name__}: {exc}".split())
        message = f"verb '{ep.name}' failed to load, {_describe(ep)}: {reason}"
        if ep.name not in sub.choices:
            _broken_verb(sub, ep.name, message)
        return message
    if ep.name not in sub.choices:
        message = f"{_describe(ep)}: its register() added no verb '{ep.name}'"
        _broken_verb(sub, ep.name, message)
        return message
    return None


def build_parser(warn: Any = None, only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every framework verb and every plug-in verb that loads; with ``only``, of
    that one verb alone (the others' modules, some of which import scipy or torch, stay
    unloaded: refusing a bad file then costs little time and memory).

    ``warn(line)`` gets one line per plug-in that cannot be used (default: print on stderr).
    """
    import argparse
    import importlib

    parser = argparse.ArgumentParser(
        prog="twin",
        description="A co-simulation digital twin: run, check, record, replay and sweep "
        "scenarios of components, FMUs and services.",
    )
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for verb in VERBS:
        if only is None or verb == only:
            importlib.import_module(f"twin.cli.{verb}").register(sub)
    if only is None or only not in VERBS:
        for ep in plugin_verbs():
            if only is not None and ep.name != only:
                continue
            problem = _register_plugin(sub, ep)
            if problem is not None:
                (warn or _warn)(problem)
    return parser


def _warn(line: str) -> None:
    print(f"twin: {line}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C may come at any moment, also while the verbs' modules are imported
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _latch_interrupt)
    try:
        return _main(sys.argv[1:] if argv is None else argv)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `twin info x.mcap | head`: the reader went away
        import os

        # what is still buffered for stdout would fail again at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:  # the machine, not the input: a full disk, a vanished folder
        where = f": {exc.filename}" if exc.filename else ""
        print(f"{type(exc).__name__}: {exc.strerror or exc}{where}", file=sys.stderr)
        return 1


def _main(argv: list[str]) -> int:
    from twin.core.errors import TwinError

    # a verb named first is the only one loaded; anything else (--help, a typo) loads them all
    first = argv[0] if argv and not argv[0].startswith("-") else None
    known = first in VERBS or any(ep.name == first for ep in plugin_verbs())
    problems: list[str] = []
    parser = build_parser(warn=problems.append, only=first if known else None)
    # a broken verb that is invoked says its line itself, once
    invoked = next((a for a in argv if not a.startswith("-")), None)
    for line in problems:
        if not line.startswith(f"verb '{invoked}' failed"):
            _warn(line)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TwinError as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
