"""Scenario files: YAML in, a validated :class:`Scenario` out, or one error listing every problem.

Every problem names its line in the file and, where it concerns a port, the ``component.port``.
Paths inside a scenario resolve relative to the scenario file.
"""

from __future__ import annotations

import re
import string
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from twin.bus.security import BUS_KEYS, check_bus_block
from twin.core.component import Interface, load_class, resolve_parameters
from twin.core.errors import Problem, ScenarioError, TwinError
from twin.core.limits import MAX_DURATION_NS, MIN_PERIOD_NS, describe_ns
from twin.core.timebase import parse_duration
from twin.core.truth import SCENARIO_KEYS as FIREWALL_KEYS
from twin.core.truth import check_firewall, resolve_firewall
from twin.core.yamlfile import _Lines, decode_text, parse_yaml, read_yaml_file
from twin.fmu.wrapper import FmuComponent, check_runnable
from twin.hardware.realtime import check_realtime
from twin.hardware.sources import check_source
from twin.scenario.calibrated import CalibrationFile, resolve_calibrated
from twin.scenario.checkpoints import check_policy
from twin.scenario.graph import bus_problem, find_loop, ports_compatible, topological_order
from twin.scenario.model import ComponentDecl, Connection, PhaseDecl, Scenario, SignalCondition

NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
SCENARIO_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")
RECORD_FIELDS = ("name", "seed", "run_id")
RECORD_SPEC_RE = re.compile(r"^0?[0-9]?d?$")
CONNECTION_RE = re.compile(
    r"^\s*([A-Za-z_][\w]*)\.([A-Za-z_][\w]*)\s*->\s*([A-Za-z_][\w]*)\.([A-Za-z_][\w]*)\s*$"
)
TOP_LEVEL_KEYS = (
    "name",
    "description",
    "duration",
    "seed",
    "components",
    "services",
    "connections",
    "phases",
    "record",
    "bus",
    "realtime",
    "checkpoints",
)
COMPONENT_KEYS = (
    "class",
    "fmu",
    "period",
    "offset",
    "parameters",
    "description",
    "source",
    "hardware",
    "replay",
    *FIREWALL_KEYS,
)
DEFAULT_DEADLINE_NS = parse_duration("5 s")
CONDITION_RE = re.compile(
    r"^\s*([A-Za-z_]\w*)\.([A-Za-z_]\w*)\s*(>=|<=|==|>|<)\s*([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*$"
)


def _describe_fmu(path: Path) -> Interface:
    if path.exists():
        check_runnable(path)  # a model description alone, or a folder without the binary
        return FmuComponent.describe({"fmu": str(path)})
    # fmus/build/<name>.fmu that is not built yet: its interface is in the sources.
    source = path.parent.parent / path.stem / "modelDescription.xml"
    if path.parent.name == "build" and source.exists():
        return FmuComponent.describe({"fmu": str(source)})
    raise TwinError(
        f"FMU not found: {path} (expected a built .fmu file, or FMU sources with a "
        f"modelDescription.xml in {source.parent}/ to build it from)"
    )


def _parse_value(text: str) -> Any:
    """A ``--set`` value read as YAML (``1e-3`` is a number, as in scenario files); what does
    not parse stays the string it is."""
    try:
        data, _ = parse_yaml(text, "--set")
    except ScenarioError:
        return text
    return data


