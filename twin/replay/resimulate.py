"""Re-simulation (closed loop): the whole run again from its recorded scenario and seed, with a
service swapped (:mod:`twin.replay.swaps`), and the comparison of the two recordings.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.recording.reader import (
    FMU_SHA256_PREFIX,
    RESULT_METADATA,
    RUN_METADATA,
    Recording,
    open_recording,
)
from twin.replay.bus_replay import iter_messages
from twin.replay.swaps import (
    CounterfactualError,
    Swap,
    recorded_overrides,
    recorded_scenario,
    resolve_swap,
    swapped_scenario_text,
)
from twin.runner.run import Runner, RunOptions

# ---------------------------------------------------------------------------------------------
# Re-simulation (closed loop)


@dataclass(frozen=True)
class ResimulateResult:
    """The recorded run and its re-simulation side by side."""

    swaps: tuple[Swap, ...]
    recorded_path: Path
    out_path: Path
    recorded_result: Mapping[str, str]
    new_result: Mapping[str, str]
    recorded_messages: int
    new_messages: int
    identical: bool
    first_difference: str
    fmu_changes: tuple[str, ...]
    recorded_recovered: bool = False  # a killed writer's file: compared up to its end


def resimulate(
    path: str | Path,
    swaps: Mapping[str, str],
    *,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    out_path: str | Path | None = None,
    services: str | None = None,
    on_progress: Callable[[int, Any], None] | None = None,
) -> ResimulateResult:
    """Run a recording's scenario again, with its seed and overrides, with ``swaps`` applied.

    Parameters
    ----------
    swaps : mapping
        ``{target: name}`` (may be empty: the same run again).
    overrides : mapping
        ``--set`` values: for a swapped target they go to its new class; others apply over the
        recorded overrides.
    out_path : path-like, optional
        The new recording; by default ``<recording stem>.resim.mcap`` beside it.
    services : str, optional
        ``inprocess`` or ``process``; by default as recorded.
    """
    recording = open_recording(path)
    scenario = recorded_scenario(recording)
    resolved = tuple(resolve_swap(recording, scenario, t, n, overrides) for t, n in swaps.items())
    swapped = {s.component for s in resolved} | {s.target for s in resolved}
    final = {k: dict(v) for k, v in recorded_overrides(recording).items() if k not in swapped}
    for name, values in (overrides or {}).items():
        if name not in swapped:
            final.setdefault(name, {}).update(values)
    if all(s.same_as_recorded for s in resolved):
        final = recorded_overrides(recording)
    text = swapped_scenario_text(recording, resolved)
    new_scenario = recorded_scenario(recording, text=text, overrides=final)
    run = recording.metadata[RUN_METADATA]
    out = Path(out_path) if out_path else recording.path.with_suffix(".resim.mcap")
    if out.resolve() == recording.path.resolve():
        raise CounterfactualError(f"--out {out}: expected another file than the recording")
    options = RunOptions(
        seed=new_scenario.seed,
        overrides=final,
        services=services or run.get("services", "inprocess"),
    )
    runner = Runner(new_scenario, options, on_progress)
    runner.mcap_path = out.resolve()
    runner.run()
    new = open_recording(out)
    identical, first, count_old, count_new = compare_messages(
        recording, new, prefix=recording.recovered
    )
    old_run, new_run = recording.metadata[RUN_METADATA], new.metadata.get(RUN_METADATA, {})
    changes = tuple(
        f"{k[len(FMU_SHA256_PREFIX) :]}: recorded {v[:12]}, now {new_run.get(k, 'none')[:12]}"
        for k, v in old_run.items()
        if k.startswith(FMU_SHA256_PREFIX) and new_run.get(k) != v
    )
    return ResimulateResult(
        resolved,
        recording.path,
        out,
        recording.metadata.get(RESULT_METADATA, {}),
        new.metadata.get(RESULT_METADATA, {}),
        count_old,
        count_new,
        identical,
        first,
        changes,
        recording.recovered,
    )


def compare_messages(
    a: Recording, b: Recording, *, prefix: bool = False
) -> tuple[bool, str, int, int]:
    """Whether two recordings hold the same messages (topic, log time, payload) in the same
    order; the first difference; and both message counts. With ``prefix``, ``a`` (a recovered
    file) need only be the beginning of ``b``."""
    from itertools import zip_longest

    count_a = count_b = 0
    first = ""
    for index, (x, y) in enumerate(zip_longest(iter_messages(a), iter_messages(b))):
        count_a += x is not None
        count_b += y is not None
        if not first and x != y and not (prefix and x is None):
            if x is None or y is None:
                first = (
                    f"message {index}: only in {'the new run' if x is None else 'the recording'}"
                )
            else:
                first = (
                    f"message {index}: recorded {x.topic} at {x.log_time_ns} ns, "
                    f"new {y.topic} at {y.log_time_ns} ns"
                    + (" (payload differs)" if x[:2] == y[:2] else "")
                )
    return not first, first, count_a, count_b


def format_resimulate(result: ResimulateResult) -> str:
    """The two runs side by side: result metadata, message counts, whether they are equal."""
    swaps = ", ".join(s.text for s in result.swaps) or "none (same scenario and seed)"
    lines = [f"swap       {swaps}", f"{'':<34} {'recorded':>18} {'re-simulated':>18}"]
    keys = ["status", "reason"] + sorted(
        set(result.recorded_result) | set(result.new_result) - {"status", "reason", "wall_time_s"}
    )
    for key in dict.fromkeys(keys):
        if key == "wall_time_s":
            continue
        old = _short(result.recorded_result.get(key, "-"))
        new = _short(result.new_result.get(key, "-"))
        lines.append(f"{key:<34} {old:>18} {new:>18}")
    lines.append(f"{'messages':<34} {result.recorded_messages:>18} {result.new_messages:>18}")
    if result.recorded_recovered:
        lines.append("recovered recording: compared up to its end")
    part = "of the recovered part " if result.recorded_recovered else ""
    lines.append(
        f"identical  every message {part}(topic, time, payload) and their order"
        if result.identical
        else f"different  {result.first_difference}"
    )
    for change in result.fmu_changes:
        lines.append(f"FMU changed since the recording: {change}")
    lines.append(f"recording  {result.out_path}")
    return "\n".join(lines)


def _short(value: str) -> str:
    try:
        number = float(value)
    except ValueError:
        return value[:18]
    return f"{number:.6g}"
