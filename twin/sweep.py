"""Campaigns: many seeded runs of one scenario over grids and random draws of its parameters.

A campaign file names a scenario, the parameters to vary (a grid: the cartesian product of value
lists; random draws: uniform, normal or choice, drawn from the campaign seed), the seeds to repeat
every point with, fixed overrides and the services mode. :func:`load_campaign` checks it the way
scenarios are checked (every problem with its line); :func:`expand` turns it into a deterministic
list of :class:`RunSpec`; :func:`run_campaign` builds the FMUs once, dispatches the runs to local
worker processes and writes, under the output directory::

    campaign.json    the campaign's hash and origin (a changed campaign is refused)
    progress.jsonl   one line per finished run, flushed and fsynced: what a resume skips
    runs/<run_key>/  each run's recording
    results.csv      one row per run, in run order, rewritten from progress.jsonl at the end
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.component import convert_parameter, stream_seed
from twin.errors import Problem, ScenarioError, TwinError
from twin.runner import SERVICE_MODES, RunOptions
from twin.scenario import Scenario, load_scenario, read_yaml_file

CAMPAIGN_KEYS = (
    "name",
    "description",
    "scenario",
    "seed",
    "seeds",
    "services",
    "record",
    "fixed",
    "grid",
    "random",
)
RANDOM_KEYS = ("draws", "parameters")
DISTRIBUTIONS = ("uniform", "normal", "choice")
DISTRIBUTION_FORMS = "{uniform: [low, high]}, {normal: [mean, std]} or {choice: [a, b, ...]}"
RESULT_COLUMNS = (
    "scenario",
    "status",
    "reason",
    "targeting_error_mm",
    "sim_time_s",
    "wall_time_s",
    "mcap",
    "run_id",
    "real_time_factor",
    "steps",
)
"""Scalar keys of ``RunResult.to_json()`` that every row has, in table order; any other scalar
key a run reports (``mean_angular_error_deg``) follows them."""
VOLATILE_COLUMNS = ("wall_time_s", "real_time_factor", "run_id")
"""Columns that differ between two runs of the same spec; every other column repeats exactly."""
FAILED = "failed"
"""Status of a run that raised instead of returning a result."""
INTERRUPTED_REASON = "interrupted (Ctrl-C)"
MAX_ERROR_CHARS = 500


class CampaignError(TwinError):
    """An output directory cannot take this campaign (it holds another one's results)."""


@dataclass(frozen=True)
class Distribution:
    """A random parameter: ``kind`` is ``uniform`` (low, high), ``normal`` (mean, std) or
    ``choice`` (the options)."""

    kind: str
    args: tuple[Any, ...]


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file.

    ``grid`` and ``random`` are ``(component.parameter, values or distribution)`` pairs in file
    order; ``fixed`` is ``{component: {parameter: value}}``; ``seeds`` the scenario seeds every
    point runs with. Values are already converted to each parameter's kind.
    """

    path: Path
    text: str
    name: str
    description: str
    scenario_path: Path
    scenario_text: str
    seed: int
    seeds: tuple[int, ...]
    services: str
    record: bool
    fixed: Mapping[str, Mapping[str, Any]]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    draws: int
    random: tuple[tuple[str, Distribution], ...]

    @property
    def parameters(self) -> tuple[str, ...]:
        """The varied ``component.parameter`` names, grid first: the table's parameter columns."""
        return tuple(k for k, _ in self.grid) + tuple(k for k, _ in self.random)


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: its place, its stable key, its seed and its overrides.

    ``key`` is ``<index>-<sha256 of (overrides, seed), 12 hex>``: the name of the run's folder
    and what a resume matches finished runs by.
    """

    index: int
    key: str
    seed: int
    point: tuple[tuple[str, Any], ...]
    overrides: Mapping[str, Mapping[str, Any]]

    @property
    def parameters(self) -> dict[str, Any]:
        return dict(self.point)


@dataclass(frozen=True)
class CampaignResult:
    """What :func:`run_campaign` produced.

    ``rows`` are the table's rows in run order (column name to value, ``None`` for an empty
    cell); ``n_executed`` counts the runs this call ran, ``n_skipped`` those a resume found done.
    """

    out_dir: Path
    table: Path
    parameters: tuple[str, ...]
    rows: tuple[dict[str, Any], ...]
    n_runs: int
    n_failed: int
    n_executed: int
    n_skipped: int
    wall_time_s: float

    def to_json(self) -> dict[str, Any]:
        return {
            "n_runs": self.n_runs,
            "n_failed": self.n_failed,
            "n_executed": self.n_executed,
            "n_skipped": self.n_skipped,
            "table": str(self.table),
            "wall_time_s": self.wall_time_s,
        }


@dataclass(frozen=True)
class PointSummary:
    """Targeting error over the runs of one parameter combination (mm; ``None`` without data)."""

    point: tuple[tuple[str, Any], ...]
    n: int
    n_completed: int
    mean_mm: float | None
    std_mm: float | None
    max_mm: float | None


Progress = Callable[[int, int, dict[str, Any] | None], None]
"""``progress(n_done, n_total, row)``: called once before dispatch (``row`` None) and after each
finished run with its table row. An exception it raises (``KeyboardInterrupt``) stops the
campaign as Ctrl-C does; the runs recorded so far stay recorded."""


# ----------------------------------------------------------------------------------- loading


def load_campaign(path: str | Path) -> Campaign:
    """Read and check a campaign file.

    The scenario is loaded (relative to the campaign file) to check that every varied and fixed
    ``component.parameter`` exists and that every grid value, choice, distribution bound and
    random draw fits the parameter; then once more with fixed overrides and one value of each
    varied parameter, so the components' own cross-checks run too.

    Raises
    ------
    ScenarioError
        With every problem found, each with its line in the campaign file.
    """
    path = Path(path)
    source = str(path)
    text, data, lines = read_yaml_file(path, "campaign")
    problems: list[Problem] = []

    def problem(message: str, *at: Any) -> None:
        problems.append(Problem(message, line=lines.get(*at)))

    if not isinstance(data, dict):
        kind = "an empty file" if data is None else type(data).__name__
        raise ScenarioError(
            source, [Problem(f"expected a mapping of campaign keys, got {kind}", line=1)]
        )
    for key in data:
        if key not in CAMPAIGN_KEYS:
            problem(f"unknown key '{key}' (expected one of: {', '.join(CAMPAIGN_KEYS)})", key)

    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        problem(f"'name' must be a non-empty string, got {name!r}", "name")
        name = path.stem
    description = data.get("description", "")
    if not isinstance(description, str):
        problem("'description' must be a string", "description")
        description = ""
    campaign_seed = data.get("seed", 0)
    if not _is_seed(campaign_seed):
        problem(f"'seed' must be a non-negative integer, got {campaign_seed!r}", "seed")
        campaign_seed = 0
    services = data.get("services", "inprocess")
    if services not in SERVICE_MODES:
        problem(
            f"'services' must be one of {', '.join(SERVICE_MODES)}, got {services!r}", "services"
        )
        services = "inprocess"
    record = data.get("record", True)
    if not isinstance(record, bool):
        problem(f"'record' must be true or false, got {record!r}", "record")
        record = True

    scenario = None
    scenario_path = path.parent
    if "scenario" not in data:
        problem("missing 'scenario' (the scenario file, relative to this campaign file)")
    elif not isinstance(data["scenario"], str):
        problem(f"'scenario' must be a path, got {data['scenario']!r}", "scenario")
    else:
        scenario_path = (path.parent / data["scenario"]).resolve()
        try:
            scenario = load_scenario(scenario_path)
        except ScenarioError as exc:
            details = "; ".join(p.render() for p in exc.problems)
            problem(f"scenario {exc.source} does not validate: {details}", "scenario")

    seeds = _seeds(data, scenario, problem)
    checker = _ParameterChecker(scenario, problem)
    grid = _grid(data.get("grid"), checker, problem)
    draws, randoms = _random(data.get("random"), checker, problem)
    fixed = _fixed(data.get("fixed"), checker, problem)

    varied: dict[str, str] = {}
    for section, keys in (("grid", [k for k, _ in grid]), ("random", [k for k, _ in randoms])):
        for key in keys:
            if key in varied:
                problem(f"{key} is varied by both {varied[key]} and {section}", section)
            varied[key] = section
    for comp, params in fixed.items():
        for param in params:
            key = f"{comp}.{param}"
            if key in varied:
                problem(f"{key} is both fixed and varied by {varied[key]}", "fixed", key)

    drawn: dict[str, list[Any]] = {}
    if randoms and not problems:
        for key, dist in randoms:
            drawn[key] = _draw(int(campaign_seed), key, dist, draws)
            for i, value in enumerate(drawn[key]):
                why = checker.convert(key, value)
                if isinstance(why, str):
                    at = ("random", "parameters", key)
                    problem(f"random: {key}: draw {i} gives {value!r}: {why}", *at)
                    break

    if scenario is not None and not problems:
        _check_points(scenario_path, fixed, grid, drawn, draws, problem)

    if problems:
        raise ScenarioError(source, problems)
    assert scenario is not None
    return Campaign(
        path=path.resolve(),
        text=text,
        name=name,
        description=description,
        scenario_path=scenario_path,
        scenario_text=scenario.text,
        seed=int(campaign_seed),
        seeds=seeds,
        services=services,
        record=record,
        fixed=fixed,
        grid=tuple(grid),
        draws=draws,
        random=tuple(randoms),
    )


def _is_seed(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _seeds(data: Mapping[str, Any], scenario: Scenario | None, problem: Any) -> tuple[int, ...]:
    expected = "expected a list of non-negative integers or {start: N, count: M}"
    raw = data.get("seeds")
    if raw is None:
        return (scenario.seed,) if scenario is not None else (0,)
    if isinstance(raw, dict):
        for key in raw:
            if key not in ("start", "count"):
                problem(f"seeds: unknown key '{key}' (expected: start, count)", "seeds", key)
        start, count = raw.get("start", 0), raw.get("count")
        if not _is_seed(start):
            problem(f"seeds.start: expected a non-negative integer, got {start!r}", "seeds")
            return (0,)
        if not _is_seed(count) or count == 0:
            problem(f"seeds.count: expected a positive integer, got {count!r}", "seeds")
            return (0,)
        return tuple(range(start, start + count))
    if not isinstance(raw, list) or not raw:
        problem(f"seeds: {expected}, got {raw!r}", "seeds")
        return (0,)
    out: list[int] = []
    for i, seed in enumerate(raw):
        if not _is_seed(seed):
            problem(f"seeds: {expected}, got {seed!r}", "seeds", i)
        elif seed in out:
            problem(f"seeds: seed {seed} is listed twice", "seeds", i)
        else:
            out.append(seed)
    return tuple(out) or (0,)


class _ParameterChecker:
    """Resolves ``component.parameter`` names against the scenario and converts values."""

    def __init__(self, scenario: Scenario | None, problem: Any):
        self.scenario = scenario
        self.problem = problem

    def known(self, key: Any, *at: Any) -> bool:
        """Whether ``key`` names a parameter of the scenario (a problem is reported if not)."""
        if not isinstance(key, str) or key.count(".") != 1 or not all(key.split(".")):
            self.problem(f"expected 'component.parameter', got {key!r}", *at)
            return False
        if self.scenario is None:
            return False
        comp, param = key.split(".")
        decl = next((d for d in self.scenario.components if d.name == comp), None)
        if decl is None:
            names = ", ".join(d.name for d in self.scenario.components)
            self.problem(
                f"{key}: the scenario has no component '{comp}' (components: {names})", *at
            )
            return False
        if decl.interface.parameter(param) is None:
            names = ", ".join(p.name for p in decl.interface.parameters) or "none"
            self.problem(f"{key}: {comp} has no parameter '{param}' (parameters: {names})", *at)
            return False
        return True

    def convert(self, key: str, value: Any) -> Any:
        """The converted value, or a string saying why it does not fit."""
        assert self.scenario is not None
        comp, param = key.split(".")
        spec = self.scenario.component(comp).interface.parameter(param)
        assert spec is not None
        try:
            return _Converted(convert_parameter(spec, value))
        except (TypeError, ValueError) as exc:
            return str(exc)

    def values(self, key: str, values: list[Any], *at: Any) -> tuple[Any, ...] | None:
        out = []
        for i, value in enumerate(values):
            converted = self.convert(key, value)
            if isinstance(converted, str):
                self.problem(f"{key}: {converted}", *at, i)
                return None
            out.append(converted.value)
        return tuple(out)


@dataclass(frozen=True)
class _Converted:
    value: Any


def _grid(raw: Any, checker: _ParameterChecker, problem: Any) -> list[tuple[str, tuple]]:
    if raw is None:
        return []
    if not isinstance(raw, dict) or not raw:
        problem("'grid' must be a mapping of component.parameter: [values]", "grid")
        return []
    out = []
    for key, values in raw.items():
        at = ("grid", key)
        if not isinstance(values, list) or not values:
            problem(f"grid: {key}: expected a non-empty list of values, got {values!r}", *at)
            continue
        if not checker.known(key, *at):
            continue
        converted = checker.values(key, values, *at)
        if converted is None:
            continue
        if len(set(map(_canonical, converted))) != len(converted):
            problem(f"grid: {key}: a value is listed twice in {values!r}", *at)
            continue
        out.append((key, converted))
    return out


def _random(
    raw: Any, checker: _ParameterChecker, problem: Any
) -> tuple[int, list[tuple[str, Distribution]]]:
    if raw is None:
        return 1, []
    if not isinstance(raw, dict):
        problem("'random' must be a mapping {draws: N, parameters: {...}}", "random")
        return 1, []
    for key in raw:
        if key not in RANDOM_KEYS:
            problem(f"random: unknown key '{key}' (expected: {', '.join(RANDOM_KEYS)})", "random")
    given: Any = raw.get("draws")
    draws = 1
    if _is_seed(given) and given > 0:
        draws = given
    else:
        problem(f"random.draws: expected a positive integer, got {given!r}", "random", "draws")
    params = raw.get("parameters")
    if not isinstance(params, dict) or not params:
        problem(
            "random.parameters: expected a mapping of component.parameter: distribution",
            "random",
            "parameters",
        )
        return draws, []
    out = []
    for key, spec in params.items():
        at = ("random", "parameters", key)
        dist = _distribution(key, spec, problem, at)
        if dist is None or not checker.known(key, *at):
            continue
        bounds = dist.args if dist.kind != "normal" else dist.args[:1]
        converted = checker.values(key, list(bounds), *at)
        if converted is None:
            continue
        if dist.kind == "choice":
            dist = Distribution("choice", converted)
        out.append((key, dist))
    return draws, out


def _distribution(key: str, spec: Any, problem: Any, at: tuple) -> Distribution | None:
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        problem(f"random: {key}: expected {DISTRIBUTION_FORMS}, got {spec!r}", *at)
        return None
    kind, args = next(iter(spec.items()))
    if kind == "choice":
        if not isinstance(args, list) or not args:
            problem(f"random: {key}: choice needs a non-empty list of options", *at)
            return None
        return Distribution(kind, tuple(args))
    if (
        not isinstance(args, list)
        or len(args) != 2
        or not all(isinstance(a, int | float) and not isinstance(a, bool) for a in args)
    ):
        what = "[low, high]" if kind == "uniform" else "[mean, std]"
        problem(f"random: {key}: {kind} expects two numbers {what}, got {args!r}", *at)
        return None
    a, b = float(args[0]), float(args[1])
    if kind == "uniform" and not a < b:
        problem(f"random: {key}: uniform expects low < high, got [{a:g}, {b:g}]", *at)
        return None
    if kind == "normal" and b < 0:
        problem(f"random: {key}: normal expects std >= 0, got {b:g}", *at)
        return None
    return Distribution(kind, (a, b))


def _fixed(raw: Any, checker: _ParameterChecker, problem: Any) -> dict[str, dict[str, Any]]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        problem("'fixed' must be a mapping of component.parameter: value", "fixed")
        return {}
    out: dict[str, dict[str, Any]] = {}
    for key, value in raw.items():
        at = ("fixed", key)
        if not checker.known(key, *at):
            continue
        converted = checker.convert(key, value)
        if isinstance(converted, str):
            problem(f"fixed: {key}: {converted}", *at)
            continue
        comp, param = key.split(".")
        out.setdefault(comp, {})[param] = converted.value
    return out


def _check_points(
    scenario_path: Path,
    fixed: Mapping[str, Mapping[str, Any]],
    grid: Sequence[tuple[str, tuple[Any, ...]]],
    drawn: Mapping[str, Sequence[Any]],
    draws: int,
    problem: Any,
) -> None:
    """Load the scenario with every grid value and every draw (the other parameters at their
    first value), so the components' own cross-checks see each value once (about 5 ms a load)."""
    base = {k: values[0] for k, values in grid}
    base.update({k: values[0] for k, values in drawn.items()})
    trials: list[tuple[dict[str, Any], str, tuple[Any, ...]]] = []
    if grid:
        trials.append((base, f"{grid[0][0]}={grid[0][1][0]!r}", ("grid", grid[0][0], 0)))
    elif drawn:
        trials.append((base, "draw 0", ("random", "parameters", next(iter(drawn)))))
    else:
        trials.append((base, "the fixed values", ("fixed",)))
    for key, values in grid:
        trials += [
            ({**base, key: v}, f"{key}={v!r}", ("grid", key, i)) for i, v in enumerate(values)
        ][1:]
    for d in range(1, draws):
        point = {**base, **{k: values[d] for k, values in drawn.items()}}
        trials.append((point, f"draw {d}", ("random", "parameters", next(iter(drawn)))))
    seen: set[str] = set()
    for point, label, at in trials:
        try:
            load_scenario(scenario_path, overrides=_overrides(fixed, point))
        except ScenarioError as exc:
            for p in exc.problems:
                if p.message not in seen:
                    seen.add(p.message)
                    problem(f"with {label}, the scenario rejects the overrides: {p.message}", *at)


