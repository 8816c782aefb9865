"""A setpoint flood from a rogue publisher on loopback (500 Hz for 0.3 s, roll 0.45 rad,
+2 m/s^2, apply_at = now + 20 ms: inside the admission window, frame_seq above the MPC's), on
the SITL stack whose bus is unauthenticated on loopback (it says so at start). The bridge's
admission cannot tell these from the MPC's: they are flown, the vehicle leaves the volume by
up to a few tenths of a metre; the MPC's own setpoints are then out of sequence, so the stale
timer (on applied setpoints) fires and the safe mode lands it. Refusing the flood itself takes
the authenticated bus of the companion stacks (test_flood_tls.py)."""
from __future__ import annotations

import time

import pytest

from tests.faults.flight import flying
from tests.faults.rogue import flood_setpoints
from tests.faults.score import score

pytestmark = pytest.mark.slow


def test_flood_of_plausible_setpoints_on_the_unauthenticated_loopback_bus(tmp_path, report):
    with flying(tmp_path, hover_s=0.5) as fs:
        t_fault = time.monotonic()
        sent = flood_setpoints(fs.bus, 500.0, 0.3, ahead_s=0.02, first_seq=10**7)
        time.sleep(6.0)
        sc = score(fs.rec, fs.relay, t_fault)
        s = fs.rec.last_status()
        t_flood_end = t_fault + 0.3
        tilted = [float(a.split(":")[0][2:]) for a in sc.audit if "the injected attitude" in a]
        row = sc.row()
        row["audit"] = len(sc.audit)
        report("setpoint flood 500 Hz x 0.3 s on loopback (unauthenticated)", **row, injected=sent,
               failsafe=s.failsafe, rejected=s.rejected_setpoints, injected_reached=len(tilted),
               injected_last_after_flood_s=round(max(tilted) - t_flood_end, 3) if tilted else None)
        # what the unauthenticated bus cannot refuse: the flood is flown (only the companion stack's
        # access control refuses it: test_flood_tls). What the bridge does: the stale timer runs on
        # applied setpoints, so the rogue's attitude stops with the flood and the failsafe lands it.
        assert sc.failsafe_s is not None and sc.failsafe_s < 3.0, sc
        assert sc.end in ("disarmed", "ground") or sc.end.startswith("hold"), sc
        assert not tilted or max(tilted) < t_flood_end + 1.0, "the injected tilt outlived the flood"
        assert not [a for a in sc.audit if "never published" in a], sc.audit[:5]
