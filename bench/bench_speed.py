"""Issue 17's speed figures beside the code they started from, measured in one run, interleaved.

- ``rtf``: invivo-lung-breathhold and gelatin-6dof-smc in the default mode (services called
  directly, recorded), the real-time factor as ``twin run --json`` reports it (startup
  included) and the CPU seconds of the whole ``twin run`` process (imports included: the figure
  that other load on the machine changes least), best of ``--repeat``, baseline and this tree
  alternating; the recorded messages of the two are compared (they must be equal);
- ``campaign``: Fig 3.6's campaign (``campaigns/fig-3-6.yaml``, 240 runs) with two workers,
  wall and CPU seconds, and the two results tables compared cell by cell
  (``tools/compare_campaign_tables.py``);
- ``suite``: the README's test command (``python -m pytest -q -n auto`` here, the baseline's own
  ``python -m pytest -q``): wall and CPU seconds and the test counts.

The baseline is a git revision (``--baseline``, default :data:`BASELINE`, the commit issue 17
started from) exported with ``git archive`` into a temporary folder, its FMUs built there by its
own ``twin fmus build``, and run with its own code (``PYTHONPATH`` on the export) in this venv.
Each figure runs as a subprocess; CPU seconds are the subprocess tree's (``RUSAGE_CHILDREN``).

    python bench/bench_speed.py [--only rtf,campaign,suite] [--repeat 3] [--baseline REV]

``bench/run_all.py --only speed`` and ``--only suite`` print the same rows in its table.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
BASELINE = "9a8d7fc"
"""The main-branch commit issue 17 started from (its figures are the issue's baselines)."""

INVIVO = "scenarios/invivo-lung-breathhold.yaml"
GELATIN = "scenarios/gelatin-6dof-smc.yaml"
FIG_3_6 = "campaigns/fig-3-6.yaml"
RTF_TARGETS = {INVIVO: 20.0, GELATIN: 100.0}
CAMPAIGN_TARGET_S = 60.0
SUITE_TARGET_S = 300.0
SECTIONS = ("rtf", "campaign", "suite")


@dataclass
class Tree:
    """A source tree to measure: this checkout, or the baseline's export."""

    label: str
    root: Path

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["PYTHONPATH"] = str(self.root)
        return env


@dataclass
class Measured:
    wall_s: float
    cpu_s: float
    stdout: str
    returncode: int


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def measure(tree: Tree, command: list[str], timeout_s: float = 3600.0) -> Measured:
    """Run ``command`` in ``tree`` (its code first on the path); wall and CPU seconds of the
    process and everything it waited for."""
    cpu = _children_cpu()
    started = time.perf_counter()
    done = subprocess.run(
        command,
        cwd=tree.root,
        env=tree.env(),
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    wall = time.perf_counter() - started
    return Measured(wall, _children_cpu() - cpu, done.stdout + done.stderr, done.returncode)


def export_baseline(rev: str, into: Path) -> Tree:
    """``git archive rev`` unpacked into ``into``, with its FMUs built by its own code."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", rev],
        capture_output=True,
        check=True,
    ).stdout
    tar = into / "baseline.tar"
    tar.write_bytes(archive)
    root = into / f"baseline-{rev}"
    with tarfile.open(tar) as archive_file:
        archive_file.extractall(root, filter="data")
    tree = Tree(f"baseline {rev}", root)
    built = measure(tree, [sys.executable, "-m", "twin", "fmus", "build"])
    if built.returncode != 0:
        raise RuntimeError(f"building the baseline's FMUs failed:\n{built.stdout[-2000:]}")
    return tree


def this_tree() -> Tree:
    built = measure(Tree("this tree", ROOT), [sys.executable, "-m", "twin", "fmus", "build"])
    if built.returncode != 0:
        raise RuntimeError(f"building the FMUs failed:\n{built.stdout[-2000:]}")
    return Tree("this tree", ROOT)


def _last_json(text: str) -> dict:
    for line in reversed(text.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"no JSON line in the output:\n{text[-2000:]}")


def message_digest(mcap: Path) -> tuple[int, str]:
    """Count and SHA-256 of every message (topic, log time, payload) in file order."""
    from mcap.reader import make_reader

    digest = hashlib.sha256()
    count = 0
    with mcap.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            digest.update(f"{channel.topic} {message.log_time} ".encode() + message.data + b"\n")
            count += 1
    return count, digest.hexdigest()


def run_rtf(tree: Tree, scenario: str, out: Path) -> tuple[float, float, tuple[int, str]]:
    """(RTF as twin run reports it, CPU s of the process, message digest) of one run."""
    out.mkdir(parents=True, exist_ok=True)
    done = measure(
        tree, [sys.executable, "-m", "twin", "run", scenario, "--out", str(out), "--json"]
    )
    if done.returncode != 0:
        raise RuntimeError(f"{tree.label}: twin run {scenario} failed:\n{done.stdout[-2000:]}")
    result = _last_json(done.stdout)
    digest = message_digest(Path(result["mcap"]))
    Path(result["mcap"]).unlink()
    return float(result["real_time_factor"]), done.cpu_s, digest


def rtf_rows(trees: list[Tree], repeat: int, out: Path) -> list[dict]:
    rows = []
    for scenario in (INVIVO, GELATIN):
        best = {t.label: (0.0, float("inf")) for t in trees}
        digests = {}
        for i in range(repeat):
            for tree in trees:  # interleaved: drift and other load hit both alike
                _log(f"rtf {Path(scenario).stem} {tree.label} ({i + 1}/{repeat})")
                rtf, cpu, digest = run_rtf(tree, scenario, out / f"{tree.root.name}-{i}")
                old = best[tree.label]
                best[tree.label] = (max(old[0], rtf), min(old[1], cpu))
                digests[tree.label] = digest
        (base_rtf, base_cpu), (rtf, cpu) = best[trees[0].label], best[trees[1].label]
        name = Path(scenario).stem
        target = RTF_TARGETS[scenario]
        same = digests[trees[0].label] == digests[trees[1].label]
        rows += [
            _row(
                f"{name} RTF, recorded, default mode (best of {repeat})",
                rtf,
                "x",
                f"{trees[0].label}: RTF",
                base_rtf,
                f">= {target:g}",
                rtf >= target,
            ),
            _row(f"{name} RTF / baseline RTF (same run)", rtf / base_rtf, "x"),
            _row(
                f"{name}: CPU s of the twin run process (min of {repeat})",
                cpu,
                "s",
                f"{trees[0].label}: CPU s",
                base_cpu,
            ),
            _row(f"{name}: baseline CPU / this CPU", base_cpu / cpu, "x"),
            _row(
                f"{name}: recorded messages equal to the baseline's "
                f"({digests[trees[1].label][0]:,} messages)",
                1.0 if same else 0.0,
                "bool",
                target="equal",
                met=same,
            ),
        ]
    return rows


def campaign_rows(trees: list[Tree], jobs: int, out: Path) -> list[dict]:
    found = {}
    for tree in trees:
        _log(f"campaign fig-3-6 {tree.label}")
        folder = out / f"fig-3-6-{tree.root.name}"
        done = measure(
            tree,
            [sys.executable, "-m", "twin", "sweep", FIG_3_6, "--out", str(folder)]
            + ["--jobs", str(jobs), "--restart", "--json"],
        )
        if done.returncode != 0:
            raise RuntimeError(f"{tree.label}: twin sweep failed:\n{done.stdout[-2000:]}")
        found[tree.label] = (done, folder / "results.csv")
    (base, base_csv), (new, new_csv) = (found[t.label] for t in trees)
    compared = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "compare_campaign_tables.py")]
        + [str(base_csv), str(new_csv)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    equal = compared.returncode == 0
    return [
        _row(
            f"Fig 3.6 campaign (240 runs), {jobs} workers, wall",
            new.wall_s,
            "s",
            f"{trees[0].label}: wall s",
            base.wall_s,
            f"<= {CAMPAIGN_TARGET_S:g}",
            new.wall_s <= CAMPAIGN_TARGET_S,
        ),
        _row("Fig 3.6 campaign: baseline wall / this wall", base.wall_s / new.wall_s, "x"),
        _row(
            "Fig 3.6 campaign: CPU s of the sweep and its workers",
            new.cpu_s,
            "s",
            f"{trees[0].label}: CPU s",
            base.cpu_s,
        ),
        _row(
            "Fig 3.6 campaign: table equal to the baseline's (" + _first_line(compared) + ")",
            1.0 if equal else 0.0,
            "bool",
            target="equal",
            met=equal,
        ),
    ]


def _first_line(done: subprocess.CompletedProcess) -> str:
    lines = (done.stdout + done.stderr).strip().splitlines()
    return lines[0][:60] if lines else ""


_COUNTS = re.compile(r"(\d+) (passed|failed|skipped|errors?|xfailed|xpassed|deselected)")


def _counts(text: str) -> dict[str, int]:
    found: dict[str, int] = {}
    for line in text.strip().splitlines()[-5:]:
        for number, kind in _COUNTS.findall(line):
            found[kind] = int(number)
    return found


def suite_rows(trees: list[Tree]) -> list[dict]:
    commands = {
        trees[0].label: [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"],
        trees[1].label: [sys.executable, "-m", "pytest", "-q", "-n", "auto"]
        + ["-p", "no:cacheprovider"],
    }
    found = {}
    for tree in trees:
        _log(f"suite {tree.label}: {' '.join(commands[tree.label][1:])}")
        found[tree.label] = measure(tree, commands[tree.label], timeout_s=4 * 3600.0)
    base, new = (found[t.label] for t in trees)
    base_counts, new_counts = _counts(base.stdout), _counts(new.stdout)
    ran = sum(new_counts.get(k, 0) for k in ("passed", "failed", "skipped", "xfailed"))
    ran_base = sum(base_counts.get(k, 0) for k in ("passed", "failed", "skipped", "xfailed"))
    return [
        _row(
            f"the README's test command, wall ({new_counts.get('passed', 0)} passed, "
            f"{new_counts.get('failed', 0)} failed)",
            new.wall_s,
            "s",
            f"{trees[0].label}: wall s ({base_counts.get('passed', 0)} passed)",
            base.wall_s,
            f"< {SUITE_TARGET_S:g} idle",
            new.wall_s < SUITE_TARGET_S,
        ),
        _row(
            "the README's test command, CPU s (pytest and its workers and children)",
            new.cpu_s,
            "s",
            f"{trees[0].label}: CPU s",
            base.cpu_s,
        ),
        _row(
            "tests run (passed, failed, skipped), this tree / baseline",
            float(ran),
            "tests",
            f"{trees[0].label}: tests",
            float(ran_base),
            ">= baseline",
            ran >= ran_base,
        ),
    ]


def _row(
    figure: str,
    value: float,
    unit: str,
    baseline: str = "",
    baseline_value: float | None = None,
    target: str = "",
    met: bool | None = None,
) -> dict:
    return {
        "section": "speed",
        "figure": figure,
        "value": value,
        "unit": unit,
        "baseline": baseline,
        "baseline_value": baseline_value,
        "target": target,
        "met": met,
    }


def _log(text: str) -> None:
    print(f"  .. {text}", file=sys.stderr, flush=True)


def run_sections(sections: Iterable[str], repeat: int, baseline: str, jobs: int = 2) -> list[dict]:
    """The rows of the given sections (each dict has run_all.Row's fields)."""
    with tempfile.TemporaryDirectory(prefix="bench-speed-") as tmp:
        out = Path(tmp)
        trees = [export_baseline(baseline, out), this_tree()]
        rows: list[dict] = []
        for section in sections:
            if section == "rtf":
                rows += rtf_rows(trees, repeat, out / "rtf")
            elif section == "campaign":
                rows += campaign_rows(trees, jobs, out / "campaign")
            elif section == "suite":
                rows += [dict(r, section="suite") for r in suite_rows(trees)]
            else:
                raise ValueError(f"unknown section {section!r} (known: {', '.join(SECTIONS)})")
        return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="rtf,campaign", help=f"of {', '.join(SECTIONS)}")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs (rtf)")
    parser.add_argument("--baseline", default=BASELINE, help="git revision to compare with")
    parser.add_argument("--json", action="store_true", help="print the rows as one JSON line")
    args = parser.parse_args(argv)
    sections = [s.strip() for s in args.only.split(",") if s.strip()]
    rows = run_sections(sections, args.repeat, args.baseline)
    for r in rows:
        base = "" if r["baseline_value"] is None else f"{r['baseline_value']:,.2f}"
        met = "" if r["met"] is None else ("yes" if r["met"] else "NO")
        print(f"{r['figure'][:90]:<90} {r['value']:>10,.2f} {base:>10}  {r['target']:<10} {met}")
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
