"""The import contract of the framework (``[tool.importlinter]`` in pyproject.toml), checked by
import-linter on the real tree, and shown to fail, for the right reason, on a copy of the tree
with one import that breaks it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
CONTRACTS = {
    "twin-layers": "twin's subpackages form layers: each imports only from those below it",
    "twin-alone": "twin (the framework) imports nothing of components (the needle system)",
    "no-circles": "no import circles between the modules of any package of twin",
}


def lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(cwd), "NO_COLOR": "1", "COLUMNS": "200"}
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_every_import_contract_is_kept_by_the_tree():
    result = lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    for name in CONTRACTS.values():
        assert f"{name} KEPT" in result.stdout
    assert "Contracts: 3 kept, 0 broken." in result.stdout


def _copy_tree(dst: Path) -> None:
    def only_python(folder: str, names: list[str]) -> list[str]:
        return [n for n in names if not (n.endswith(".py") or (Path(folder) / n).is_dir())]

    for package in ("twin", "components"):
        shutil.copytree(ROOT / package, dst / package, ignore=only_python)
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")


@pytest.mark.parametrize(
    ("module", "line", "contracts", "reason"),
    [
        # the core reaching up to the CLI: a layer violation, and a circle (the CLI uses the core)
        (
            "twin/core/errors.py",
            "import twin.cli",
            ("twin-layers", "no-circles"),
            "twin.core.errors -> twin.cli",
        ),
        # one of two independent layers importing the other: a layer violation alone
        (
            "twin/fmu/build.py",
            "import twin.bus.lockstep",
            ("twin-layers",),
            "twin.fmu.build -> twin.bus.lockstep",
        ),
        # the framework reaching into the needle system
        (
            "twin/master/scheduler.py",
            "import components.rotations",
            ("twin-alone",),
            "twin.master.scheduler -> components.rotations",
        ),
        # two modules of one package importing each other
        (
            "twin/campaigns/campaign.py",
            "import twin.campaigns.sweep",
            ("no-circles",),
            "No cycles are allowed in twin.campaigns",
        ),
    ],
)
def test_a_deliberate_violation_breaks_its_contract(tmp_path, module, line, contracts, reason):
    _copy_tree(tmp_path)
    path = tmp_path / module
    text = path.read_text()
    head, sep, rest = text.partition("from __future__ import annotations\n")
    path.write_text(head + sep + line + "\n" + rest)
    result = lint_imports(tmp_path)
    assert result.returncode == 1, result.stdout
    broken = [name for name in CONTRACTS.values() if f"{name} BROKEN" in result.stdout]
    assert broken == [CONTRACTS[c] for c in CONTRACTS if c in contracts], result.stdout
    assert reason in " ".join(result.stdout.split()), result.stdout
