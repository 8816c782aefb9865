"""The per-peer stream schedule (SET_MESSAGE_INTERVAL rules), on plain integers."""
from __future__ import annotations

from services.sim.mavlink_streams import StreamSchedule

MS = 1_000_000


def test_streams_are_due_at_their_interval_and_a_late_one_catches_up_at_most_one_interval():
    s = StreamSchedule({1: 1.0, 2: 50.0}, now_ns=0)
    assert s.take_due(0) == [1, 2] and s.next_due_ns() == 20 * MS
    assert s.take_due(19 * MS) == [] and s.take_due(20 * MS) == [2]
    assert s.take_due(95 * MS) == [2]                 # due at 40, sent at 95: the backlog is cut
    assert s.next_due_ns() == 75 * MS                 # to one interval behind now, not 60, 80, ...
    assert s.take_due(96 * MS) == [2] and s.next_due_ns() == 95 * MS
    assert s.take_due(96 * MS) == [2] and s.next_due_ns() == 115 * MS   # back on its period


def test_set_interval_stops_restores_and_caps_at_1_khz():
    s = StreamSchedule({2: 50.0}, now_ns=0)
    s.take_due(0)
    s.set_interval(2, 100.0, now_ns=3 * MS)            # 100 us asked: 1 ms granted, due at once
    assert s.interval_us(2) == 1000 and s.take_due(3 * MS) == [2] and s.next_due_ns() == 4 * MS
    s.set_interval(2, -1, now_ns=5 * MS)
    assert s.interval_us(2) == -1 and s.next_due_ns() is None and s.take_due(100 * MS) == []
    s.set_interval(2, 0, now_ns=6 * MS)
    assert s.interval_us(2) == 20000 and s.take_due(6 * MS) == [2]