def _draw(campaign_seed: int, key: str, dist: Distribution, n: int) -> list[Any]:
    """``n`` draws of one parameter; each parameter has its own stream (campaign seed plus a
    digest of its name), so adding a parameter leaves the others' draws unchanged."""
    rng = np.random.default_rng(stream_seed(campaign_seed, key))
    if dist.kind == "uniform":
        return [float(v) for v in rng.uniform(dist.args[0], dist.args[1], size=n)]
    if dist.kind == "normal":
        return [float(v) for v in rng.normal(dist.args[0], dist.args[1], size=n)]
    return [dist.args[int(i)] for i in rng.integers(0, len(dist.args), size=n)]


# ----------------------------------------------------------------------------------- expansion


def _overrides(
    fixed: Mapping[str, Mapping[str, Any]], point: Mapping[str, Any]
) -> dict[str, dict[str, Any]]:
    out = {comp: dict(params) for comp, params in fixed.items()}
    for key, value in point.items():
        comp, param = key.split(".")
        out.setdefault(comp, {})[param] = value
    return out


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def run_key(index: int, overrides: Mapping[str, Mapping[str, Any]], seed: int) -> str:
    """``<index, 4 digits>-<first 12 hex of sha256 over (overrides, seed)>``."""
    digest = hashlib.sha256(_canonical({"overrides": overrides, "seed": seed}).encode())
    return f"{index:04d}-{digest.hexdigest()[:12]}"


