"""Parameters taken from calibration files.

A parameter that stands for a property of the real system (a sensor's noise, a mechanism's
backlash) should come from a calibration the real team could run on measured data, not from
the simulation's truth. A scenario says so with a reference in place of the value::

    ekf:
      parameters:
        deadband_deg: {calibrated: ../calibration/torsion-stick-slip.json}
        measurement_std_mm: {calibrated: ../calibration/tracker-noise.json, key: std_mm_5dof}

``calibrated`` is the file (JSON or YAML, relative to the scenario); ``key`` names the value in
the file's ``parameters`` mapping (default: the parameter's own name). A reference may stand
inside a mapping parameter too (``model_parameters: {radius_mm: {calibrated: ...}}``). The file
is a mapping with at least ``parameters``; the calibration commands also write how the file was
made (``made_by``) and what the fit saw. ``--set`` still replaces a calibrated value, and may
name one (``--set "ekf.deadband_deg={calibrated: ...}"``, relative to the scenario).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

REFERENCE_KEYS = ("calibrated", "key")


@dataclass(frozen=True)
class CalibrationFile:
    """One calibration file a scenario read: its resolved path, sha256 and text."""

    path: Path
    sha256: str
    text: str


def is_reference(value: Any) -> bool:
    """Whether a parameter value is a ``{calibrated: FILE[, key: NAME]}`` reference."""
    if not isinstance(value, Mapping):
        return False
    return "calibrated" in value and set(value) <= set(REFERENCE_KEYS)


def read_calibration(path: Path, text: str | None = None) -> tuple[dict[str, Any], str]:
    """A calibration file's mapping and its text (``text``: the file's text as a recording
    carries it, read instead of the file).

    Raises
    ------
    ValueError
        The file cannot be read, is not JSON/YAML, or has no ``parameters`` mapping.
    """
    if text is None:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"cannot read calibration file {path}: {exc.strerror}") from None
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"calibration file {path} is not valid: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("parameters"), dict):
        raise ValueError(f"calibration file {path}: expected a mapping with 'parameters'")
    return data, text


def resolve_calibrated(
    params: Mapping[str, Any],
    base_dir: Path,
    problem: Callable[[str, str], None],
    files: dict[Path, CalibrationFile],
    recorded: Mapping[Path, str] | None = None,
) -> dict[str, Any]:
    """``params`` with every calibration reference replaced by its value.

    ``problem(message, parameter)`` is called for each bad reference (the parameter keeps its
    reference, and the caller's parameter check reports nothing more for it); ``files`` collects
    the files read, by resolved path. ``recorded``: file texts by resolved path (those a
    recording carries), read instead of today's files (a replay resolves what the run read).
    """
    recorded = recorded or {}
    cache: dict[Path, dict[str, Any]] = {}

    def value_of(ref: Mapping[str, Any], name: str, top: str) -> Any:
        raw = ref.get("calibrated")
        key = ref.get("key", name)
        if not isinstance(raw, str) or not isinstance(key, str):
            problem(
                f"expected {{calibrated: FILE, key: NAME}} with strings, got {dict(ref)!r}", top
            )
            return ref
        path = (base_dir / raw).resolve()
        if path not in cache:
            try:
                data, text = read_calibration(path, recorded.get(path))
            except ValueError as exc:
                problem(str(exc), top)
                return ref
            cache[path] = data
            files[path] = CalibrationFile(
                path, hashlib.sha256(text.encode("utf-8")).hexdigest(), text
            )
        found = cache[path]["parameters"]
        if key not in found:
            known = ", ".join(sorted(found)) or "none"
            problem(f"calibration file {raw} has no parameter '{key}' (parameters: {known})", top)
            return ref
        return found[key]

    def resolve(value: Any, name: str, top: str) -> Any:
        if is_reference(value):
            return value_of(value, name, top)
        if isinstance(value, Mapping):
            return {k: resolve(v, str(k), top) for k, v in value.items()}
        return value

    return {name: resolve(value, name, name) for name, value in params.items()}
