"""Twin-made datasets for the learned estimators (seed sections 3.5.1, 3.7.1, 3.8.1).

:func:`make_dataset` runs a scenario with a :class:`~components.estimators.learned.DatasetProbe`
(``scenarios/gelatin-dataset.yaml``) once per steer through the campaign machinery of
:mod:`twin.campaigns` (local workers, ``progress.jsonl`` resume), reads each recording's
``probe/sample`` channel and writes, under the output directory::

    dataset.json     manifest: format, scenario text and path, seed, overrides, the steers of each
                     split (scenario seeds), sample fields, array digests and the dataset hash
    train.npz        the steers of each split (240 / 30 / 30 by default), see :class:`Split`
    val.npz
    test.npz
    campaign/        the campaign: campaign.yaml, progress.jsonl, runs/<key>/*.mcap

Each ``.npz`` holds ``samples`` (float64, shape (N, F): every active row of every steer of the
split, steers one after another, columns :data:`PROBE_FIELDS`), ``offsets`` (int64, shape
(n + 1,): steer ``i`` is ``samples[offsets[i]:offsets[i + 1]]``), ``seeds`` (int64, (n,): the
scenario seed of each steer) and ``targeting_error_mm`` (float64, (n,)). Steer ``s`` uses scenario
seed ``1000 * seed + s``; the split is a permutation drawn from ``seed``. The same arguments give
the same arrays, bit for bit (the hash is over the arrays, not the zip files).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from components.estimators.learned.probe import PROBE_FIELDS
from twin.core.errors import TwinError

FORMAT = "needle-twin.learned-dataset/1"
SPLITS: tuple[str, ...] = ("train", "val", "test")
PROBE_TOPIC = "probe/sample"
SAMPLE_PERIOD_NS = 25_000_000


class DatasetError(TwinError):
    """A dataset cannot be made or read."""


@dataclass(frozen=True)
class Split:
    """One split of a dataset: steers of ``(T_i, F)`` rows, columns :data:`PROBE_FIELDS`."""

    name: str
    samples: np.ndarray
    offsets: np.ndarray
    seeds: np.ndarray
    targeting_error_mm: np.ndarray

    def __len__(self) -> int:
        return len(self.seeds)

    def steer(self, i: int) -> np.ndarray:
        """Rows of steer ``i``, shape ``(T_i, F)``."""
        return self.samples[self.offsets[i] : self.offsets[i + 1]]

    def steers(self) -> list[np.ndarray]:
        return [self.steer(i) for i in range(len(self))]


def column(name: str) -> int:
    """Index of a probe field (``"m5_qx"``); DatasetError naming the fields when unknown."""
    try:
        return PROBE_FIELDS.index(name)
    except ValueError:
        raise DatasetError(
            f"expected a probe field ({', '.join(PROBE_FIELDS)}), got {name!r}"
        ) from None


def columns(prefix: str, names: Sequence[str]) -> list[int]:
    return [column(prefix + n) for n in names]


def steer_seeds(seed: int, n_steers: int) -> list[int]:
    """The scenario seeds of a dataset's steers: ``1000 * seed + s``, ``s = 0 .. n - 1``."""
    return [1000 * int(seed) + s for s in range(n_steers)]


def split_indices(seed: int, sizes: Sequence[int]) -> dict[str, np.ndarray]:
    """A permutation of ``sum(sizes)`` steers drawn from ``seed``, cut into the splits."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))
    order = rng.permutation(int(sum(sizes)))
    cuts = np.cumsum([0, *sizes])
    return {name: np.sort(order[cuts[i] : cuts[i + 1]]) for i, name in enumerate(SPLITS)}


def read_probe(mcap_path: str | Path) -> np.ndarray:
    """The active rows (``phase > 0``) of a recording's ``probe/sample`` channel, shape (T, F)."""
    from twin.recording.reader import open_recording

    recording = open_recording(mcap_path)
    rows = []
    for _, _, message in recording.decoded_messages([PROBE_TOPIC]):
        rows.append([float(message[f]) for f in PROBE_FIELDS])
    if not rows:
        raise DatasetError(f"{mcap_path}: no {PROBE_TOPIC} messages")
    array = np.asarray(rows, dtype=float)
    return array[array[:, column("phase")] > 0.0]


