"""Data set file of the profiler: a recording (services/recorder, MCAP, the project's one
format) of the frames, IMU, attitude, range and truth of one flight. ``contractflight
record`` makes one from the live bus; services/profiler/synth_flight.py and sitl_flight.py
write generated flights with ``DatasetWriter``; ``read_records`` gives them back, in file
order, up to a torn tail (a recording cut by a crash).
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from schemas import messages as m
from services.recorder.mcap_reader import bus_messages
from services.recorder.mcap_writer import RecordingWriter, create_file

#: the vehicle name of generated data sets' keys
VEHICLE = "dataset"


class DatasetWriter:
    """Writes messages of a generated flight to a new recording file (never overwriting
    one); each is logged at its own stamp. Use as a context manager."""

    def __init__(self, path: str | Path, vehicle: str = VEHICLE) -> None:
        self.path, self.vehicle = Path(path), vehicle
        self._w = RecordingWriter(create_file(path), path, foxglove=False)

    @property
    def count(self) -> int:
        return self._w.count

    def write(self, topic: str, msg: m.Message) -> None:
        """One message on the key suffix ``topic`` (``sim/camera``)."""
        self._w.write(f"cf/{self.vehicle}/{topic}", msg, msg.stamp_ns)

    def flush(self) -> None:
        self._w.flush()

    def close(self) -> None:
        self._w.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_records(path: str | Path) -> Iterator[tuple[str, m.Message]]:
    """(key suffix, decoded message) of every bus channel of a recording, in file order."""
    for key, msg in bus_messages(path):
        yield key.split("/", 2)[2], msg
