"""Acceptance helpers: paper_flights.py importable under importlib mode; a 'record' fixture."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from paper_flights import LOG, Run  # noqa: E402


@pytest.fixture
def record(record_property: Any) -> Any:
    """Record a run's figures in the test log and the junit properties (spec: 'record')."""

    def _record(name: str, run: Run) -> None:
        LOG.info("%s: %s", name, run.summary())
        record_property(name, run.summary())
        print(f"[recorded] {name}: {run.summary()}")

    return _record