def _digest(arrays: Mapping[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _campaign_yaml(
    scenario: Path, seeds: Sequence[int], overrides: Mapping[str, Mapping[str, Any]]
) -> str:
    fixed = {f"{c}.{p}": v for c, params in overrides.items() for p, v in params.items()}
    data = {
        "name": "learned-dataset",
        "description": "steers of a learned-estimator dataset (written by twin dataset)",
        "scenario": str(scenario.resolve()),
        "seeds": [int(s) for s in seeds],
        "services": "inprocess",
        "record": True,
    }
    if fixed:
        data["fixed"] = fixed
    return json.dumps(data, indent=1) + "\n"


def make_dataset(
    scenario: str | Path,
    out_dir: str | Path,
    *,
    seed: int = 1,
    sizes: Sequence[int] = (240, 30, 30),
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    jobs: int | None = None,
    progress: Callable[[int, int, dict[str, Any] | None], None] | None = None,
) -> dict[str, Any]:
    """Run the steers, write the splits and the manifest; return the manifest.

    Parameters
    ----------
    scenario : path-like
        A scenario with a ``probe`` :class:`DatasetProbe` (``scenarios/gelatin-dataset.yaml``).
    out_dir : path-like
        Output directory (module docstring); a campaign interrupted there is resumed.
    seed : int
        Decides the steers' scenario seeds and the split.
    sizes : 3 ints
        Steers in train, val, test.
    overrides : mapping, optional
        ``{component: {parameter: value}}`` for every steer (``--set``).
    jobs : int, optional
        Worker processes of the campaign.
    progress : callable, optional
        :data:`twin.campaigns.campaign.Progress`.

    Raises
    ------
    DatasetError
        A steer failed or did not finish, or the scenario has no probe.
    """
    from twin.campaigns.campaign import load_campaign
    from twin.campaigns.sweep import run_campaign
    from twin.scenario.load import load_scenario

    scenario = Path(scenario)
    sizes = tuple(int(s) for s in sizes)
    if len(sizes) != 3 or min(sizes) < 1:
        raise DatasetError(
            f"split sizes: expected 3 positive numbers (train val test), got {sizes}"
        )
    overrides = {c: dict(p) for c, p in (overrides or {}).items()}
    loaded = load_scenario(scenario)
    if not any(d.name == "probe" for d in loaded.components):
        raise DatasetError(
            f"{scenario}: expected a component 'probe' "
            "(components.estimators.learned:DatasetProbe), found none"
        )
    out_dir = Path(out_dir)
    campaign_dir = out_dir / "campaign"
    campaign_dir.mkdir(parents=True, exist_ok=True)
    seeds = steer_seeds(seed, sum(sizes))
    campaign_path = campaign_dir / "campaign.yaml"
    campaign_path.write_text(_campaign_yaml(scenario, seeds, overrides), encoding="utf-8")
    result = run_campaign(load_campaign(campaign_path), campaign_dir / "out", jobs, progress)
    by_seed = {int(r["seed"]): r for r in result.rows}
    bad = [
        f"seed {s}: {by_seed.get(s, {}).get('status', 'missing')} "
        f"({by_seed.get(s, {}).get('error') or by_seed.get(s, {}).get('reason', '')})"
        for s in seeds
        if by_seed.get(s, {}).get("status") != "completed"
    ]
    if bad:
        raise DatasetError(f"{len(bad)} steers did not complete: " + "; ".join(bad[:5]))
    steers = [read_probe(by_seed[s]["mcap"]) for s in seeds]
    errors = [float(by_seed[s]["targeting_error_mm"]) for s in seeds]
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "scenario_path": str(scenario),
        "scenario_text": loaded.text,
        "seed": int(seed),
        "sizes": dict(zip(SPLITS, sizes, strict=True)),
        "overrides": overrides,
        "fields": list(PROBE_FIELDS),
        "sample_period_ns": SAMPLE_PERIOD_NS,
        "splits": {},
    }
    digests = {}
    for name, index in split_indices(seed, sizes).items():
        parts = [steers[i] for i in index]
        arrays = {
            "samples": np.concatenate(parts, axis=0),
            "offsets": np.cumsum([0, *(len(p) for p in parts)]).astype(np.int64),
            "seeds": np.array([seeds[i] for i in index], dtype=np.int64),
            "targeting_error_mm": np.array([errors[i] for i in index]),
        }
        np.savez(out_dir / f"{name}.npz", **arrays)
        digests[name] = _digest(arrays)
        manifest["splits"][name] = {
            "file": f"{name}.npz",
            "steers": len(parts),
            "samples": int(arrays["samples"].shape[0]),
            "seeds": arrays["seeds"].tolist(),
            "sha256": digests[name],
            "mean_targeting_error_mm": float(np.mean(arrays["targeting_error_mm"])),
        }
    manifest["dataset_hash"] = hashlib.sha256(
        "".join(digests[n] for n in SPLITS).encode()
    ).hexdigest()
    (out_dir / "dataset.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return manifest


def read_manifest(dataset_dir: str | Path) -> dict[str, Any]:
    path = Path(dataset_dir) / "dataset.json"
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(
            f"{path}: expected a dataset manifest written by twin dataset ({exc})"
        ) from None
    if manifest.get("format") != FORMAT:
        raise DatasetError(f"{path}: expected format {FORMAT!r}, got {manifest.get('format')!r}")
    if manifest.get("fields") != list(PROBE_FIELDS):
        raise DatasetError(
            f"{path}: its sample fields differ from this version's probe "
            f"(expected {len(PROBE_FIELDS)} fields {PROBE_FIELDS[:3]}...); remake the dataset"
        )
    return manifest


def load_split(dataset_dir: str | Path, name: str) -> Split:
    """Read one split; DatasetError when the directory or split is not a dataset's."""
    manifest = read_manifest(dataset_dir)
    if name not in manifest["splits"]:
        raise DatasetError(
            f"{Path(dataset_dir) / 'dataset.json'}: expected a split among "
            f"{', '.join(manifest['splits'])}, got {name!r}"
        )
    with np.load(Path(dataset_dir) / manifest["splits"][name]["file"]) as data:
        arrays = {k: data[k] for k in ("samples", "offsets", "seeds", "targeting_error_mm")}
    if _digest(arrays) != manifest["splits"][name]["sha256"]:
        raise DatasetError(f"{Path(dataset_dir) / name}.npz: its arrays do not match the manifest")
    return Split(name, **arrays)
