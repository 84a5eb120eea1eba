"""The truth firewall: what a decision may read.

A twin knows every true quantity; the system it stands for does not. So every output port is
either *truth* (what the world is: a true pose, a true target, a truth model's internal state)
or not (what the system measures or decides), and every component has a *role* that says what
it may read and what its outputs are:

``model``
    A truth model: the physics, the world. It may read anything; its outputs are truth, except
    those declared *measured* (what a device of the system itself reads: an encoder, a
    ventilator's phase).
``sensor``
    The way from the truth to the rest: it reads truth and outputs measurements, through its
    error model, when the real device samples. Its outputs are not truth unless declared so.
``scorer``
    A referee (a monitor, a metric): it may read anything; everything it outputs is truth,
    and so are the events it raises.
``decision``
    Everything else (estimators, controllers, planners, stop rules): it reads no truth.

The rule, checked at validation: a connection from a truth output into an input of a decision
is refused with its line, and so is a last phase that ends on an event of a scorer or a model,
or on a signal condition over a truth output (the truth would decide when the run ends and what
is scored: an oracle stop). An earlier phase may end on the truth (an experiment's protocol:
apply a load once the true speed has settled); ``twin validate`` lists such phases, since a
decision that reads the phase would learn when the truth ended it, which the framework cannot
see (it checks wiring, not which components read ``ctx.phase``). An ablation that
gives a decision the truth on purpose says ``oracle: true`` on that connection (or phase); it
then validates, and :func:`check_firewall` returns it so that every summary can name it.
``oracle: true`` where no truth reaches a decision is refused too (it would hide nothing).

Where roles and truth come from
-------------------------------
- A Python component: the class attribute ``ROLE`` (default ``decision``), and per output port
  ``PortSpec.truth`` (True or False; None: the role's default).
- An FMU is a ``model`` whose outputs are all truth, unless its model description says
  otherwise in a vendor annotation::

      <VendorAnnotations>
        <Tool name="twin"><Firewall role="model" measured="encoder homed" truth=""/></Tool>
      </VendorAnnotations>

  (``measured`` and ``truth`` are space-separated output *port* names, as the twin groups the
  variables: ``encoder`` for ``encoder.needle_roll`` and its siblings).
- The scenario may say it for any component, a third-party FMU included, but only to make it
  stricter than the class or the model description (:func:`loosenings`)::

      target: {class: ..., role: model}          # a decision's outputs made truth

  ``role:`` one of the roles above; ``measured:`` / ``truth:`` lists of output ports. A
  loosening (a decision declared a sensor, a model or a scorer declared a sensor or a
  decision, a truth port declared measured) is refused unless the block says
  ``oracle: true``, and then it is listed with the oracle connections.
"""

from __future__ import annotations

import re
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

from twin.core.component import Interface
from twin.core.errors import FmuError

ROLES: tuple[str, ...] = ("model", "sensor", "scorer", "decision")
READS_TRUTH: frozenset[str] = frozenset({"model", "sensor", "scorer"})
TRUTH_BY_DEFAULT: frozenset[str] = frozenset({"model", "scorer"})
SCENARIO_KEYS: tuple[str, ...] = ("role", "measured", "truth", "oracle")
"""Keys of a component's block in a scenario that set its role and the truth of its outputs."""
FMU_TOOL = "twin"
"""The ``Tool`` name of the vendor annotation an FMU declares its role in."""
FMU_DEFAULT_ROLE = "model"


@dataclass(frozen=True)
class Firewall:
    """A component's role and which of its outputs are truth."""

    role: str = "decision"
    truth_outputs: frozenset[str] = frozenset()
    oracle_declarations: tuple[str, ...] = ()
    """What the scenario loosened with ``oracle: true`` on the component (:func:`loosenings`)."""

    @property
    def reads_truth(self) -> bool:
        return self.role in READS_TRUTH


@dataclass(frozen=True)
class FmuFirewall:
    """What an FMU's model description declares (:func:`read_fmu_firewall`)."""

    role: str = FMU_DEFAULT_ROLE
    measured: tuple[str, ...] = ()
    truth: tuple[str, ...] = ()


def _names(text: str | None) -> tuple[str, ...]:
    return tuple(n for n in re.split(r"[\s,]+", text or "") if n)


