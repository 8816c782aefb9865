"""Shared fixtures: synthetic sim flights recorded once per test session."""
from __future__ import annotations

import pytest

from services.profiler.flight_replay import Flight, load_flight
from services.profiler.synth_flight import SynthFlightConfig, record_synthetic_flight


@pytest.fixture(scope="session")
def flight_20s(tmp_path_factory) -> Flight:
    """A 20 s flight at 1 m altitude, 20 Hz frames (seed fixed)."""
    path = tmp_path_factory.mktemp("flights") / "flight20.mcap"
    record_synthetic_flight(path, SynthFlightConfig(duration_s=20.0), seed=11)
    return load_flight(path)


@pytest.fixture(scope="session")
def flight_short(tmp_path_factory) -> Flight:
    """A 5 s flight (for contract and degenerate-frame tests)."""
    path = tmp_path_factory.mktemp("flights") / "flight5.mcap"
    record_synthetic_flight(path, SynthFlightConfig(duration_s=5.0), seed=5)
    return load_flight(path)
