"""Shared test setup: tests/ on sys.path for the toy components (``toys:Counter``)."""

import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))
