"""The in-process MAVLink pipe: real MAVLink 2 bytes (packed, signed and parsed by
pymavlink) from one end reach the other end's receiver in order; through a lockstep
node's input_queue they are served at the current stack time, in FIFO order."""
from __future__ import annotations

import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from schemas.stack import StackConfig  # noqa: E402
from services.runtime import mavlink_pipe  # noqa: E402
from services.runtime.lockstep import LockstepStack  # noqa: E402
from services.runtime.node import Node  # noqa: E402

KEY = bytes(range(32))


@pytest.fixture(autouse=True)
def _fresh_pipes():
    mavlink_pipe.reset()
    yield
    mavlink_pipe.reset()


def _packer(key: bytes | None = None, system: int = 255) -> mav.MAVLink:
    p = mav.MAVLink(None, srcSystem=system, srcComponent=190)
    p.robust_parsing = True
    if key is not None:
        p.signing.secret_key, p.signing.link_id, p.signing.sign_outgoing = key, 1, True
        p.signing.timestamp = 1_000_000   # fixed: the same bytes in every run
    return p


class Autopilot(Node):
    """The autopilot end of ``inproc:test-fcu``: parses what arrives, on the executor."""

    service = "ap"

    def setup(self) -> None:
        self.parser = _packer(self.config)
        self.got: list[tuple[int, str]] = []
        self.end = mavlink_pipe.endpoint("test-fcu", "autopilot")
        self.end.set_receiver(self.input_queue(self.on_bytes, maxlen=256))

    def on_bytes(self, data: bytes) -> None:
        for m in self.parser.parse_buffer(data) or []:
            self.got.append((self.clock.now_ns(), m.get_type()))


def _running(key: bytes | None) -> tuple[LockstepStack, Autopilot]:
    stack = LockstepStack(StackConfig())
    ap = Autopilot(stack.stack, key, clock=stack.clock)
    stack.add("ap", ap)
    stack.start()
    return stack, ap


def test_signed_mavlink_bytes_reach_the_other_end_at_the_current_time_in_order():
    stack, ap = _running(KEY)
    companion = mavlink_pipe.endpoint("test-fcu", "companion")
    tx = _packer(KEY)
    stack.run_until(7_000)
    companion.send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(tx))
    companion.send(mav.MAVLink_set_attitude_target_message(1, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(tx))
    assert ap.got == []          # queued: served by the executor, not inside send
    stack.run_until(8_000)
    assert ap.got == [(7_000, "HEARTBEAT"), (7_000, "SET_ATTITUDE_TARGET")]
    assert companion.sent == 2 and companion.dropped == 0
    stack.close()


def test_a_wrong_signing_key_is_rejected_by_the_parser_as_on_a_socket():
    stack, ap = _running(KEY)
    companion = mavlink_pipe.endpoint("test-fcu", "companion")
    companion.send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(_packer(bytes(32))))
    stack.run_for(0.01)
    assert ap.got == [(0, "BAD_DATA")]   # pymavlink's verdict on a bad signature
    assert ap.parser.signing.badsig_count == 1
    stack.close()


def test_bytes_sent_before_a_receiver_wait_for_it_and_the_backlog_is_bounded(monkeypatch):
    monkeypatch.setattr(mavlink_pipe, "BACKLOG", 3)
    companion = mavlink_pipe.endpoint("early", "companion")
    for i in range(5):
        companion.send(bytes([i]))
    got: list[bytes] = []
    mavlink_pipe.endpoint("early", "autopilot").set_receiver(got.append)
    assert got == [b"\x02", b"\x03", b"\x04"] and companion.sent == 5 and companion.dropped == 2
    companion.send(b"\x05")
    assert got[-1] == b"\x05"


def test_each_side_once_per_pipe_and_closed_ends_drop():
    a = mavlink_pipe.endpoint("p", "autopilot")
    with pytest.raises(mavlink_pipe.PipeError, match="already in use"):
        mavlink_pipe.endpoint("p", "autopilot")
    with pytest.raises(mavlink_pipe.PipeError, match="side must be"):
        mavlink_pipe.endpoint("p", "gcs")
    c = mavlink_pipe.endpoint("p", "companion")
    a.close()
    c.send(b"x")
    assert c.dropped == 1
    mavlink_pipe.reset()
    mavlink_pipe.endpoint("p", "autopilot")   # a fresh pipe after reset


def test_inproc_urls():
    assert mavlink_pipe.parse_url("inproc:v1-fcu") == "v1-fcu"
    assert mavlink_pipe.parse_url("udpin:0.0.0.0:14540") is None
    with pytest.raises(mavlink_pipe.PipeError):
        mavlink_pipe.parse_url("inproc:")