def expand(campaign: Campaign) -> list[RunSpec]:
    """Every run of a campaign, in its deterministic order.

    Grid points (the product of the grid's lists, first parameter slowest) times random draws
    (draw ``i`` takes the ``i``-th value of each random parameter, the same for every grid point)
    times seeds (fastest).
    """
    grid_keys = [k for k, _ in campaign.grid]
    drawn = [_draw(campaign.seed, k, d, campaign.draws) for k, d in campaign.random]
    specs: list[RunSpec] = []
    for grid_values in itertools.product(*(values for _, values in campaign.grid)):
        for d in range(campaign.draws):
            point = list(zip(grid_keys, grid_values, strict=True))
            point += [(k, values[d]) for (k, _), values in zip(campaign.random, drawn, strict=True)]
            overrides = _overrides(campaign.fixed, dict(point))
            for seed in campaign.seeds:
                index = len(specs)
                specs.append(
                    RunSpec(index, run_key(index, overrides, seed), seed, tuple(point), overrides)
                )
    return specs


def campaign_hash(campaign: Campaign, specs: Sequence[RunSpec] | None = None) -> str:
    """SHA-256 over what decides a campaign's results: the scenario text, the services and
    record modes, and every run's key, seed and overrides (not the file's comments or layout)."""
    specs = expand(campaign) if specs is None else specs
    content = {
        "scenario_text": campaign.scenario_text,
        "services": campaign.services,
        "record": campaign.record,
        "runs": [[s.key, s.seed, s.overrides] for s in specs],
    }
    return hashlib.sha256(_canonical(content).encode()).hexdigest()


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
    from twin.runner import run_scenario

    options = RunOptions(
        seed=seed, overrides=overrides, out_dir=Path(out_dir), services=services, record=record
    )
    try:
        return run_scenario(scenario_path, options).to_json(), None
    except Exception as exc:
        return None, _one_line(exc)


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


