"""Fault probes: each run's figures are appended to out/faults/figures.jsonl (the source of
docs/SAFETY.md's ranges)."""
from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

FIGURES = Path(__file__).resolve().parents[2] / "out" / "faults" / "figures.jsonl"


@pytest.fixture
def report(request):
    """report(probe, **figures): one line of this run's figures, printed and kept."""
    def write(probe: str, **figures) -> None:
        FIGURES.parent.mkdir(parents=True, exist_ok=True)
        row = {"probe": probe, "test": request.node.nodeid, "time": time.strftime("%Y-%m-%dT%H:%M:%S"), **figures}
        with FIGURES.open("a") as f:
            f.write(json.dumps(row) + "\n")
        print(json.dumps(row))
    return write
