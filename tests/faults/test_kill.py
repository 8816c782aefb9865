"""kill -9 of each service in flight (vo, fusion, mpc, bridge, router) on the SITL stack as
processes: the vehicle ends landed or holding inside the volume (the router: the peers talk
directly, the flight goes on and the launcher restarts the router), and nothing but the MPC's
attitudes and the bridge's level hover/brake reached the autopilot."""
from __future__ import annotations

import signal
import time

import pytest

from tests.faults.flight import children, cmdline, flying, wait
from tests.faults.score import score

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("service", ["mpc", "vo", "fusion", "bridge"])
def test_kill_9_in_flight_ends_safe_inside_the_volume(tmp_path, report, service):
    with flying(tmp_path) as fs:
        t_fault = time.monotonic()
        fs.signal(service, signal.SIGKILL)
        time.sleep(8.0)
        sc = score(fs.rec, fs.relay, t_fault)
        report(f"kill -9 {service}", **sc.row(), mode=fs.rec.last_status().mode)
        assert sc.max_outside_m == 0.0, sc
        assert sc.end, sc
        assert not sc.audit, sc.audit[:5]


def test_kill_9_of_the_router_in_flight_the_flight_goes_on_and_the_router_restarts(tmp_path, report):
    with flying(tmp_path) as fs:
        t_fault = time.monotonic()
        old = fs.signal("router", signal.SIGKILL)
        assert wait(lambda: any(" router " in f" {cmdline(c)} " and c != old for c in children(fs.launcher.pid)), 15), \
            "the launcher did not restart the router"
        t_back = time.monotonic()
        time.sleep(5.0)
        sc = score(fs.rec, fs.relay, t_fault)
        s = fs.rec.last_status()
        report("kill -9 router", **sc.row(), router_back_s=round(t_back - t_fault, 2), mode=s.mode, failsafe=s.failsafe)
        assert sc.max_outside_m == 0.0, sc
        assert not sc.audit, sc.audit[:5]
        if not sc.end:  # not in a safe state: then the MPC still flies it, through the bridge
            assert s.offboard and s.failsafe == "" and s.armed, s
            assert fs.rec.truth[-1][0] > time.monotonic() - 0.5
        reply = fs.command("bridge", "ping", timeout_s=10)   # operator commands work through the new router
        assert reply is not None and reply.ok, reply
