"""Campaigns on a Dask distributed cluster: the same runs, the same table, no shared filesystem.

``twin sweep CAMPAIGN --scheduler tcp://HOST:PORT`` sends a campaign's runs to an existing
cluster; ``--scheduler local-dask`` starts one on this machine (one single-threaded worker process
per job). The workers need needle-twin installed (its code), not the campaign's files: the
scenario file and every file it names (the built FMUs, files given as parameters) travel as a
:class:`Bundle` of bytes, scattered once to every worker, which writes it to a temporary folder of
its own with the same relative layout, so paths in the scenario resolve as they do here. A run
writes its recording to a temporary folder; its bytes come back with the result and are written
under ``--out`` where the local executor would have put them, so ``results.csv`` is the local
executor's table (the wall-time columns and run ids aside, see
:data:`twin.campaigns.table.VOLATILE_COLUMNS`) and resume reads the same ``progress.jsonl``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.campaigns.worker import INTERRUPTED_REASON, _execute
from twin.core.errors import TwinError
from twin.fmu.build import ensure_built
from twin.scenario.load import load_scenario

LOCAL_DASK = "local-dask"
"""``--scheduler`` value that starts a local cluster for the campaign and stops it after."""
WORKER_DIED = "the worker process died during this run"
CONNECT_TIMEOUT_S = 30.0


class DaskError(TwinError):
    """The scheduler cannot be reached or a run cannot be shipped to it."""


@dataclass(frozen=True)
class Bundle:
    """A scenario and the files it needs, as bytes, with paths relative to a common root.

    ``digest`` (sha256 over paths and contents) names the bundle: a worker writes it out once.
    """

    digest: str
    scenario: str
    files: tuple[tuple[str, bytes], ...]

    @property
    def size_bytes(self) -> int:
        return sum(len(data) for _, data in self.files)


def _referenced_files(
    scenario_path: Path, overrides: Sequence[Mapping[str, Mapping[str, Any]]] = ()
) -> list[Path]:
    """The scenario, its FMUs, its calibration files, and any string parameter naming an existing
    file beside it, as loaded plain and with each of ``overrides`` (a ``--set`` or a grid value
    may reference a calibration file the scenario itself does not)."""
    base = scenario_path.parent
    found = [scenario_path]
    distinct = {repr(sorted((k, sorted(v.items())) for k, v in o.items())): o for o in overrides}
    for override in ({}, *distinct.values()):
        scenario = load_scenario(scenario_path, overrides=override)
        found += [c.path for c in scenario.calibrations]
        for decl in scenario.components:
            if decl.kind == "fmu":
                found.append(Path(decl.source))
            for value in decl.params.values():
                if isinstance(value, str) and value and ("/" in value or "." in value):
                    candidate = (base / value).resolve()
                    if candidate.is_file():
                        found.append(candidate)
    return list(dict.fromkeys(p.resolve() for p in found))


def make_bundle(
    scenario_path: str | Path, overrides: Sequence[Mapping[str, Mapping[str, Any]]] = ()
) -> Bundle:
    """Read a scenario and the files it references into a :class:`Bundle` (FMUs built first);
    ``overrides``: the runs' ``--set`` / grid overrides, whose calibration files ship too.

    Raises
    ------
    DaskError
        A referenced file cannot be read.
    """
    scenario_path = Path(scenario_path).resolve()
    for decl in load_scenario(scenario_path).components:
        if decl.kind == "fmu":
            ensure_built(Path(decl.source))
    paths = _referenced_files(scenario_path, overrides)
    root = Path(os.path.commonpath([str(p.parent) for p in paths]))
    files = []
    digest = hashlib.sha256()
    for path in paths:
        rel = path.relative_to(root).as_posix()
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise DaskError(f"cannot read {path} to ship it to the workers: {exc}") from None
        files.append((rel, data))
        digest.update(rel.encode() + b"\0" + hashlib.sha256(data).digest())
    return Bundle(digest.hexdigest(), scenario_path.relative_to(root).as_posix(), tuple(files))


_MATERIALIZED: dict[str, Path] = {}
"""Per worker process: bundle digest -> the folder it was written to."""


def materialize(bundle: Bundle, parent: str | Path | None = None) -> Path:
    """Write a bundle under a new temporary folder (once per process); return its scenario path."""
    root = _MATERIALIZED.get(bundle.digest)
    if root is None or not (root / bundle.scenario).is_file():
        root = Path(tempfile.mkdtemp(prefix=f"twin-bundle-{bundle.digest[:12]}-", dir=parent))
        for rel, data in bundle.files:
            target = root / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(f".{target.name}.tmp")
            tmp.write_bytes(data)
            os.replace(tmp, target)
        _MATERIALIZED[bundle.digest] = root
    return root / bundle.scenario


def execute_shipped(
    bundle: Bundle,
    seed: int,
    overrides: dict[str, dict[str, Any]],
    services: str,
    record: bool,
) -> tuple[dict[str, Any] | None, str | None, tuple[str, bytes] | None]:
    """Run one spec on a worker: ``(result, error, (recording file name, bytes) or None)``."""
    scenario = materialize(bundle)
    with tempfile.TemporaryDirectory(prefix="twin-run-") as tmp:
        result, error = _execute(str(scenario), seed, overrides, tmp, services, record)
        recording = None
        mcap = (result or {}).get("mcap")
        if mcap and Path(mcap).is_file():
            recording = (Path(mcap).name, Path(mcap).read_bytes())
    return result, error, recording


def _client(scheduler: str, jobs: int | None, n_runs: int) -> tuple[Any, Any]:
    from distributed import Client, LocalCluster

    if scheduler == LOCAL_DASK:
        workers = max(1, min(jobs or os.cpu_count() or 1, n_runs))
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
        return Client(cluster), cluster
    if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://", "ws://", "wss://")):
        raise DaskError(
            f"--scheduler: expected {LOCAL_DASK} or a scheduler address like "
            f"tcp://HOST:PORT, got {scheduler!r}"
        )
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S), None
    except OSError as exc:
        raise DaskError(
            f"--scheduler {scheduler}: no Dask scheduler answered within "
            f"{CONNECT_TIMEOUT_S:g} s ({exc})"
        ) from None


def dispatch_dask(
    scheduler: str,
    scenario_path: Path,
    services: str,
    record: bool,
    todo: Sequence[Any],
    out_dir: Path,
    jobs: int | None,
    finished: Callable[[Any, dict[str, Any] | None, str | None], None],
) -> None:
    """Run ``todo`` (:class:`twin.campaigns.campaign.RunSpec`) on the cluster, reporting each as it
    ends.

    At most ``jobs`` runs are in flight (default: the cluster's worker threads), so an interrupt
    or a lost worker concerns only those.
    """
    from distributed import as_completed
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    bundle = make_bundle(scenario_path, [spec.overrides for spec in todo])
    client, cluster = _client(scheduler, jobs, len(todo))
    futures: dict[Any, Any] = {}
    try:
        shipped = client.scatter(bundle, broadcast=True, hash=False)
        slots = max(1, jobs or sum(client.nthreads().values()) or 1)
        queue = list(todo)
        queue.reverse()
        pending = as_completed()

        def submit() -> None:
            spec = queue.pop()
            future = client.submit(
                execute_shipped,
                shipped,
                spec.seed,
                {k: dict(v) for k, v in spec.overrides.items()},
                services,
                record,
                key=f"twin-run-{spec.key}-{bundle.digest[:8]}-{os.getpid()}",
                pure=False,
            )
            futures[future] = spec
            pending.add(future)

        while queue and len(futures) < slots:
            submit()
        for future in pending:
            spec = futures.pop(future)
            recording = None
            try:
                result, error, recording = future.result()
            except (KilledWorker, FutureCancelledError):
                result, error = None, WORKER_DIED
            except Exception as exc:
                result, error = None, " ".join(f"{type(exc).__name__}: {exc}".split())[:500]
            if result is not None and result.get("reason") == INTERRUPTED_REASON:
                raise KeyboardInterrupt
            run_dir = out_dir / "runs" / spec.key
            run_dir.mkdir(parents=True, exist_ok=True)
            if result is not None and recording is not None:
                target = (run_dir / recording[0]).resolve()
                tmp = target.with_name(f".{target.name}.tmp")
                tmp.write_bytes(recording[1])
                os.replace(tmp, target)
                result = {**result, "mcap": str(target)}
            finished(spec, result, error)
            if queue:
                submit()
    finally:
        for future in futures:
            future.cancel()
        client.close()
        if cluster is not None:
            cluster.close()
