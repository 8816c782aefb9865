"""One recorded 30 s SITL flight (lockstep, record = true) shared by the recorder's tests."""
from __future__ import annotations

import logging
from pathlib import Path

import pytest

from tests.recorder.flights import fly_recorded, the_recording


class RecordedFlight:
    def __init__(self, path: Path, published: dict[str, int]) -> None:
        self.path, self.published = path, published


@pytest.fixture(scope="session")
def recorded_flight(tmp_path_factory) -> RecordedFlight:
    """The 30 s flight's recording, and how many messages each key carried (a tap of its own)."""
    for name in ("cf", "services", "bridge"):
        logging.getLogger(name).setLevel(logging.WARNING)
    directory = tmp_path_factory.mktemp("recordings")
    published: dict[str, int] = {}

    def count(key: str, _msg) -> None:
        published[key] = published.get(key, 0) + 1

    fly_recorded(directory, 30.0, on_stack=lambda stack: stack.tap_all(count))
    return RecordedFlight(the_recording(directory), published)
