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


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory) -> dict:
    """The test FMUs of tests/fmus/ (every FMI type; an FMI 3.0 one), built once per session
    into a temporary folder: ``{name: path of the .fmu}``."""
    from twin.fmu.build import build_one

    out = tmp_path_factory.mktemp("test-fmus")
    return {
        source.name: build_one(source, out).path
        for source in sorted((TESTS / "fmus").iterdir())
        if (source / "modelDescription.xml").is_file()
    }
