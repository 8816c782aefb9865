"""SIGSTOP of the MPC (0.5 s and 3 s), a MAVLink link cut (2 s and 10 s) and an autopilot
restart (the sim process killed and restarted by the launcher on the same port), each in
flight on the SITL stack as processes: the vehicle ends landed or holding inside the volume,
and only the MPC's attitudes and the bridge's level hover/brake reached the autopilot."""
from __future__ import annotations

import signal
import time

import pytest

from tests.faults.flight import flying, wait
from tests.faults.score import GROUND_M, score

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("stop_s", [0.5, 3.0])
def test_sigstop_of_the_mpc_ends_safe(tmp_path, report, stop_s):
    with flying(tmp_path) as fs:
        t_fault = time.monotonic()
        fs.signal("mpc", signal.SIGSTOP)
        time.sleep(stop_s)
        fs.signal("mpc", signal.SIGCONT)
        time.sleep(8.0 - stop_s)
        sc = score(fs.rec, fs.relay, t_fault)
        report(f"SIGSTOP mpc {stop_s:g} s", **sc.row())
        assert sc.failsafe_s is not None and sc.failsafe_s < stop_s + 1.0, sc   # stale_after 0.25 s, generous
        assert sc.max_outside_m == 0.0, sc
        assert sc.end, sc
        assert not sc.audit, sc.audit[:5]


@pytest.mark.parametrize("cut_s", [2.0, 10.0])
def test_link_cut_ends_safe(tmp_path, report, cut_s):
    with flying(tmp_path) as fs:
        t_fault = time.monotonic()
        fs.relay.cut(cut_s)
        time.sleep(cut_s + 7.0)
        sc = score(fs.rec, fs.relay, t_fault)
        s = fs.rec.last_status()
        report(f"link cut {cut_s:g} s", **sc.row(), mode=s.mode, failsafe=s.failsafe)
        assert sc.max_outside_m == 0.0, sc
        assert sc.end, sc
        assert not sc.audit, sc.audit[:5]
        assert not any(x.forwarded for x in fs.relay.sent if t_fault + 0.05 < x.t_s < t_fault + cut_s - 0.05)


def test_autopilot_restart_is_rediscovered_and_the_new_vehicle_stays_on_the_ground(tmp_path, report):
    with flying(tmp_path, sim_restart=True) as fs:
        t_fault = time.monotonic()
        old = fs.signal("sim", signal.SIGKILL)
        assert wait(lambda: fs.rec.health.get("sim") and fs.rec.health["sim"].pid != old, 30), "sim not restarted"
        t_back = time.monotonic()
        assert wait(lambda: fs.rec.truth[-1][0] > t_back + 0.5, 10)
        assert wait(lambda: (s := fs.rec.last_status()) is not None and s.connected, 15), fs.rec.last_status()
        time.sleep(5.0)
        sc = score(fs.rec, fs.relay, t_fault)
        report("autopilot restart (sim kill -9, restarted)", **sc.row(), rediscovered_s=round(t_back - t_fault, 2))
        after = [m for t, m in fs.rec.truth if t > t_back]
        assert max(-m.position_ned_m[2] for m in after) < GROUND_M        # the rebooted vehicle never took off
        assert not fs.rec.last_status().armed
        assert fs.rec.last_status().connected
        assert sc.max_outside_m == 0.0, sc
        assert not sc.audit, sc.audit[:5]
