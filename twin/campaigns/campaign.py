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

This module holds the campaign file and its expansion into runs; running it is
:mod:`twin.campaigns.sweep`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.campaigns.swaps import check_fork, check_forked_parameters, check_swaps
from twin.core.component import convert_parameter, stream_seed
from twin.core.errors import Problem, ScenarioError, TwinError
from twin.core.limits import MAX_DRAWS, MAX_RUNS
from twin.core.yamlfile import read_yaml_file
from twin.runner.run import SERVICE_MODES
from twin.scenario.load import load_scenario, scenario_loader
from twin.scenario.model import Scenario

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
    "swap",
    "fork",
)
RANDOM_KEYS = ("draws", "parameters")
DISTRIBUTIONS = ("uniform", "normal", "choice")
DISTRIBUTION_FORMS = "{uniform: [low, high]}, {normal: [mean, std]} or {choice: [a, b, ...]}"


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
    swaps: tuple[tuple[str, tuple[Any, ...]], ...] = ()  # campaigns.swaps.SwapChoice per target
    fork: str | None = None  # fork.at: every run forks from its seed's shared prefix

    @property
    def parameters(self) -> tuple[str, ...]:
        """The varied names, swaps first (``swap.<component>``), then the grid's and the random
        ``component.parameter``: the table's parameter columns."""
        swaps = tuple(f"swap.{target}" for target, _ in self.swaps)
        return swaps + tuple(k for k, _ in self.grid) + tuple(k for k, _ in self.random)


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
    swaps: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """``{component: {"label", "class", "parameters"}}`` of a ``swap:`` campaign."""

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
    swaps = check_swaps(data.get("swap"), scenario, problem)
    fork_at = check_fork(data.get("fork"), scenario, problem)
    if fork_at is not None:
        check_forked_parameters([k for k, _ in grid] + [k for k, _ in randoms], swaps, problem)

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

    n_runs = math.prod(len(values) for _, values in grid) * draws * len(seeds)
    if n_runs > MAX_RUNS:
        problem(
            f"the campaign expands to {n_runs:,} runs (grid points x draws x seeds); the limit "
            f"is {MAX_RUNS:,}"
        )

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
        swaps=swaps,
        fork=fork_at,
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
        if count > MAX_RUNS:
            problem(
                f"seeds.count: expected at most {MAX_RUNS:,} (the limit), got {count:,}", "seeds"
            )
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
        # the component is up to the first dot, as for --set (an FMU's parameters are dotted:
        # torsion.asymmetric.left_deg)
        if not isinstance(key, str) or not all(key.partition(".")[::2]):
            self.problem(f"expected 'component.parameter', got {key!r}", *at)
            return False
        if self.scenario is None:
            return False
        comp, _, param = key.partition(".")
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
        comp, _, param = key.partition(".")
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
    if _is_seed(given) and given > MAX_DRAWS:
        problem(
            f"random.draws: expected at most {MAX_DRAWS:,} (the limit), got {given:,}",
            "random",
            "draws",
        )
    elif _is_seed(given) and given > 0:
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
        comp, _, param = key.partition(".")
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
    """Check the scenario with every grid value and every draw (the other parameters at their
    first value), so the components' own cross-checks see each value once (the file is parsed
    once; each check costs about 3 ms)."""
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
    load = scenario_loader(scenario_path)
    for point, label, at in trials:
        try:
            load(_overrides(fixed, point))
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
        comp, _, param = key.partition(".")
        out.setdefault(comp, {})[param] = value
    return out


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def run_key(
    index: int,
    overrides: Mapping[str, Mapping[str, Any]],
    seed: int,
    swaps: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """``<index, 4 digits>-<first 12 hex of sha256 over (overrides, seed[, swaps])>``."""
    content: dict[str, Any] = {"overrides": overrides, "seed": seed}
    if swaps:
        content["swaps"] = swaps
    digest = hashlib.sha256(_canonical(content).encode())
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
    swap_targets = [target for target, _ in campaign.swaps]
    for choices in itertools.product(*(options for _, options in campaign.swaps)):
        swaps = {t: c.to_mapping() for t, c in zip(swap_targets, choices, strict=True)}
        swap_point = [(f"swap.{t}", c.label) for t, c in zip(swap_targets, choices, strict=True)]
        for grid_values in itertools.product(*(values for _, values in campaign.grid)):
            for d in range(campaign.draws):
                point = list(zip(grid_keys, grid_values, strict=True))
                point += [
                    (k, values[d]) for (k, _), values in zip(campaign.random, drawn, strict=True)
                ]
                overrides = _overrides(campaign.fixed, dict(point))
                for seed in campaign.seeds:
                    index = len(specs)
                    key = run_key(index, overrides, seed, swaps)
                    specs.append(
                        RunSpec(index, key, seed, tuple(swap_point + point), overrides, swaps)
                    )
    return specs


def campaign_hash(campaign: Campaign, specs: Sequence[RunSpec] | None = None) -> str:
    """SHA-256 over what decides a campaign's results: the scenario text, the services and
    record modes, and every run's key, seed and overrides (not the file's comments or layout)."""
    specs = expand(campaign) if specs is None else specs
    content: dict[str, Any] = {
        "scenario_text": campaign.scenario_text,
        "services": campaign.services,
        "record": campaign.record,
        "runs": [[s.key, s.seed, s.overrides] for s in specs],
    }
    if campaign.fork is not None:
        content["fork"] = campaign.fork
    return hashlib.sha256(_canonical(content).encode()).hexdigest()
