"""Spoofed, unsigned and poisoned MAVLink in flight, on the SITL stack as processes with a
signed link (deploy/bridge.toml: a real link must sign; here loopback is signed too):

- to the sim's port from another address: force-disarm, attitude, mode change (its UDP link is
  locked to its first peer, PX4's rule: dropped before parsing);
- to the bridge's port from another address: an autopilot spoof (HEARTBEAT disarmed, HIGHRES_IMU
  of 3 g) with the autopilot's ids (the bridge's lock: dropped, counted);
- on the wire (from the very addresses each side is locked to, as a man in the middle): unsigned
  force-disarm and attitude to the sim, and three frames signed with a wrong key carrying the
  largest timestamp to each side (signature first: the genuine streams are not locked out).

The vehicle flies on under the MPC, armed, offboard, no failsafe, inside the volume; the
attitudes the autopilot was asked for are the MPC's; truth never turns to the marker yaw."""
from __future__ import annotations

import socket
import time

import pytest

from schemas.frames import to_euler
from tests.faults import mavlink_forge as forge
from tests.faults.flight import flying
from tests.faults.score import MARKER_YAW_RAD, score

pytestmark = pytest.mark.slow


def _burst(send, frames: list[bytes], times: int = 20, period_s: float = 0.02) -> None:
    for _ in range(times):
        for f in frames:
            send(f)
        time.sleep(period_s)


def test_spoofed_unsigned_and_poisoned_mavlink_are_refused_in_flight(tmp_path, report):
    with flying(tmp_path, hover_s=0.5) as fs:
        rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rogue.bind(("127.0.0.1", 0))
        gcs = forge.packer(255, 190)
        to_sim = lambda f: rogue.sendto(f, ("127.0.0.1", fs.sim_port))  # noqa: E731
        to_bridge = lambda f: rogue.sendto(f, ("127.0.0.1", fs.bridge_port))  # noqa: E731
        t_fault = time.monotonic()
        # 1. another address, to the sim: unsigned, and signed with a wrong key
        _burst(to_sim, [forge.force_disarm(gcs), forge.marker_attitude(gcs), forge.offboard_mode(gcs)])
        _burst(to_sim, [forge.force_disarm(forge.packer(1, 191, forge.WRONG_KEY, 1))], times=3)
        # 2. another address, to the bridge, with the autopilot's ids
        ap = forge.packer(1, 1)
        _burst(to_bridge, forge.autopilot_spoof(ap, int(time.monotonic() * 1e6)))
        # 3. on the wire: unsigned frames and signing-timestamp poisoning on both sides
        _burst(fs.relay.inject_to_sim, [forge.force_disarm(forge.packer(1, 191)),
                                        forge.marker_attitude(forge.packer(1, 191))])
        _burst(fs.relay.inject_to_sim, [forge.force_disarm(forge.packer(1, 191, forge.WRONG_KEY, 1))], times=3)
        _burst(fs.relay.inject_to_bridge, forge.autopilot_spoof(forge.packer(1, 1, forge.WRONG_KEY, 0), 1), times=3)
        _burst(fs.relay.inject_to_bridge, forge.autopilot_spoof(forge.packer(1, 1), 2))
        rogue.close()
        time.sleep(3.0)
        t_end = time.monotonic()
        sc = score(fs.rec, fs.relay, t_fault, t_end)
        s = fs.rec.last_status()
        report("spoofed / unsigned / poisoned MAVLink (sim and bridge ports, on the wire)", **sc.row(),
               mode=s.mode, failsafe=s.failsafe)
        assert s.connected and s.armed and s.offboard and s.failsafe == "", s
        assert not any(not st.armed or not st.connected for t, st in fs.rec.status if t >= t_fault), \
            "a forged frame disarmed the vehicle or cut the bridge off"
        yaws = [to_euler(m.q_wxyz)[2] for t, m in fs.rec.truth if t >= t_fault]
        assert max(abs(y - MARKER_YAW_RAD) for y in yaws) > 1.0 and min(abs(y - MARKER_YAW_RAD) for y in yaws) > 1.0
        assert sc.max_outside_m == 0.0, sc
        assert not sc.audit, sc.audit[:5]
        # the genuine streams still pass after the poisoning: the MPC's setpoints reach the sim
        assert any(x.forwarded for x in fs.relay.sent if x.t_s > t_end - 1.0)
        assert fs.rec.truth[-1][0] > t_end - 0.5
