"""A campaign's output directory and its resume: ``campaign.json`` (the campaign's hash: a
changed campaign is refused) and ``progress.jsonl`` (one fsynced line per finished run).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from twin.campaigns.campaign import Campaign, CampaignError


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
