"""YAML files with the line of every key, so that each problem found in a scenario, a campaign
or a bus block names its line; syntax errors become a :class:`~twin.core.errors.ScenarioError`.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from twin.core.errors import Problem, ScenarioError
from twin.core.limits import MAX_FILE_BYTES, MAX_YAML_DEPTH, MAX_YAML_NODES


class _Lines:
    """Line numbers (1-based) of every key and item of a YAML document, by path."""

    def __init__(self) -> None:
        self.by_path: dict[tuple[Any, ...], int] = {}

    def get(self, *path: Any) -> int | None:
        while path:
            if path in self.by_path:
                return self.by_path[path]
            path = path[:-1]
        return self.by_path.get((), None)


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader with a cap on nesting (its composer recurses once per level) and
    YAML 1.2's exponent floats (``1e-3``, which YAML 1.1 reads as a string)."""

    def __init__(self, text: str):
        super().__init__(text)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise _TooDeep(self.peek_event().start_mark.line + 1)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")
_BoundedLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789.")
)


class _TooDeep(Exception):
    def __init__(self, line: int):
        self.line = line


class _TooMany(Exception):
    def __init__(self, line: int):
        self.line = line


class _Constructor:
    """Builds plain data from composed nodes, keeping each key's line, counting every node it
    builds (an alias counts each time it is used) and refusing an alias that contains itself."""

    def __init__(self, loader: yaml.SafeLoader, lines: _Lines, problems: list[Problem]):
        self.loader = loader
        self.lines = lines
        self.problems = problems
        self.nodes = 0
        self.open: set[int] = set()

    def build(self, node: yaml.Node, path: tuple[Any, ...]) -> Any:
        self.nodes += 1
        line = node.start_mark.line + 1
        if self.nodes > MAX_YAML_NODES:
            # where the expansion happens: the key being read, not the anchor's far-off line
            raise _TooMany(self.lines.by_path.get(path[:1], line))
        self.lines.by_path.setdefault(path, line)
        if isinstance(node, yaml.ScalarNode):
            return self._scalar(node)
        if id(node) in self.open:
            self.problems.append(Problem("an alias refers to a node that contains it", line=line))
            return None
        if len(path) >= MAX_YAML_DEPTH:
            raise _TooDeep(line)
        self.open.add(id(node))
        try:
            if isinstance(node, yaml.MappingNode):
                return self._mapping(node, path)
            return [self.build(item, (*path, i)) for i, item in enumerate(node.value)]
        finally:
            self.open.discard(id(node))

    def _scalar(self, node: yaml.ScalarNode) -> Any:
        try:
            return self.loader.construct_object(node, deep=True)
        except (ValueError, OverflowError) as exc:  # a date like 2001-02-30, a 5,000-digit int
            self.problems.append(
                Problem(f"cannot read {node.value[:40]!r}: {exc}", line=node.start_mark.line + 1)
            )
            return None

    def _mapping(self, node: yaml.MappingNode, path: tuple[Any, ...]) -> dict[Any, Any]:
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key_line = key_node.start_mark.line + 1
            key = self._scalar(key_node) if isinstance(key_node, yaml.ScalarNode) else None
            if not isinstance(key, str | int | float | bool):
                shown = key if isinstance(key_node, yaml.ScalarNode) else key_node.id
                self.problems.append(Problem(f"expected a plain key, got {shown!r}", line=key_line))
                continue
            child = (*path, key)
            if key in out:
                self.problems.append(Problem(f"duplicate key '{key}'", line=key_line))
            self.lines.by_path[child] = key_line
            out[key] = self.build(value_node, child)
        return out


# libyaml's parser when PyYAML has it: the same nodes, lines and values (the same resolvers and
# constructor), about ten times faster. The constructor caps depth and node count; libyaml caps
# nesting itself (1,000 levels) from version 0.2.6 on, so the fast path is used only where a probe
# shows that cap. A document it refuses, or one with a problem, is parsed again by the pure-Python
# loader, whose messages the errors quote. Where the two parsers differ (tabs, tags, a byte-order
# mark inside the text, document markers, a comment right after a block scalar's indicator), the
# text goes to the pure-Python loader alone, so that a file means the same on every install.
_FastLoader: type | None = None
_PURE_ONLY = ("\t", "!", "\ufeff", "---", "...", "|#", ">#")
if hasattr(yaml, "CSafeLoader"):

    class _FastLoader(yaml.CSafeLoader):  # type: ignore[no-redef]
        pass

    _FastLoader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        _EXPONENT_FLOAT,
        list("-+0123456789."),
    )

    def _libyaml_caps_nesting() -> bool:
        probe = _FastLoader("[" * 1001)
        try:
            probe.get_single_node()
        except yaml.YAMLError:
            return True
        finally:
            probe.dispose()
        return False

    if not _libyaml_caps_nesting():
        _FastLoader = None


