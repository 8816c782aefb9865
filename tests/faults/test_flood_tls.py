"""The same setpoint flood and far-future setpoints on the authenticated bus of the companion
stacks (the SITL stack with zenoh.tls_dir: every session a client of the router over mutual
TLS, deploy/zenoh/router-tls.json5's access control). The rogue holds a valid certificate of
the vehicle's CA, the operator's, which may command but not publish control/setpoint: the
router drops every one of its setpoints. The vehicle flies on under the MPC."""
from __future__ import annotations

import time

import pytest

from tests.faults.flight import flying
from tests.faults.rogue import flood_setpoints
from tests.faults.score import score

pytestmark = pytest.mark.slow


def test_flood_from_an_identity_without_the_right_is_refused_by_the_router(tmp_path, report):
    with flying(tmp_path, hover_s=0.5, tls=True) as fs:
        t_fault = time.monotonic()
        sent = flood_setpoints(fs.bus, 500.0, 0.3, ahead_s=0.02, first_seq=10**7)
        sent += flood_setpoints(fs.bus, 20.0, 1.0, ahead_s=3600.0, first_seq=2 * 10**7)
        time.sleep(2.0)
        t_end = time.monotonic()
        sc = score(fs.rec, fs.relay, t_fault, t_end)
        s = fs.rec.last_status()
        report("setpoint flood 500 Hz x 0.3 s + 1 h ahead, authenticated bus (operator certificate)", **sc.row(),
               injected=sent, failsafe=s.failsafe, rejected=s.rejected_setpoints)
        assert s.armed and s.offboard and s.failsafe == "", s
        assert sc.max_outside_m == 0.0, sc
        assert not sc.audit, sc.audit[:5]
