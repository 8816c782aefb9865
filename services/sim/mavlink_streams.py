"""The per-peer telemetry schedule of the sim's MAVLink endpoint, a pure core (no I/O):
which message ids stream to one peer, at which interval, and when each is next due.

Rules (MAVLink MAV_CMD_SET_MESSAGE_INTERVAL): interval -1 stops the stream, 0 restores
the default rate, > 0 is the interval in us (at most 1 kHz here). A (re)set stream is due
at once. A stream sent late is next due one interval after its previous due time, but
never more than one interval in the past (no burst to catch up).
"""
from __future__ import annotations

MIN_INTERVAL_NS = 1_000_000  # 1 kHz


class StreamSchedule:
    """msg id -> interval [ns] and next due instant [ns] (sim time)."""

    def __init__(self, default_rates_hz: dict[int, float], now_ns: int) -> None:
        self.defaults_hz = default_rates_hz
        self.interval_ns = {k: int(1e9 / hz) for k, hz in default_rates_hz.items()}
        self.due_ns = {k: now_ns for k in self.interval_ns}

    def set_interval(self, msg_id: int, interval_us: float, now_ns: int) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL's param2 for msg_id (see the module doc)."""
        if interval_us < 0:
            self.interval_ns.pop(msg_id, None)
            self.due_ns.pop(msg_id, None)
            return
        if interval_us == 0:
            self.interval_ns[msg_id] = int(1e9 / self.defaults_hz[msg_id])
        else:
            self.interval_ns[msg_id] = max(int(interval_us * 1000), MIN_INTERVAL_NS)
        self.due_ns[msg_id] = now_ns

    def interval_us(self, msg_id: int) -> int:
        """The interval [us] (MESSAGE_INTERVAL's answer), -1 when the stream is off."""
        iv = self.interval_ns.get(msg_id)
        return -1 if iv is None else iv // 1000

    def take_due(self, now_ns: int) -> list[int]:
        """The ids due at now_ns, in table order; each is rescheduled."""
        out = []
        for msg_id, iv in self.interval_ns.items():
            due = self.due_ns[msg_id]
            if now_ns < due:
                continue
            self.due_ns[msg_id] = max(due + iv, now_ns - iv)
            out.append(msg_id)
        return out

    def next_due_ns(self) -> int | None:
        """The earliest due instant of any stream (None: nothing streams)."""
        return min(self.due_ns.values(), default=None)