def read_fmu_firewall(path: str | Path) -> FmuFirewall:
    """The role an FMU declares in ``<VendorAnnotations><Tool name="twin"><Firewall .../>``.

    ``path`` is a ``.fmu``, an extracted folder or a ``modelDescription.xml``. Without the
    annotation the FMU is a ``model`` with every output truth.

    Raises
    ------
    FmuError
        The annotation names an unknown role.
    """
    path = Path(path)
    try:
        if path.suffix == ".fmu":
            with zipfile.ZipFile(path) as zf:
                text = zf.read("modelDescription.xml")
        else:
            xml = path / "modelDescription.xml" if path.is_dir() else path
            text = xml.read_bytes()
        root = ElementTree.fromstring(text)
    except (OSError, KeyError, zipfile.BadZipFile, ElementTree.ParseError) as exc:
        raise FmuError(f"cannot read the model description of {path}: {exc}") from None
    for tool in root.iterfind("VendorAnnotations/Tool"):
        if tool.get("name") != FMU_TOOL:
            continue
        node = tool.find("Firewall")
        if node is None:
            continue
        role = node.get("role", FMU_DEFAULT_ROLE)
        if role not in ROLES:
            raise FmuError(f"{path}: <Firewall role={role!r}>: expected one of {', '.join(ROLES)}")
        return FmuFirewall(role, _names(node.get("measured")), _names(node.get("truth")))
    return FmuFirewall()


def apply_fmu_firewall(interface: Interface, declared: FmuFirewall, source: str) -> Interface:
    """The FMU's interface with its declared role and the truth flag of each output.

    Raises
    ------
    FmuError
        The annotation names an output the FMU does not have.
    """
    outputs = {p.name for p in interface.outputs}
    for name in (*declared.measured, *declared.truth):
        if name not in outputs:
            raise FmuError(
                f"{source}: <Firewall> names output port '{name}', which the FMU does not have "
                f"(outputs: {', '.join(sorted(outputs)) or 'none'})"
            )
    flagged = []
    for port in interface.outputs:
        if port.name in declared.measured:
            port = replace(port, truth=False)
        elif port.name in declared.truth:
            port = replace(port, truth=True)
        flagged.append(port)
    return replace(interface, outputs=tuple(flagged), role=declared.role)


def _flags(interface: Interface, role: str, measured=(), truth=()) -> frozenset[str]:
    flagged = set()
    for port in interface.outputs:
        flag = port.truth if port.truth is not None else role in TRUTH_BY_DEFAULT
        if role == "scorer" or port.name in truth:
            flag = True
        elif port.name in measured:
            flag = False
        if flag:
            flagged.add(port.name)
    return frozenset(flagged)


def loosenings(
    name: str,
    interface: Interface,
    role: str,
    truth_outputs: frozenset[str],
    measured: Sequence[str] = (),
) -> list[tuple[str, str]]:
    """What a scenario's declaration lets through that the component's own declaration (its
    class's ``ROLE`` and ports, or its model description) does not: ``(key, text)`` pairs, the
    key being the scenario key that loosens (``role`` or ``measured``).

    A declaration may make a component stricter (a decision declared a model or a scorer, an
    output declared truth) but not looser: a component that reads the truth where its own
    declaration does not and outputs measurements (a decision declared a sensor, or a model
    with ``measured:`` ports), a model's or a scorer's events and outputs no longer truth
    (declared a sensor or a decision), or an output that is truth in its own declaration
    declared measured.
    """
    base_role = interface.role or "decision"
    cleared = [p.name for p in interface.outputs if p.name in _flags(interface, base_role)]
    cleared = [p for p in cleared if p not in truth_outputs]
    listed = [p for p in cleared if p in measured]
    by_role = [p for p in cleared if p not in measured]
    found: list[tuple[str, str]] = []
    if role != base_role:
        newly_reads = role in READS_TRUTH and base_role not in READS_TRUTH
        measures = role == "sensor" or any(p.name not in truth_outputs for p in interface.outputs)
        if newly_reads and measures:
            found.append(
                (
                    "role",
                    f"{name}: role {role} where it is declared a {base_role}: it would read "
                    "the truth and output measurements",
                )
            )
        elif base_role in TRUTH_BY_DEFAULT and role not in TRUTH_BY_DEFAULT:
            ports = f" and its outputs {', '.join(by_role)}" if by_role else ""
            found.append(
                (
                    "role",
                    f"{name}: role {role} where it is declared a {base_role}: its events{ports} "
                    "would no longer be truth",
                )
            )
    if listed:
        found.append(
            ("measured", f"{name}: measured {', '.join(listed)}, truth in its own declaration")
        )
    return found


