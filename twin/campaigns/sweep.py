"""Running a campaign: expand it, skip what the output directory has finished, build the FMUs
once, dispatch the runs (local worker processes or a Dask cluster) and write the table::

    campaign.json    the campaign's hash and origin (a changed campaign is refused)
    progress.jsonl   one line per finished run, flushed and fsynced: what a resume skips
    runs/<run_key>/  each run's recording
    results.csv      one row per run, in run order, rewritten from progress.jsonl at the end
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from twin.campaigns.campaign import (
    Campaign,
    CampaignError,
    CampaignResult,
    Progress,
    RunSpec,
    campaign_hash,
    expand,
)
from twin.campaigns.dask_executor import dispatch_dask
from twin.campaigns.forked import dispatch_forked
from twin.campaigns.local_executor import _dispatch
from twin.campaigns.outlock import hold_out_dir
from twin.campaigns.progress import _prepare, _ProgressLog, read_progress
from twin.campaigns.table import FAILED, _row, write_table
from twin.fmu.build import ensure_built
from twin.scenario.load import load_scenario


def _build_fmus(scenario_path: Path) -> None:
    for decl in load_scenario(scenario_path).components:
        if decl.kind == "fmu" and not Path(decl.source).is_dir():  # a folder runs as it is
            ensure_built(Path(decl.source))


def run_campaign(
    campaign: Campaign,
    out_dir: str | Path,
    jobs: int | None = None,
    progress: Progress | None = None,
    *,
    restart: bool = False,
    retry_failed: bool = False,
    scheduler: str | None = None,
) -> CampaignResult:
    """Run every spec of a campaign that ``out_dir`` has not finished yet, then write the table.

    Parameters
    ----------
    campaign : Campaign
        From :func:`load_campaign`.
    out_dir : path-like
        Where progress, recordings and ``results.csv`` go; a directory holding a finished or
        interrupted run of the same campaign is resumed.
    jobs : int, optional
        Worker processes (default ``os.cpu_count()``, at most the number of runs to do).
    progress : callable, optional
        See :data:`Progress`.
    restart : bool
        Discard what ``out_dir`` holds (also another campaign's results) and start over.
    retry_failed : bool
        Run again the runs that raised (status ``failed``) in an earlier attempt.
    scheduler : str, optional
        Run on a Dask cluster instead of local worker processes: ``tcp://HOST:PORT`` of a
        running scheduler, or ``local-dask`` to start one here (``jobs`` workers); see
        :mod:`twin.campaigns.dask_executor`. The table and the resume are the same.

    Raises
    ------
    CampaignError
        When ``out_dir`` holds another campaign's results and ``restart`` is false.
    KeyboardInterrupt
        On Ctrl-C or from ``progress``, after stopping the workers; finished runs stay in
        ``progress.jsonl`` and the next call resumes from there.
    OutDirBusy
        Another process runs a campaign in ``out_dir`` (each holds its lock,
        :mod:`twin.campaigns.outlock`).
    """
    out_dir = Path(out_dir).resolve()
    try:
        with hold_out_dir(out_dir):
            return _run_locked(campaign, out_dir, jobs, progress, restart, retry_failed, scheduler)
    except OSError as exc:  # a full disk, a folder made read-only under us
        where = f" ({exc.filename})" if exc.filename else ""
        raise CampaignError(f"cannot write in {out_dir}: {exc.strerror or exc}{where}") from None


def _run_locked(
    campaign: Campaign,
    out_dir: Path,
    jobs: int | None,
    progress: Progress | None,
    restart: bool,
    retry_failed: bool,
    scheduler: str | None,
) -> CampaignResult:
    started = time.perf_counter()
    specs = expand(campaign)
    digest = campaign_hash(campaign, specs)
    _prepare(out_dir, campaign, digest, restart)
    progress_path = out_dir / "progress.jsonl"
    done = read_progress(progress_path, digest)
    if retry_failed:
        done = {k: v for k, v in done.items() if v.get("error") is None}
    todo = [s for s in specs if s.key not in done]
    parameters = campaign.parameters
    n_skipped = len(specs) - len(todo)
    if progress is not None:
        progress(n_skipped, len(specs), None)
    if todo:
        _build_fmus(campaign.scenario_path)
        log = _ProgressLog(progress_path)
        try:
            n_done = n_skipped

            def finished(spec: RunSpec, result: dict[str, Any] | None, error: str | None) -> None:
                nonlocal n_done
                entry = {
                    "campaign_hash": digest,
                    "run_key": spec.key,
                    "index": spec.index,
                    "seed": spec.seed,
                    "parameters": spec.parameters,
                    "result": result,
                    "error": error,
                }
                log.append(entry)
                done[spec.key] = entry
                n_done += 1
                if progress is not None:
                    progress(n_done, len(specs), _row(entry, parameters))

            if campaign.fork is not None and scheduler is None:
                dispatch_forked(campaign, todo, out_dir, jobs, finished)
            elif scheduler is None:
                _dispatch(campaign, todo, out_dir, jobs, finished)
            elif campaign.swaps or campaign.fork is not None:
                raise CampaignError("swap: and fork: campaigns run on the local executor only")
            else:
                dispatch_dask(
                    scheduler,
                    campaign.scenario_path,
                    campaign.services,
                    campaign.record,
                    todo,
                    out_dir,
                    jobs,
                    finished,
                )
        finally:
            log.close()
    rows = tuple(_row(done[s.key], parameters) for s in specs if s.key in done)
    table = out_dir / "results.csv"
    write_table(table, rows, parameters)
    return CampaignResult(
        out_dir=out_dir,
        table=table,
        parameters=parameters,
        rows=rows,
        n_runs=len(specs),
        n_failed=sum(1 for r in rows if r["status"] == FAILED),
        n_executed=len(todo),
        n_skipped=n_skipped,
        wall_time_s=time.perf_counter() - started,
    )
