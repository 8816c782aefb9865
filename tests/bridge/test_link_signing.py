"""MAVLink 2 signing on the bridge's link (issue 10): the incoming check verifies the
signature before it records a timestamp, so forged frames carrying the largest timestamp
cannot lock the real peer out (pymavlink's own check records first: shown here on the same
frames); replays are refused per stream; real links must sign by default."""
from __future__ import annotations

import os

import msgspec
import pytest

from bridge.config import LinkConfig
from bridge.link import LinkError, MavLink, mavlink, needs_signing
from schemas.mavlink_protocol import enable_signing, signing_key
from tests.bridge.lockstep_harness import lockstep_bridge, lockstep_config

KEY = "c0ffee" * 10 + "abcd"
MAX_STAMP = 2**48 - 2


def _packer(key: bytes, stamp: int | None = None, link_id: int = 0):
    mav = mavlink.MAVLink(None, 1, 1)
    enable_signing(mav, key, link_id, 1.7e9)
    if stamp is not None:
        mav.signing.timestamp = stamp
    return mav


def _heartbeat(mav) -> bytes:
    return mavlink.MAVLink_heartbeat_message(2, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3, 3).pack(mav)


def _parses(parser, data: bytes) -> bool:
    return any(m.get_type() == "HEARTBEAT" for m in parser.parse_buffer(data) or [])


def test_forged_max_timestamp_frames_do_not_poison_the_stream_but_do_poison_pymavlinks_check():
    key, wrong = signing_key(KEY), signing_key("not the key")
    genuine, forger = _packer(key), _packer(wrong, stamp=MAX_STAMP)
    ours = mavlink.MAVLink(None, 1, 191)
    ours.robust_parsing = True
    check = enable_signing(ours, key, 1, 1.7e9)
    theirs = mavlink.MAVLink(None, 1, 191)                 # pymavlink's check, same key
    theirs.robust_parsing = True
    theirs.signing.secret_key, theirs.signing.timestamp = key, ours.signing.timestamp
    for parser in (ours, theirs):
        assert _parses(parser, _heartbeat(genuine))
    forged = [_heartbeat(forger) for _ in range(3)]
    genuine_next = _heartbeat(genuine)
    for parser in (ours, theirs):
        for f in forged:
            assert not _parses(parser, f)
    assert _parses(ours, genuine_next)                     # the real peer goes on
    assert not _parses(theirs, genuine_next)               # pymavlink: locked out by the forged stamps
    replay = _heartbeat(genuine)
    assert _parses(ours, replay) and not _parses(ours, replay)   # the same frame twice: a replay
    assert check.replays == 1


def test_a_new_stream_more_than_a_minute_behind_is_refused():
    key = signing_key(KEY)
    ours = mavlink.MAVLink(None, 1, 191)
    ours.robust_parsing = True
    enable_signing(ours, key, 1, 1.7e9)
    old = _packer(key, link_id=3)
    old.signing.timestamp = ours.signing.timestamp - 61 * 100_000
    assert not _parses(ours, _heartbeat(old))
    recent = _packer(key, link_id=4)
    recent.signing.timestamp = ours.signing.timestamp - 59 * 100_000
    assert _parses(ours, _heartbeat(recent))


def test_poisoning_frames_on_the_pipe_leave_the_bridge_connected_and_obeyed(tmp_path):
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(KEY + "\n")
    cfg = lockstep_config()
    signed = msgspec.structs.replace(cfg, link=msgspec.structs.replace(cfg.link, signing_key_file=str(key_file)))
    with lockstep_bridge(signed, key=KEY) as h:
        assert h.node.fcu.personality == "px4"
        forger = _packer(signing_key("attacker"), stamp=MAX_STAMP)
        for _ in range(3):
            h.peer.end.send(_heartbeat(forger))
        h.run_for(4.0)                                      # longer than connection_timeout_s
        assert h.node.link.signing_rejects >= 3
        assert h.last_status().connected and h.command("arm").ok and h.peer.armed


def test_real_links_must_sign_by_default(tmp_path):
    assert needs_signing("udpin:0.0.0.0:14540") and needs_signing("/dev/ttyACM0:921600")
    assert needs_signing("tcp:192.168.1.5:5760") and needs_signing("udpout:10.0.0.2:14550")
    assert not needs_signing("udpin:127.0.0.1:14540") and not needs_signing("tcp:localhost:5760")
    assert not needs_signing("inproc:v1-fcu")
    master, slave = os.openpty()                            # a real tty: the serial link of a vehicle
    url = f"{os.ttyname(slave)}:921600"
    try:
        with pytest.raises(LinkError, match="signing is required"):
            MavLink(LinkConfig(url=url), print)
        key_file = tmp_path / "k"
        key_file.write_text(KEY)
        link = MavLink(LinkConfig(url=url, signing_key_file=str(key_file)), print)
        assert link.signed
        link.close()
        off = MavLink(LinkConfig(url=url, signing="off"), print)
        assert not off.signed
        off.close()
    finally:
        os.close(master)
        os.close(slave)