def resolve_firewall(
    name: str,
    interface: Interface,
    spec: Mapping[str, Any],
    problem: Callable[..., None],
    at: Sequence[Any],
) -> Firewall | None:
    """A component's firewall from its interface and its scenario block (``role``,
    ``measured``, ``truth``, ``oracle``); None after a problem (reported through ``problem``).

    The scenario may make a component stricter than its own declaration, never looser
    (:func:`loosenings`) unless the block says ``oracle: true``: then the loosening is an
    oracle declaration, returned in :attr:`Firewall.oracle_declarations` and listed with the
    oracle connections by :func:`check_firewall`.
    """
    role = spec.get("role", interface.role or "decision")
    if role not in ROLES:
        problem(f"{name}.role: expected one of {', '.join(ROLES)}, got {role!r}", *at, "role")
        return None
    oracle = spec.get("oracle", False)
    if not isinstance(oracle, bool):
        problem(f"{name}.oracle: expected true or false, got {oracle!r}", *at, "oracle")
        return None
    outputs = [p.name for p in interface.outputs]
    lists: dict[str, tuple[str, ...]] = {}
    ok = True
    for key in ("measured", "truth"):
        raw = spec.get(key, [])
        if raw is None:
            raw = []
        if not isinstance(raw, list) or not all(isinstance(v, str) for v in raw):
            problem(f"{name}.{key}: expected a list of output port names, got {raw!r}", *at, key)
            ok = False
            continue
        for port in raw:
            if port not in outputs:
                problem(
                    f"{name}.{key}: {name} has no output '{port}' "
                    f"(outputs: {', '.join(outputs) or 'none'})",
                    *at,
                    key,
                )
                ok = False
        lists[key] = tuple(raw)
    if not ok:
        return None
    both = sorted(set(lists["measured"]) & set(lists["truth"]))
    if both:
        problem(f"{name}: {', '.join(both)} listed as both measured and truth", *at, "truth")
        return None
    if role == "scorer" and lists["measured"]:
        problem(
            f"{name}.measured: a scorer's outputs are truth (it reads the truth to score it); "
            "a component whose outputs the system may read is a sensor",
            *at,
            "measured",
        )
        return None
    truth = _flags(interface, role, lists["measured"], lists["truth"])
    loose = loosenings(name, interface, role, truth, lists["measured"])
    if loose and not oracle:
        for key, text in loose:
            problem(
                f"the scenario loosens the truth firewall: {text}; a scenario may make a "
                "component stricter, not looser: fix its class (or model description), or "
                "mark the component `oracle: true` for an ablation",
                *at,
                key if key in spec else "role",
            )
        return None
    if oracle and not loose:
        problem(
            f"{name}.oracle: true, but its declaration loosens nothing (an oracle connection "
            "says `oracle: true` on the connection)",
            *at,
            "oracle",
        )
        return None
    return Firewall(role, truth, tuple(text for _, text in loose))


