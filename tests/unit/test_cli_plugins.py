"""The ``twin`` command without the needle system, with it (its verbs come through the
``twin.verbs`` entry points), and with broken plug-ins (one line each, the other verbs work)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

from twin.cli import VERBS, build_parser, plugin_verbs

ROOT = Path(__file__).resolve().parents[2]
NEEDLE_VERBS = {
    "calibrate": "components.cli.calibrate:register",
    "dataset": "components.cli.dataset:register",
    "train": "components.cli.train:register",
    "evaluate": "components.cli.evaluate:register",
}


def _verbs(help_text: str) -> list[str]:
    """The verb names of ``twin --help``'s subcommand list."""
    lines = help_text.split("positional arguments:")[1].split("options:")[0].splitlines()
    return [line.split()[0] for line in lines if line.startswith("    ") and line[4] != " "]


def test_the_needle_system_registers_its_verbs_through_entry_points():
    assert {ep.name: ep.value for ep in plugin_verbs()} == NEEDLE_VERBS
    warnings: list[str] = []
    parser = build_parser(warn=warnings.append)
    sub = next(a for a in parser._actions if a.dest == "verb")
    assert list(sub.choices) == [*VERBS, *sorted(NEEDLE_VERBS)]
    assert warnings == []


def test_the_framework_alone_lists_its_verbs_and_imports_no_components(tmp_path):
    # twin/ copied on its own, and the third-party packages of this environment without the
    # needle-twin distribution: no components package, no twin.verbs entry points.
    shutil.copytree(ROOT / "twin", tmp_path / "twin", ignore=shutil.ignore_patterns("__pycache__"))
    site = tmp_path / "site"
    site.mkdir()
    for entry in Path(sysconfig.get_paths()["purelib"]).iterdir():
        own = entry.name.startswith(("needle_twin", "__editable__", "_needle_twin"))
        if not own and entry.suffix != ".pth":
            (site / entry.name).symlink_to(entry)
    code = (
        "import sys; sys.path[:0] = [sys.argv[1], sys.argv[2]]\n"
        "import importlib.util, twin.cli\n"
        "assert importlib.util.find_spec('components') is None, 'components is importable'\n"
        "assert not twin.cli.plugin_verbs()\n"
        "try:\n"
        "    twin.cli.main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('components loaded:', any(m.split('.')[0] == 'components' for m in sys.modules))\n"
    )
    result = subprocess.run(
        [sys.executable, "-S", "-c", code, str(tmp_path), str(site)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    assert result.returncode == 0, result.stderr
    assert _verbs(result.stdout) == list(VERBS)
    assert "components loaded: False" in result.stdout
    assert result.stderr == ""


def _broken_plugins(folder: Path) -> dict[str, str]:
    """A distribution with three bad plug-in verbs: a missing module, a register that raises,
    and one that takes a framework verb's name."""
    dist = folder / "broken_verbs-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-verbs\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[twin.verbs]\n"
        "explode = no_such_module_here:register\n"
        "raising = raising_plugin:register\n"
        "run = raising_plugin:register\n"
    )
    (folder / "raising_plugin.py").write_text(
        "def register(sub):\n    raise RuntimeError('the plug-in is broken')\n"
    )
    return {**os.environ, "PYTHONPATH": str(folder)}


def _twin(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "twin", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )


def test_a_broken_plugin_costs_one_line_naming_its_entry_point(tmp_path):
    env = _broken_plugins(tmp_path)
    result = _twin(["--help"], env)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.splitlines() == [
        "twin: verb 'explode' failed to load, entry point explode = no_such_module_here:register "
        "(group twin.verbs of broken-verbs): ModuleNotFoundError: No module named "
        "'no_such_module_here'",
        "twin: verb 'raising' failed to load, entry point raising = raising_plugin:register "
        "(group twin.verbs of broken-verbs): RuntimeError: the plug-in is broken",
        "twin: entry point run = raising_plugin:register (group twin.verbs of broken-verbs): "
        "'run' is a verb of the framework; the plug-in is ignored",
    ]
    assert set(VERBS) | set(NEEDLE_VERBS) <= set(_verbs(result.stdout))

    # the broken verb itself exits 1 with its line; the framework's verbs work
    broken = _twin(["explode", "--anything"], env)
    assert broken.returncode == 1
    assert "Traceback" not in broken.stderr
    explode = [line for line in broken.stderr.splitlines() if "'explode'" in line]
    assert len(explode) == 1 and explode[0].startswith("twin: verb 'explode' failed to load")
    valid = _twin(["validate", "scenarios/gelatin-6dof-smc.yaml"], env)
    assert valid.returncode == 0, valid.stderr
