"""A recording never replaces a file: new ones are created exclusively with a counter in
the name, a named one that exists is refused, and the old file's bytes stay as they were."""
from __future__ import annotations

import datetime

import pytest

from schemas.messages import RangeSample
from services.recorder.mcap_reader import read_recording
from services.recorder.mcap_writer import RecordingExists, RecordingWriter, create_file, new_recording_path

NOW = datetime.datetime(2026, 12, 15, 22, 0, 0, tzinfo=datetime.UTC)


def test_new_recordings_in_the_same_second_get_the_next_counter_and_named_ones_are_refused(tmp_path):
    first, f1 = new_recording_path(tmp_path, "v1", NOW)
    with RecordingWriter(f1, first) as w:
        w.write("cf/v1/fcu/range", RangeSample(stamp_ns=1, distance_m=1.5), 1)
    before = first.read_bytes()
    second, f2 = new_recording_path(tmp_path, "v1", NOW)
    f2.close()
    assert (first.name, second.name) == ("v1-20261215T220000Z-000.mcap", "v1-20261215T220000Z-001.mcap")
    with pytest.raises(RecordingExists):
        create_file(first)
    assert first.read_bytes() == before
    [r] = list(read_recording(first))
    assert r.msg == RangeSample(stamp_ns=1, distance_m=1.5)