def check_firewall(
    firewalls: Mapping[str, Firewall],
    connections: Iterable[Any],
    phases: Iterable[Any],
    problems: list[Any],
    make_problem: Callable[..., Any],
    phase_lines: Sequence[int | None] = (),
    notes: list[str] | None = None,
) -> tuple[str, ...]:
    """Report every way the truth reaches a decision; return the ones marked ``oracle: true``.

    Parameters
    ----------
    firewalls : mapping
        Component name to its :class:`Firewall`.
    connections : iterable
        ``twin.scenario.Connection`` (``src``, ``src_port``, ``dst``, ``dst_port``, ``text``,
        ``line``, ``oracle``).
    phases : iterable
        ``twin.scenario.PhaseDecl`` (``name``, ``until``, ``until_signal``, ``oracle``).
    problems : list
        Where problems are appended, each ``make_problem(message, line=..., where=...)``.
    phase_lines : sequence
        The line of each phase in the file.
    notes : list, optional
        Where the phases that end on the truth but are not the last are appended (a protocol
        timed by the truth, e.g. a load applied once the true speed settled: allowed, and
        listed by ``twin validate``).

    Returns
    -------
    tuple of str
        The oracle connections and phases, one line of text each.
    """
    oracles: list[str] = [
        f"component {text}" for wall in firewalls.values() for text in wall.oracle_declarations
    ]
    for c in connections:
        src, dst = firewalls.get(c.src), firewalls.get(c.dst)
        if src is None or dst is None:
            continue
        leak = c.src_port in src.truth_outputs and not dst.reads_truth
        if leak and c.oracle:
            oracles.append(c.text)
        elif leak:
            problems.append(
                make_problem(
                    f"truth reaches a decision: {c.src}.{c.src_port} is truth ({c.src} is a "
                    f"{src.role}) and {c.dst}.{c.dst_port} is an input of {c.dst}, a decision; "
                    "read it through a sensor, or mark the connection `oracle: true` for an "
                    "ablation",
                    line=c.line,
                    where=c.text,
                )
            )
        elif c.oracle:
            problems.append(
                make_problem(
                    "oracle: true, but this connection carries no truth to a decision "
                    f"({c.src}.{c.src_port} is {_kind(c.src_port, src)}, {c.dst} is a "
                    f"{dst.role})",
                    line=c.line,
                    where=c.text,
                )
            )
    lines = list(phase_lines)
    phases = list(phases)
    for i, phase in enumerate(phases):
        line = lines[i] if i < len(lines) else None
        why = _phase_reads_truth(phase, firewalls)
        text = f"phase {phase.name} until {_until_text(phase)}"
        oracle = getattr(phase, "oracle", False)
        if why and oracle:
            oracles.append(text)
        elif why and i < len(phases) - 1:
            if notes is not None:
                notes.append(f"{text}: {why}")
        elif why:
            problems.append(
                make_problem(
                    f"phase '{phase.name}' ends on {why}: it is the last phase, so the truth "
                    "would decide when the run ends and what is scored (an oracle stop); end it "
                    "on a sensor's or a decision's event, or mark the phase `oracle: true` for "
                    "an ablation",
                    line=line,
                    where=_until_text(phase),
                )
            )
        elif oracle:
            problems.append(
                make_problem(
                    f"phase '{phase.name}': oracle: true, but it does not end on the truth",
                    line=line,
                )
            )
    return tuple(oracles)


def _kind(port: str, wall: Firewall) -> str:
    return "truth" if port in wall.truth_outputs else "not truth"


def _until_text(phase: Any) -> str:
    if phase.until is not None:
        return f"{phase.until[0]}.{phase.until[1]}"
    if phase.until_signal is not None:
        return phase.until_signal.text
    return "the end of the run"


def _phase_reads_truth(phase: Any, firewalls: Mapping[str, Firewall]) -> str | None:
    if phase.until is not None:
        comp, event = phase.until
        wall = firewalls.get(comp)
        if wall is not None and wall.role in TRUTH_BY_DEFAULT:
            return f"{comp}.{event}, an event of a {wall.role} (it reads the truth)"
    if phase.until_signal is not None:
        cond = phase.until_signal
        wall = firewalls.get(cond.component)
        if wall is not None and cond.port in wall.truth_outputs:
            return f"'{cond.text}', a condition on {cond.component}.{cond.port}, which is truth"
    return None


def describe_firewall(
    firewalls: Mapping[str, Firewall], outputs: Mapping[str, Sequence[str]]
) -> list[str]:
    """One line per component: its role and its truth outputs (``twin validate --roles``)."""
    lines = []
    width = max((len(n) for n in firewalls), default=0)
    for name, wall in firewalls.items():
        names = outputs.get(name, ())
        truth = [p for p in names if p in wall.truth_outputs]
        other = [p for p in names if p not in wall.truth_outputs]
        parts = []
        if truth:
            parts.append(f"truth: {', '.join(truth)}")
        if other:
            label = "measured" if wall.role in ("model", "sensor") else "outputs"
            parts.append(f"{label}: {', '.join(other)}")
        lines.append(f"{name:<{width}}  {wall.role:<8}  {'; '.join(parts) or 'no outputs'}")
    return lines
