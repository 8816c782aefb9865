"""The recorder killed with SIGKILL in the middle of the 30 s SITL flight: the file is
readable without its summary, holds exactly the messages written in whole chunks
(``durable``, fsync'd), each decoding, the same as the first messages of the flight flown
to its end (lockstep: the same flight), and lost at most the one open chunk."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from services.recorder.mcap_reader import read_recording, recording_info

KILL_AT_S = 17.3


def _messages_per_chunk(path) -> list[int]:
    with open(path, "rb") as f:
        return [sum(isinstance(r, Message) for r in breakup_chunk(rec))
                for rec in StreamReader(f, emit_chunks=True).records if isinstance(rec, Chunk)]


def _comparable(path) -> list[tuple[str, int, int, int]]:
    """(channel, log time, seq, stamp) in file order: which message when (measured compute
    times, pid and CPU time differ between two runs of the same flight)."""
    return [(r.topic, r.log_time_ns, r.sequence, r.publish_time_ns) for r in read_recording(path, decode=False)]


@pytest.mark.slow  # a recording process flown in real time, then killed
def test_kill_9_mid_flight_loses_at_most_the_open_chunk(tmp_path, recorded_flight):
    child = subprocess.Popen([sys.executable, "-m", "tests.recorder.crash_child", str(tmp_path), str(KILL_AT_S)],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                             env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        assert child.stdout is not None
        line = child.stdout.readline()
        state = json.loads(line)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(30)
    assert child.returncode == -signal.SIGKILL
    info = recording_info(state["path"])
    assert info.truncated, "no summary: the recorder never closed the file"
    assert info.messages == state["durable"] > 0        # every fsync'd chunk, whole, nothing else
    assert all(r.msg is not None for r in read_recording(state["path"]))   # each decodes
    lost = state["written"] - state["durable"]
    assert 0 <= lost <= max(_messages_per_chunk(recorded_flight.path))   # at most one chunk
    crashed, full = _comparable(state["path"]), _comparable(recorded_flight.path)
    assert crashed == full[:len(crashed)] and len(crashed) > len(full) // 3