def parse_overrides(items: list[str]) -> dict[str, dict[str, Any]]:
    """``["tracker.noise_std_mm=0"]`` -> ``{"tracker": {"noise_std_mm": 0}}``."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        comp, dot, param = key.strip().partition(".")
        if not sep or not dot or not comp or not param:
            raise TwinError(f"--set: expected component.parameter=value, got {item!r}")
        out.setdefault(comp, {})[param] = _parse_value(value)
    return out


def load_scenario(
    path: str | Path,
    *,
    seed: int | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> Scenario:
    """Read, check and resolve a scenario file.

    Parameters
    ----------
    path : path-like
        The scenario YAML.
    seed : int, optional
        Replaces the file's ``seed``.
    overrides : mapping, optional
        ``{component: {parameter: value}}`` applied over the file's parameters (``--set``).

    Raises
    ------
    ScenarioError
        With every problem found, each with its line and ``component.port`` where it applies.
    """
    path = Path(path)
    text, data, lines = read_yaml_file(path, "scenario")
    return _validate(path, text, data, lines, seed=seed, overrides=overrides or {})


def scenario_loader(path: str | Path) -> Callable[[Mapping[str, Mapping[str, Any]]], Scenario]:
    """Read and parse a scenario file once; the function returned validates it with the
    overrides it is given, as :func:`load_scenario` would (a campaign checks each of its points
    so, at a quarter of the cost of a load: most of a load is parsing the YAML)."""
    path = Path(path)
    text, data, lines = read_yaml_file(path, "scenario")

    def load(overrides: Mapping[str, Mapping[str, Any]]) -> Scenario:
        return _validate(path, text, data, lines, seed=None, overrides=overrides)

    return load


def load_scenario_text(
    text: str,
    path: str | Path,
    *,
    seed: int | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    calibrations: Mapping[Path, str] | None = None,
) -> Scenario:
    """Like :func:`load_scenario` for scenario text that is not (or no longer) in ``path``,
    e.g. the one a recording carries; its paths resolve relative to ``path``.
    ``calibrations``: calibration file texts by resolved path (the recording's), read instead
    of the files."""
    path = Path(path)
    text = decode_text(text.encode("utf-8", "surrogatepass"), str(path), "scenario")
    data, lines = parse_yaml(text, str(path))
    return _validate(
        path, text, data, lines, seed=seed, overrides=overrides or {}, recorded=calibrations
    )


def _validate(
    path: Path,
    text: str,
    data: Any,
    lines: _Lines,
    *,
    seed: int | None,
    overrides: Mapping[str, Mapping[str, Any]],
    recorded: Mapping[Path, str] | None = None,
) -> Scenario:
    source = str(path)
    problems: list[Problem] = []

    def problem(message: str, *at: Any, where: str | None = None) -> None:
        problems.append(Problem(message, line=lines.get(*at), where=where))

    if not isinstance(data, dict):
        kind = "an empty file" if data is None else type(data).__name__
        raise ScenarioError(
            source, [Problem(f"expected a mapping of scenario keys, got {kind}", line=1)]
        )
    for key in data:
        if key not in TOP_LEVEL_KEYS:
            problem(f"unknown key '{key}' (expected one of: {', '.join(TOP_LEVEL_KEYS)})", key)

    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        problem(f"'name' must be a non-empty string, got {name!r}", "name")
        name = path.stem
    elif not SCENARIO_NAME_RE.match(name):
        problem(
            f"'name' goes into file names: expected letters, digits, '.', '_' and '-' "
            f"(starting with a letter or digit, at most 100), got {name!r}",
            "name",
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        problem("'description' must be a string", "description")
        description = ""

    duration_ns = 0
    if "duration" not in data:
        problem("missing 'duration' (e.g. 'duration: 30 s')")
    else:
        try:
            duration_ns = parse_duration(data["duration"])
            if duration_ns <= 0:
                problem("'duration' must be positive", "duration")
            elif duration_ns > MAX_DURATION_NS:
                problem(
                    f"'duration' must be at most {describe_ns(MAX_DURATION_NS)}, got "
                    f"{describe_ns(duration_ns)}",
                    "duration",
                )
                duration_ns = 0
        except ValueError as exc:
            problem(f"duration: {exc}", "duration")

    run_seed = data.get("seed", 0)
    if seed is not None:
        run_seed = seed
    if isinstance(run_seed, bool) or not isinstance(run_seed, int) or run_seed < 0:
        problem(f"'seed' must be a non-negative integer, got {run_seed!r}", "seed")
        run_seed = 0

    decls: list[ComponentDecl] = []
    declared: set[str] = set()
    calibrations: dict[Path, CalibrationFile] = {}
    for section, host in (("components", "master"), ("services", "service")):
        block = data.get(section, {})
        if block is None:
            block = {}
        if not isinstance(block, dict):
            problem(f"'{section}' must be a mapping of name: spec", section)
            continue
        for comp_name, spec in block.items():
            declared.add(str(comp_name))
            decl = _component(
                path, section, host, comp_name, spec, overrides, problem, calibrations, recorded
            )
            if decl is not None and not _fits_duration(decl, duration_ns, section, problem):
                decl = None
            if decl is not None:
                if any(d.name == decl.name for d in decls):
                    problem(f"component '{comp_name}' is declared twice", section, comp_name)
                else:
                    decls.append(decl)
    if not decls and not problems:
        problem("the scenario declares no components")
    known = {d.name: d for d in decls}
    for comp_name in overrides:
        if comp_name not in declared:
            problems.append(
                Problem(f"--set names unknown component '{comp_name}'", where=comp_name)
            )

    connections = _connections(data.get("connections", []), known, declared, problem, lines)
    loop = find_loop([d.name for d in decls], connections)
    if loop is not None:
        chain = " -> ".join(f"{e.src}.{e.src_port} -> {e.dst}.{e.dst_port}" for e in loop)
        problems.append(
            Problem(
                f"connections form a loop with no delay: {chain} ; add `delay:` to one of them",
                line=loop[0].line,
            )
        )

    phases = _phases(data.get("phases"), known, declared, problem)
    raw_phases = data.get("phases")
    phase_lines = [lines.get("phases", i) for i in range(len(phases))] if raw_phases else []
    truth_timed: list[str] = []
    oracle_connections = check_firewall(
        {d.name: d.firewall for d in decls},
        connections,
        phases,
        problems,
        Problem,
        phase_lines,
        truth_timed,
    )

    record = data.get("record", {}) or {}
    record_path = "runs/{name}-{seed}.mcap"
    if not isinstance(record, dict):
        problem("'record' must be a mapping such as {path: 'runs/{name}-{seed}.mcap'}", "record")
    else:
        for key in record:
            if key != "path":
                problem(f"record: unknown key '{key}' (expected: path)", "record", key)
        record_path = record.get("path", record_path)
        if not isinstance(record_path, str) or not record_path.endswith(".mcap"):
            problem(
                f"record.path must be a string ending in .mcap, got {record_path!r}",
                "record",
                "path",
            )
            record_path = "runs/{name}-{seed}.mcap"
        else:
            why = check_record_template(record_path)
            if why:
                problem(f"record.path {record_path!r}: {why}", "record", "path")
                record_path = "runs/{name}-{seed}.mcap"

    deadline_ns = DEFAULT_DEADLINE_NS
    bus_security = None
    bus = data.get("bus", {}) or {}
    if not isinstance(bus, dict):
        problem("'bus' must be a mapping such as {deadline: 5 s}", "bus")
    else:
        for key in bus:
            if key not in BUS_KEYS:
                problem(f"bus: unknown key '{key}' (expected: {', '.join(BUS_KEYS)})", "bus", key)
        bus_security = check_bus_block(bus, path, problem)
        if "deadline" in bus:
            try:
                deadline_ns = parse_duration(bus["deadline"])
                if not 0 < deadline_ns <= MAX_DURATION_NS:
                    problem(
                        f"bus.deadline: expected more than 0 s and at most "
                        f"{describe_ns(MAX_DURATION_NS)}, got {describe_ns(deadline_ns)}",
                        "bus",
                        "deadline",
                    )
                    deadline_ns = DEFAULT_DEADLINE_NS
            except ValueError as exc:
                problem(f"bus.deadline: {exc}", "bus", "deadline")

    realtime = check_realtime(data.get("realtime"), decls, problem)
    checkpoints = check_policy(data.get("checkpoints"), declared, problem)

    if problems:
        raise ScenarioError(source, problems)
    order = topological_order([d.name for d in decls], connections)
    return Scenario(
        path=path.resolve(),
        text=text,
        name=name,
        description=description,
        duration_ns=duration_ns,
        seed=run_seed,
        components=tuple(decls),
        connections=tuple(connections),
        phases=phases,
        record_path=record_path,
        deadline_ns=deadline_ns,
        order=order,
        realtime=realtime,
        bus_security=bus_security,
        checkpoints=checkpoints,
        oracle_connections=oracle_connections,
        truth_timed_phases=tuple(truth_timed),
        calibrations=tuple(calibrations.values()),
    )


def check_record_template(template: str) -> str | None:
    """None when ``record.path`` uses only ``{name}``, ``{seed}`` and ``{run_id}`` (with at most
    a short width such as ``{seed:04d}``; no attribute or index lookups), else why not."""
    try:
        parts = [(f, spec, conv) for _, f, spec, conv in string.Formatter().parse(template)]
    except ValueError as exc:
        return f"not a valid template ({exc})"
    for field_name, spec, conv in parts:
        if field_name is None:
            continue
        if field_name not in RECORD_FIELDS:
            return (
                "expected only the placeholders {name}, {seed} and {run_id}, "
                f"got {{{field_name}}}"
            )
        if conv is not None or not RECORD_SPEC_RE.match(spec or ""):
            return f"{{{field_name}}}: expected no conversion and at most a width such as :04d"
    try:
        template.format(name="name", seed=0, run_id="0" * 12)
    except ValueError as exc:  # {name:04d}: a number's format for a name
        return f"not a valid template ({exc})"
    return None


def _fits_duration(decl: ComponentDecl, duration_ns: int, section: str, problem: Any) -> bool:
    """A period of at least :data:`~twin.limits.MIN_PERIOD_NS` and at most the duration, and an
    offset before the end: else the component would step for ever, or never."""
    at = (section, decl.name)
    ok = True
    if decl.period_ns < MIN_PERIOD_NS:
        problem(
            f"{decl.name}.period must be at least {describe_ns(MIN_PERIOD_NS)}, got "
            f"{describe_ns(decl.period_ns)}",
            *at,
            "period",
        )
        ok = False
    if duration_ns <= 0:
        return ok
    if decl.period_ns > duration_ns:
        problem(
            f"{decl.name}.period ({describe_ns(decl.period_ns)}) must not exceed the duration "
            f"({describe_ns(duration_ns)})",
            *at,
            "period",
        )
        ok = False
    if decl.offset_ns >= duration_ns:
        problem(
            f"{decl.name}.offset ({describe_ns(decl.offset_ns)}) must lie before the end of the "
            f"run ({describe_ns(duration_ns)}): the component would never step",
            *at,
            "offset",
        )
        ok = False
    return ok


def _component(
    path: Path,
    section: str,
    host: str,
    name: Any,
    spec: Any,
    overrides: Mapping[str, Mapping[str, Any]],
    problem: Any,
    calibrations: dict[Path, CalibrationFile],
    recorded: Mapping[Path, str] | None = None,
) -> ComponentDecl | None:
    at = (section, name)
    if not isinstance(name, str) or not NAME_RE.match(name):
        problem(
            f"component name {name!r} must be lower-case letters, digits and '_', "
            "starting with a letter",
            *at,
        )
        return None
    if not isinstance(spec, dict):
        problem(f"{name}: expected a mapping with 'class' or 'fmu' and 'period'", *at)
        return None
    ok = True
    for key in spec:
        if key not in COMPONENT_KEYS:
            problem(
                f"{name}: unknown key '{key}' (expected: {', '.join(COMPONENT_KEYS)})", *at, key
            )
            ok = False
    has_class, has_fmu = "class" in spec, "fmu" in spec
    if has_class == has_fmu:
        problem(f"{name}: expected exactly one of 'class' or 'fmu'", *at)
        return None
    if host == "service" and has_fmu:
        problem(f"{name}: a service must be a Python 'class'; FMUs run inside the master", *at)
        return None
    if host == "service" and spec.get("source") in ("hardware", "replay"):
        problem(
            f"{name}: source {spec['source']} runs in the master; declare it under 'components:'",
            *at,
            "source",
        )
        return None
    period_ns = offset_ns = 0
    if "period" not in spec:
        problem(f"{name}: missing 'period' (e.g. 'period: 25 ms')", *at)
        ok = False
    else:
        try:
            period_ns = parse_duration(spec["period"])
            if period_ns <= 0:
                problem(f"{name}.period must be positive", *at, "period")
                ok = False
        except ValueError as exc:
            problem(f"{name}.period: {exc}", *at, "period")
            ok = False
    if "offset" in spec:
        try:
            offset_ns = parse_duration(spec["offset"])
        except ValueError as exc:
            problem(f"{name}.offset: {exc}", *at, "offset")
            ok = False
    try:
        cls = None
        if has_class:
            kind, source = "class", spec["class"]
            cls = load_class(source)
            interface = cls.describe(spec)
        else:
            kind = "fmu"
            raw = spec["fmu"]
            if not isinstance(raw, str) or not raw or "\x00" in raw:
                raise TwinError(f"expected a path to an .fmu file, got {raw!r}")
            fmu_path = (path.parent / raw).resolve()
            source = str(fmu_path)
            interface = _describe_fmu(fmu_path)
    except TwinError as exc:
        problem(f"{name}: {exc}", *at, "class" if has_class else "fmu")
        return None
    given = spec.get("parameters", {}) or {}
    if not isinstance(given, dict):
        problem(f"{name}.parameters: expected a mapping of name: value", *at, "parameters")
        return None
    bad: list[str] = []

    def bad_reference(message: str, key: str) -> None:
        bad.append(key)
        problem(f"{name}.{key}: {message}", *at, "parameters", key)

    merged = resolve_calibrated(
        {**given, **overrides.get(name, {})}, path.parent, bad_reference, calibrations, recorded
    )
    if bad:
        return None
    params, param_problems = resolve_parameters(interface, merged, name)
    if not param_problems and cls is not None:
        param_problems = [f"{name}.{p}" for p in cls.check_parameters(params)]
    for message in param_problems:
        key = message.split("'")[1] if "has no parameter" in message else message.split(":")[0]
        key = key.split(".")[-1]
        problem(message, *at, "parameters", key)
    if param_problems or not ok:
        return None
    origin, interface = check_source(path, name, spec, kind, cls, interface, problem, at)
    if origin is None:
        return None
    firewall = resolve_firewall(name, interface, spec, problem, at)
    if firewall is None:
        return None
    if origin.origin == "remote":
        host = "service"
    return ComponentDecl(
        name=name,
        host=host,
        kind=kind,
        source=source,
        period_ns=period_ns,
        offset_ns=offset_ns,
        params=params,
        interface=interface,
        origin=origin,
        firewall=firewall,
    )


def _connections(
    raw: Any,
    known: Mapping[str, ComponentDecl],
    declared: set[str],
    problem: Any,
    lines: _Lines,
) -> list[Connection]:
    """Parse and check connections; a component that failed its own checks is not re-reported."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        problem("'connections' must be a list of 'a.port -> b.port' entries", "connections")
        return []
    out: list[Connection] = []
    fed: dict[tuple[str, str], Connection] = {}
    for i, item in enumerate(raw):
        at = ("connections", i)
        options: Any = {}
        if isinstance(item, dict) and len(item) == 1:
            text, options = next(iter(item.items()))
            options = options or {}
        else:
            text = item
        if not isinstance(text, str) or not (match := CONNECTION_RE.match(text)):
            problem(f"expected 'component.port -> component.port', got {text!r}", *at)
            continue
        src, src_port, dst, dst_port = match.groups()
        delay_ns = 0
        if not isinstance(options, dict):
            problem(f"'{text}': expected options like {{delay: 1 ms}}, got {options!r}", *at)
            continue
        for key in options:
            if key not in ("delay", "oracle"):
                problem(f"'{text}': unknown option '{key}' (expected: delay, oracle)", *at)
        oracle = options.get("oracle", False)
        if not isinstance(oracle, bool):
            problem(f"'{text}': oracle: expected true or false, got {oracle!r}", *at)
            oracle = False
        if "delay" in options:
            try:
                delay_ns = parse_duration(options["delay"])
            except ValueError as exc:
                problem(f"'{text}': delay: {exc}", *at)
            if delay_ns > MAX_DURATION_NS:
                problem(
                    f"'{text}': delay must be at most {describe_ns(MAX_DURATION_NS)}, got "
                    f"{describe_ns(delay_ns)}",
                    *at,
                )
                delay_ns = 0
        line_ok = True
        out_spec = in_spec = None
        for comp, port, direction in ((src, src_port, "output"), (dst, dst_port, "input")):
            decl = known.get(comp)
            if decl is None and comp in declared:
                line_ok = False
                continue
            if decl is None:
                problem(
                    f"unknown component '{comp}' (components: {', '.join(known) or 'none'})",
                    *at,
                    where=f"{comp}.{port}",
                )
                line_ok = False
                continue
            ports = decl.interface.outputs if direction == "output" else decl.interface.inputs
            spec = next((p for p in ports if p.name == port), None)
            if spec is None:
                names = ", ".join(p.name for p in ports) or "none"
                problem(
                    f"{comp} has no {direction} '{port}' ({direction}s: {names})",
                    *at,
                    where=text.strip(),
                )
                line_ok = False
            elif direction == "output":
                out_spec = spec
            else:
                in_spec = spec
        if not line_ok or out_spec is None or in_spec is None:
            continue
        why = ports_compatible(out_spec, in_spec)
        if why is None:
            for comp, spec in ((src, out_spec), (dst, in_spec)):
                if known[comp].host == "service" and why is None:
                    why = bus_problem(spec)
        if why:
            problem(f"ports do not fit: {why}", *at, where=text.strip())
            continue
        connection = Connection(
            src, src_port, dst, dst_port, delay_ns, line=lines.get(*at), oracle=oracle
        )
        if (dst, dst_port) in fed:
            problem(
                f"input {dst}.{dst_port} is already fed by '{fed[(dst, dst_port)].text}'",
                *at,
                where=text.strip(),
            )
            continue
        fed[(dst, dst_port)] = connection
        out.append(connection)
    return out


def _phases(
    raw: Any, known: Mapping[str, ComponentDecl], declared: set[str], problem: Any
) -> tuple[PhaseDecl, ...]:
    """Parse and check phases; a component that failed its own checks is not re-reported."""
    if raw is None:
        return (PhaseDecl("run"),)
    if not isinstance(raw, list) or not raw:
        problem(
            "'phases' must be a non-empty list of {name: ..., until: component.event}", "phases"
        )
        return (PhaseDecl("run"),)
    phases: list[PhaseDecl] = []
    for i, item in enumerate(raw):
        at = ("phases", i)
        if not isinstance(item, dict) or not isinstance(item.get("name"), str):
            problem("a phase needs a 'name' (and optionally 'until: component.event')", *at)
            continue
        for key in item:
            if key not in ("name", "until", "oracle"):
                problem(f"phase: unknown key '{key}' (expected: name, until, oracle)", *at, key)
        oracle = item.get("oracle", False)
        if not isinstance(oracle, bool):
            problem(f"phase oracle: expected true or false, got {oracle!r}", *at, "oracle")
            oracle = False
        until = item.get("until")
        parsed: tuple[str, str] | None = None
        condition: SignalCondition | None = None
        if until is not None:
            text = str(until)
            match = CONDITION_RE.match(text)
            if match:
                comp, port, op, number = match.groups()
                decl = known.get(comp)
                spec = decl.interface.output(port) if decl else None
                if decl is None and comp in declared:
                    pass
                elif decl is None:
                    problem(f"phase until: unknown component '{comp}'", *at, "until", where=text)
                elif spec is None:
                    names = ", ".join(p.name for p in decl.interface.outputs) or "none"
                    problem(
                        f"phase until: {comp} has no output '{port}' (outputs: {names})",
                        *at,
                        "until",
                        where=text,
                    )
                else:
                    try:
                        condition = SignalCondition(comp, port, op, float(number))
                    except ValueError:
                        problem(f"phase until: bad number in {text!r}", *at, "until")
            else:
                comp, dot, event = text.partition(".")
                if not dot or not event:
                    problem(
                        "phase until: expected 'component.event' or "
                        f"'component.port >= number', got {until!r}",
                        *at,
                        "until",
                    )
                elif comp not in known and comp not in declared:
                    problem(f"phase until: unknown component '{comp}'", *at, "until", where=text)
                else:
                    parsed = (comp, event)
        phases.append(PhaseDecl(item["name"], parsed, condition, oracle))
    return tuple(phases) or (PhaseDecl("run"),)
