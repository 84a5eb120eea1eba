"""The local executor: a campaign's runs on worker processes of this machine, at most ``jobs``
in flight, a dead worker's runs reported failed and its pool replaced.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from twin.campaigns.campaign import Campaign, RunSpec
from twin.campaigns.worker import INTERRUPTED_REASON, _execute, _worker_init, execute_swapped


class _Pool:
    """A process pool that can be replaced when a worker dies and torn down at once on Ctrl-C."""

    def __init__(self, jobs: int):
        # zenoh sessions and the runtime threads behind them do not survive fork: spawn workers.
        self.jobs = jobs
        self.context = multiprocessing.get_context("spawn")
        self.executor = self._new()

    def _new(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.jobs, mp_context=self.context, initializer=_worker_init
        )

    def replace(self) -> None:
        self.executor.shutdown(wait=True, cancel_futures=True)
        self.executor = self._new()

    def close(self, finished: bool) -> None:
        if finished:
            self.executor.shutdown(wait=True)
            return
        # Interrupted: a run in flight may take minutes; its worker is stopped, and the run
        # (not in progress.jsonl) is redone on resume. The executor has no public way to stop
        # its processes, hence _processes.
        processes = list((getattr(self.executor, "_processes", None) or {}).values())
        self.executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=5.0)


def _dispatch(
    campaign: Campaign,
    todo: Sequence[RunSpec],
    out_dir: Path,
    jobs: int | None,
    finished: Callable[[RunSpec, dict[str, Any] | None, str | None], None],
) -> None:
    """Run ``todo`` on worker processes, at most ``jobs`` in flight, reporting each as it ends."""
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    queue = deque(todo)
    pool = _Pool(jobs)
    in_flight: dict[Future, RunSpec] = {}
    complete = False
    try:
        while queue or in_flight:
            # Only `jobs` runs are submitted at a time, so when a worker dies the runs it may
            # have taken down with it are the few in flight, not the whole queue.
            while queue and len(in_flight) < jobs:
                spec = queue.popleft()
                run_dir = out_dir / "runs" / spec.key
                run_dir.mkdir(parents=True, exist_ok=True)
                if spec.swaps:
                    future = pool.executor.submit(
                        execute_swapped,
                        str(campaign.scenario_path),
                        spec.seed,
                        spec.overrides,
                        spec.swaps,
                        str(run_dir),
                        campaign.services,
                        campaign.record,
                    )
                else:
                    future = pool.executor.submit(
                        _execute,
                        str(campaign.scenario_path),
                        spec.seed,
                        spec.overrides,
                        str(run_dir),
                        campaign.services,
                        campaign.record,
                    )
                in_flight[future] = spec
            ready, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            broken = False
            for future in sorted(ready, key=lambda f: in_flight[f].index):
                spec = in_flight.pop(future)
                try:
                    result, error = future.result()
                except BrokenProcessPool:
                    broken = True
                    result, error = None, "the worker process died during this run"
                if result is not None and result.get("reason") == INTERRUPTED_REASON:
                    raise KeyboardInterrupt
                finished(spec, result, error)
            if broken:
                for spec in sorted(in_flight.values(), key=lambda s: s.index):
                    finished(spec, None, "the worker process died during this run")
                in_flight.clear()
                pool.replace()
        complete = True
    finally:
        pool.close(finished=complete)