def parse_yaml(text: str, source: str) -> tuple[Any, _Lines]:
    """Parse YAML keeping each key's line; syntax errors, and a file over the caps of
    :mod:`twin.core.limits` (nesting, nodes after alias expansion), become a ScenarioError."""
    body = text[1:] if text.startswith("\ufeff") else text
    if _FastLoader is not None and not any(mark in body for mark in _PURE_ONLY):
        fast = None
        try:
            fast = _FastLoader(text)
            node = fast.get_single_node()
            fast_lines = _Lines()
            fast_problems: list[Problem] = []
            data = (
                None
                if node is None
                else _Constructor(fast, fast_lines, fast_problems).build(node, ())
            )
        except Exception:  # noqa: BLE001 - whatever it refuses, the pure-Python loader explains
            pass
        else:
            if not fast_problems:
                return data, fast_lines
        finally:
            if fast is not None:
                fast.dispose()
    lines = _Lines()
    problems: list[Problem] = []
    loader: _BoundedLoader | None = None
    try:
        loader = _BoundedLoader(text)
        node = loader.get_single_node()
        data = None if node is None else _Constructor(loader, lines, problems).build(node, ())
    except _TooDeep as exc:
        message = f"nesting deeper than {MAX_YAML_DEPTH} levels (the limit for these files)"
        raise ScenarioError(source, [Problem(message, line=exc.line)]) from None
    except _TooMany as exc:
        message = (
            f"expands to more than {MAX_YAML_NODES:,} YAML nodes (aliases counted at each use; "
            "the limit for these files)"
        )
        raise ScenarioError(source, [Problem(message, line=exc.line)]) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        what = exc.problem or exc.context or "malformed YAML"
        raise ScenarioError(source, [Problem(f"YAML syntax error: {what}", line=line)]) from None
    except yaml.reader.ReaderError as exc:
        line = text[: exc.position].count("\n") + 1
        message = f"YAML syntax error: character {exc.character!r} is not allowed ({exc.reason})"
        raise ScenarioError(source, [Problem(message, line=line)]) from None
    except yaml.YAMLError as exc:
        raise ScenarioError(source, [Problem(f"YAML error: {exc}")]) from None
    finally:
        if loader is not None:
            loader.dispose()
    if problems:
        raise ScenarioError(source, problems)
    return data, lines


def read_yaml_file(path: Path, what: str) -> tuple[str, Any, _Lines]:
    """Read and parse a YAML file (a scenario, a campaign); ScenarioError if it cannot, if it
    is not UTF-8 text, or if it is over :data:`twin.core.limits.MAX_FILE_BYTES`."""
    text = read_text_file(path, what)
    data, lines = parse_yaml(text, str(path))
    return text, data, lines


def read_text_file(path: Path, what: str) -> str:
    """A small UTF-8 text file's content, or a ScenarioError saying in one line why not."""
    try:
        with path.open("rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(
            str(path), [Problem(f"cannot read the {what}: {exc.strerror or exc}")]
        ) from None
    return decode_text(raw, str(path), what)


def decode_text(raw: bytes, source: str, what: str) -> str:
    """``raw`` as text, refusing what is too large, binary or not UTF-8 (one problem)."""
    if len(raw) > MAX_FILE_BYTES:
        message = f"the {what} is larger than {MAX_FILE_BYTES:,} bytes (the limit for it)"
        raise ScenarioError(source, [Problem(message)])
    if b"\x00" in raw[:8192]:
        message = f"expected a YAML text file, got binary data (a NUL byte at byte {raw.index(0)})"
        raise ScenarioError(source, [Problem(message, line=raw[: raw.index(0)].count(10) + 1)])
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        message = (
            f"expected UTF-8 text, got byte 0x{raw[exc.start]:02x} at byte {exc.start} "
            "(a binary file?)"
        )
        raise ScenarioError(source, [Problem(message, line=line)]) from None
