"""Injection from another host (a network namespace) in flight, on the SITL stack as processes:
every socket of the stack listens on loopback only, so from the other host no TCP port
answers, no UDP datagram (force-disarm) arrives, `contractflight cmd bridge disarm force`
gets no reply, and a Zenoh publisher of setpoints reaches nobody. The vehicle flies on."""
from __future__ import annotations

import time

import pytest

from tests.faults.flight import ROOT, flying
from tests.faults.netns import cli_in, listening_sockets, other_host, run_in
from tests.faults.score import score

pytestmark = [pytest.mark.slow, pytest.mark.netns]

PROBE = """
import socket, sys
sys.path.insert(0, {root!r})
from tests.faults import mavlink_forge as forge
host, open_ports = {host!r}, []
for proto, port in {ports!r}:
    if proto == "tcp":
        s = socket.socket(); s.settimeout(1.0)
        try:
            s.connect((host, port)); open_ports.append(port)
        except OSError:
            pass
        s.close()
    else:
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(20):
            u.sendto(forge.force_disarm(forge.packer(255, 190)), (host, port))
print("OPEN", open_ports)
"""

ZENOH_ROGUE = """
import sys, time
sys.path.insert(0, {root!r})
from schemas.stack import ZenohConfig
from services.runtime.bus import Bus
from services.runtime.session import open_session
from tests.faults.rogue import flood_setpoints
with open_session(ZenohConfig(connect=[{ep!r}], multicast_scouting=True)) as session:
    print("SENT", flood_setpoints(Bus(session, "v1"), 200.0, 2.0, ahead_s=0.02, first_seq=10**8))
"""


def test_injection_from_another_namespace_reaches_nothing(tmp_path, report):
    with other_host() as (ns, host), flying(tmp_path, hover_s=0.5) as fs:
        sockets = listening_sockets(fs.launcher.pid)
        assert sockets, "no listening socket found for the stack"
        exposed = [s for s in sockets if not s[1].startswith("127.")]
        assert not exposed, f"sockets on other addresses than loopback: {exposed}"
        t_fault = time.monotonic()
        ports = sorted({(p, port) for p, _a, port in sockets})
        scan = run_in(ns, PROBE.format(root=str(ROOT), host=host, ports=ports))
        assert scan.returncode == 0, scan.stderr
        assert "OPEN []" in scan.stdout, scan.stdout
        cmd = cli_in(ns, "cmd", "bridge", "disarm", "force", "--timeout", "3", "--connect",
                     f"tcp/{host}:{fs.router_port}")
        assert cmd.returncode != 0, cmd.stdout + cmd.stderr
        rogue = run_in(ns, ZENOH_ROGUE.format(root=str(ROOT), ep=f"tcp/{host}:{fs.router_port}"))
        time.sleep(1.0)
        t_end = time.monotonic()
        sc = score(fs.rec, fs.relay, t_fault, t_end)
        s = fs.rec.last_status()
        report("injection from another namespace (port scan, UDP force-disarm, cmd disarm force, Zenoh setpoints)",
               **sc.row(), listening=len(sockets), cmd_rc=cmd.returncode,
               rogue_rc=rogue.returncode, rogue=(rogue.stdout + rogue.stderr).strip()[-160:])
        assert s.armed and s.offboard and s.failsafe == "", s
        assert not any(not st.armed for t, st in fs.rec.status if t >= t_fault)
        assert sc.max_outside_m == 0.0, sc
        assert not sc.audit, sc.audit[:5]
