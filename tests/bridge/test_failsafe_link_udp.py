"""Link loss over a real UDP socket (issue 10: "link loss is handled with the same chain"):
the bridge on udpin, a pymavlink PX4 peer on its own socket (tests/bridge/harness.py). The
peer goes silent while armed: the bridge latches ``link_lost``, keeps asking for the safe
mode, re-locks onto the peer when it speaks again, and the next request lands it, reported.
Generous waits, no wall-clock speed asserted (the exact instants: test_failsafe_chain.py)."""
from __future__ import annotations

import msgspec

from services.runtime.liveliness import declare_alive
from tests.bridge.harness import PeerAutopilot, bridge_config, free_udp_port, running_bridge, wait_until


def test_a_link_cut_over_udp_while_armed_ends_in_the_safe_mode_once_the_peer_is_back():
    port = free_udp_port()
    cfg = bridge_config(f"udpin:127.0.0.1:{port}", stale_after_s=60.0, safe_mode_after_s=0.5)
    cfg = msgspec.structs.replace(cfg, link=msgspec.structs.replace(cfg.link, connection_timeout_s=1.0))
    with running_bridge(cfg) as h, PeerAutopilot(port) as peer:
        assert wait_until(lambda: h.node.fcu.personality == "px4", 10)
        token = declare_alive(h.session, h.vehicle, "mpc")
        peer.fly()
        assert wait_until(lambda: h.last_status().armed and h.last_status().offboard, 10)
        peer.cut = True
        assert wait_until(lambda: h.last_status().failsafe == "link_lost" and not h.last_status().connected, 10)
        assert wait_until(lambda: h.node.failsafe.safe_mode_requests >= 1, 10)   # asked for into the cut
        peer.cut = False
        assert wait_until(lambda: h.node.failsafe.safe_mode_reported, 20)
        assert wait_until(lambda: h.last_status().mode == "AUTO.LAND", 10) and h.last_status().failsafe == "link_lost"
        assert h.command("reset_failsafe", timeout_s=10).ok               # the link is back: a plain reset
        token.undeclare()