def _build_fmus(scenario_path: Path) -> None:
    from twin.fmubuild import ensure_built

    for decl in load_scenario(scenario_path).components:
        if decl.kind == "fmu":
            ensure_built(Path(decl.source))


def _prepare(out_dir: Path, campaign: Campaign, digest: str, restart: bool) -> None:
    manifest = out_dir / "campaign.json"
    if manifest.exists():
        try:
            old = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            old = {}
        if old.get("campaign_hash") != digest and not restart:
            raise CampaignError(
                f"{out_dir} holds results of another campaign ({old.get('campaign', '?')}, hash "
                f"{str(old.get('campaign_hash', '?'))[:12]}); {campaign.path} now expands to "
                f"hash {digest[:12]}. Use another --out, or --restart to discard those results"
            )
    elif (out_dir / "progress.jsonl").exists() and not restart:
        raise CampaignError(
            f"{out_dir} has a progress.jsonl but no campaign.json; use another --out, or "
            "--restart to discard it"
        )
    if restart:
        for name in ("progress.jsonl", "results.csv"):
            (out_dir / name).unlink(missing_ok=True)
        shutil.rmtree(out_dir / "runs", ignore_errors=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_atomic(
        manifest,
        json.dumps(
            {
                "campaign_hash": digest,
                "campaign": str(campaign.path),
                "name": campaign.name,
                "scenario": str(campaign.scenario_path),
            },
            indent=2,
        )
        + "\n",
    )


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def read_progress(path: Path, digest: str) -> dict[str, dict[str, Any]]:
    """Finished runs of ``progress.jsonl`` by run key (the last line of a key wins).

    Lines of another campaign hash and a torn last line (the process was killed while writing
    it) are ignored.
    """
    done: dict[str, dict[str, Any]] = {}
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return done
    for line in text.splitlines():
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        if isinstance(entry, dict) and entry.get("campaign_hash") == digest:
            done[str(entry.get("run_key"))] = entry
    return done


class _ProgressLog:
    """Appends one JSON line per finished run and forces it to disk before going on."""

    def __init__(self, path: Path):
        self.path = path
        self._drop_torn_tail()
        self.file = path.open("a", encoding="utf-8")

    def _drop_torn_tail(self) -> None:
        # A line cut short by a kill would swallow the next line appended after it.
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with self.path.open("r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)

    def append(self, entry: Mapping[str, Any]) -> None:
        self.file.write(json.dumps(entry, allow_nan=False) + "\n")
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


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
        :mod:`twin.sweep_dask`. The table and the resume are the same.

    Raises
    ------
    CampaignError
        When ``out_dir`` holds another campaign's results and ``restart`` is false.
    KeyboardInterrupt
        On Ctrl-C or from ``progress``, after stopping the workers; finished runs stay in
        ``progress.jsonl`` and the next call resumes from there.
    """
    started = time.perf_counter()
    out_dir = Path(out_dir).resolve()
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

            if scheduler is None:
                _dispatch(campaign, todo, out_dir, jobs, finished)
            else:
                from twin.sweep_dask import dispatch_dask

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


# ----------------------------------------------------------------------------------- the table


def _row(entry: Mapping[str, Any], parameters: Sequence[str]) -> dict[str, Any]:
    """A table row from one progress entry."""
    row: dict[str, Any] = {"run_key": entry["run_key"], "seed": entry["seed"]}
    values = entry.get("parameters") or {}
    row.update({p: values.get(p) for p in parameters})
    result = entry.get("result")
    if result is None:
        row.update(dict.fromkeys(RESULT_COLUMNS))
        row["status"] = FAILED
        row["reason"] = entry.get("error")
    else:
        for key, value in result.items():
            if key != "seed" and not isinstance(value, dict | list):
                row[key] = value
        if result.get("oracle_connections"):  # an ablation says so in every row (twin.truth)
            row["oracle_connections"] = "; ".join(result["oracle_connections"])
        for key in RESULT_COLUMNS:
            row.setdefault(key, None)
        for key, value in (result.get("metrics") or {}).items():
            row[f"metrics.{key}"] = value
    row["error"] = entry.get("error")
    return row


def table_columns(rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> list[str]:
    """Key, seed, parameters, the fixed result columns, other scalars, metrics, error."""
    head = ["run_key", "seed", *parameters, *RESULT_COLUMNS]
    extra: list[str] = []
    metrics: list[str] = []
    for row in rows:
        for key in row:
            if key in head or key == "error":
                continue
            target = metrics if key.startswith("metrics.") else extra
            if key not in target:
                target.append(key)
    return [*head, *extra, *metrics, "error"]


def write_table(path: Path, rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> None:
    """``results.csv`` (written to a temporary name, then moved into place); empty cell = None."""
    columns = table_columns(rows, parameters)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow(["" if row.get(c) is None else row[c] for c in columns])
    os.replace(tmp, path)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or value in (None, ""):
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def summarize(
    rows: Sequence[Mapping[str, Any]], parameters: Sequence[str] | None = None
) -> list[PointSummary]:
    """Targeting error per parameter combination, in the order combinations first appear.

    ``parameters`` defaults to the rows' ``component.parameter`` columns (names with a dot that
    are not ``metrics.*``). Rows may come from :class:`CampaignResult` or from ``results.csv``.
    The standard deviation is the sample one (``None`` for a single value).
    """
    if parameters is None:
        parameters = [
            k for k in (rows[0] if rows else {}) if "." in k and not k.startswith("metrics.")
        ]
    groups: dict[tuple[str, ...], tuple[tuple[tuple[str, Any], ...], list[Mapping]]] = {}
    for row in rows:
        point = tuple((p, row.get(p)) for p in parameters)
        key = tuple(_canonical(v) for _, v in point)
        groups.setdefault(key, (point, []))[1].append(row)
    out = []
    for point, members in groups.values():
        errors = [
            e for e in (_number(r.get("targeting_error_mm")) for r in members) if e is not None
        ]
        out.append(
            PointSummary(
                point=point,
                n=len(members),
                n_completed=sum(1 for r in members if r.get("status") == "completed"),
                mean_mm=statistics.fmean(errors) if errors else None,
                std_mm=statistics.stdev(errors) if len(errors) > 1 else None,
                max_mm=max(errors) if errors else None,
            )
        )
    return out
