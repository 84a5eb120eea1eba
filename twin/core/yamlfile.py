"""YAML files with the line of every key, so that each problem found in a scenario, a campaign
or a bus block names its line; syntax errors become a :class:`~twin.core.errors.ScenarioError`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from twin.core.errors import Problem, ScenarioError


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


def _construct(
    loader: yaml.SafeLoader, node: yaml.Node, path: tuple[Any, ...], lines: _Lines, problems: list
) -> Any:
    lines.by_path.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key = loader.construct_object(key_node, deep=True)
            if not isinstance(key, str | int | float | bool) or key is None:
                problems.append(
                    Problem(f"expected a plain key, got {key!r}", line=key_node.start_mark.line + 1)
                )
                continue
            child = (*path, key)
            if key in out:
                problems.append(
                    Problem(f"duplicate key '{key}'", line=key_node.start_mark.line + 1)
                )
            lines.by_path[child] = key_node.start_mark.line + 1
            out[key] = _construct(loader, value_node, child, lines, problems)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [
            _construct(loader, item, (*path, i), lines, problems)
            for i, item in enumerate(node.value)
        ]
    return loader.construct_object(node, deep=True)


def parse_yaml(text: str, source: str) -> tuple[Any, _Lines]:
    """Parse YAML keeping each key's line; syntax errors become a ScenarioError."""
    lines = _Lines()
    problems: list[Problem] = []
    loader: yaml.SafeLoader | None = None
    try:
        loader = yaml.SafeLoader(text)
        node = loader.get_single_node()
        data = None if node is None else _construct(loader, node, (), lines, problems)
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
    """Read and parse a YAML file (a scenario, a campaign); ScenarioError if it cannot."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(
            str(path), [Problem(f"cannot read the {what}: {exc.strerror}")]
        ) from None
    data, lines = parse_yaml(text, str(path))
    return text, data, lines
