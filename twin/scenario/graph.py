"""The connection graph of a scenario: port compatibility, zero-delay loops, stepping order."""

from __future__ import annotations

from twin.core.component import PortSpec
from twin.scenario.model import Connection


def ports_compatible(out: PortSpec, inp: PortSpec) -> str | None:
    """None when an output may feed an input, else why not.

    Field kinds must be the same, except that any number (integer, boolean, enumeration) may
    feed a real field; a real value feeds no integer, boolean or enumeration field (it would
    need rounding) and only a string feeds a string."""
    if out.size != inp.size:
        return (
            f"expected {inp.size} values ({', '.join(inp.fields)}), "
            f"the output carries {out.size} ({', '.join(out.fields)})"
        )
    if out.size > 1 and out.fields != inp.fields:
        return f"fields differ: output ({', '.join(out.fields)}) vs input ({', '.join(inp.fields)})"
    for name, have, want in zip(inp.fields, out.field_kinds, inp.field_kinds, strict=True):
        if have != want and not (want == "real" and have != "string"):
            where = f" ({name})" if inp.size > 1 else ""
            return f"kinds differ{where}: the output is {have}, the input takes {want}"
    return None


_BUS_KINDS = ("real", "integer", "enumeration")


def bus_problem(port: PortSpec) -> str | None:
    """Why a port cannot travel on the bus to or from a service, or None."""
    kinds = sorted({k for k in port.field_kinds if k not in _BUS_KINDS})
    if kinds:
        return (
            f"a service's messages carry numbers only; port '{port.name}' has "
            f"{' and '.join(kinds)} fields (connect it between components in the master)"
        )
    return None


def find_loop(nodes: list[str], edges: list[Connection]) -> list[Connection] | None:
    """A cycle of zero-delay connections, as the list of its connections, or None."""
    graph: dict[str, list[Connection]] = {n: [] for n in nodes}
    for edge in edges:
        if edge.delay_ns == 0 and edge.src in graph and edge.dst in graph:
            graph[edge.src].append(edge)
    state = dict.fromkeys(nodes, 0)  # 0 new, 1 on stack, 2 done
    stack: list[Connection] = []

    def visit(node: str) -> list[Connection] | None:
        state[node] = 1
        for edge in graph[node]:
            if state[edge.dst] == 1:
                start = next((i for i, e in enumerate(stack) if e.src == edge.dst), len(stack))
                return [*stack[start:], edge]
            if state[edge.dst] == 0:
                stack.append(edge)
                found = visit(edge.dst)
                if found:
                    return found
                stack.pop()
        state[node] = 2
        return None

    for node in nodes:
        if state[node] == 0:
            found = visit(node)
            if found:
                return found
    return None


def topological_order(nodes: list[str], edges: list[Connection]) -> tuple[str, ...]:
    """Order of stepping within one instant: producers before consumers over zero-delay links.

    Ties keep declaration order, so the order (and hence the recording) is deterministic.
    """
    indegree = dict.fromkeys(nodes, 0)
    succ: dict[str, list[str]] = {n: [] for n in nodes}
    for edge in edges:
        if edge.delay_ns == 0 and edge.src != edge.dst:
            succ[edge.src].append(edge.dst)
            indegree[edge.dst] += 1
    order: list[str] = []
    ready = [n for n in nodes if indegree[n] == 0]
    while ready:
        node = ready.pop(0)
        order.append(node)
        for nxt in succ[node]:
            indegree[nxt] -= 1
            if indegree[nxt] == 0:
                ready.append(nxt)
        ready.sort(key=nodes.index)
    return tuple(order)
