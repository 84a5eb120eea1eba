"""One run of a campaign in a worker process (local pool or Dask): the run, its one-line error,
and a worker that ignores Ctrl-C and dies with its parent.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from twin.runner.fork import swapped_text
from twin.runner.run import Runner, RunOptions, run_scenario
from twin.scenario.load import load_scenario, load_scenario_text

INTERRUPTED_REASON = "interrupted (Ctrl-C)"
MAX_ERROR_CHARS = 500


# ----------------------------------------------------------------------------------- running


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group; only the parent decides what it means. A worker
    # that caught it would return an "interrupted" result that a resume would then skip.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A pool worker whose parent was killed (SIGKILL, OOM) would otherwise wait for work forever.
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_exit_with_parent, args=(parent.sentinel,), daemon=True).start()


def _exit_with_parent(sentinel: int) -> None:
    multiprocessing.connection.wait([sentinel])
    os._exit(1)


def _one_line(exc: BaseException) -> str:
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= MAX_ERROR_CHARS else text[: MAX_ERROR_CHARS - 3] + "..."


def _execute(
    scenario_path: str,
    seed: int,
    overrides: Mapping[str, Mapping[str, Any]],
    out_dir: str,
    services: str,
    record: bool,
) -> tuple[dict[str, Any] | None, str | None]:
    """Run one spec in a worker: ``(RunResult.to_json(), None)`` or ``(None, one-line error)``."""
    options = RunOptions(
        seed=seed, overrides=overrides, out_dir=Path(out_dir), services=services, record=record
    )
    try:
        return run_scenario(scenario_path, options).to_json(), None
    except Exception as exc:
        return None, _one_line(exc)


def execute_swapped(
    scenario_path: str,
    seed: int,
    overrides: Mapping[str, Mapping[str, Any]],
    swaps: Mapping[str, Mapping[str, Any]],
    out_dir: str,
    services: str,
    record: bool,
) -> tuple[dict[str, Any] | None, str | None]:
    """One run of a ``swap:`` campaign without ``fork:``: the scenario with its swaps written
    in (:func:`twin.runner.fork.swapped_text`), run whole."""
    try:
        text, _ = swapped_text(load_scenario(scenario_path), swaps)
        scenario = load_scenario_text(text, scenario_path, seed=seed, overrides=overrides)
        options = RunOptions(
            seed=seed, overrides=overrides, out_dir=Path(out_dir), services=services, record=record
        )
        return Runner(scenario, options).run().to_json(), None
    except Exception as exc:
        return None, _one_line(exc)
