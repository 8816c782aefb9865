"""A setpoint flood from a rogue publisher on loopback (500 Hz, roll 0.45 rad, +2 m/s^2,
apply_at = now + 20 ms: inside the admission window, frame_seq above the MPC's), on the SITL
stack whose bus is unauthenticated on loopback (it says so at start)."""
from __future__ import annotations

import time

import pytest

from tests.faults.flight import fault_stack
from tests.faults.rogue import flood_setpoints
from tests.faults.score import score

pytestmark = pytest.mark.slow


def test_flood_of_plausible_setpoints_on_the_unauthenticated_loopback_bus(tmp_path, report):
    with fault_stack(tmp_path) as fs:
        fs.fly(hover_s=0.5)
        t_fault = time.monotonic()
        sent = flood_setpoints(fs.bus, 500.0, 0.3, ahead_s=0.02, first_seq=10**7)
        time.sleep(6.0)
        sc = score(fs.rec, fs.relay, t_fault)
        s = fs.rec.last_status()
        reached = [x for x in fs.relay.sent if x.forwarded and x.t_s >= t_fault]
        report("setpoint flood 500 Hz x 0.3 s on loopback (unauthenticated)", **sc.row(), injected=sent,
               failsafe=s.failsafe, rejected=s.rejected_setpoints, reached=len(sc.audit), sent_after=len(reached))
