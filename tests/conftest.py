"""Shared test setup: tests/ on sys.path for the toy components (``toys:Counter``)."""

import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

ROOT = TESTS.parent


@pytest.fixture(scope="session")
def built_fmus() -> dict:
    """Our FMUs, built (when stale) once per session into fmus/build: ``{name: BuildResult}``."""
    from twin.fmu.build import build_all

    return {r.name: r for r in build_all(ROOT / "fmus")}
