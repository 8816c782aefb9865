"""A link cut in flight on real PX4 SITL firmware (deploy/stacks/sitl-px4-truth.toml, the
stack as processes): a UDP relay (tests/faults/relay.py) takes PX4's offboard port 14540 + N and
forwards to the bridge on a free port; in a hover at 1 m it drops every datagram both ways for
CUT_S. PX4 loses the setpoint stream and takes its offboard-loss action after COM_OF_LOSS_T
(deploy/autopilots/px4: AUTO.LAND); the bridge reports link_lost after its
connection_timeout_s. When the link is back the vehicle is landing or landed, the bridge sees
the safe mode, and PX4 disarms on the ground (figures printed: fault -> failsafe reported, ->
a safe mode reported, -> on the ground and still, -> disarmed)."""
from __future__ import annotations

import time
from pathlib import Path

from tests.autopilot.stack_harness import safe_state_since, stack_run
from tests.autopilot.test_firmware_boots import free_px4_instance
from tests.bridge.harness import free_udp_port
from tests.faults.relay import MavRelay

CUT_S = 5.0          # longer than the bridge's connection_timeout_s (3 s) and PX4's COM_OF_LOSS_T
SAFE_MODES = ("AUTO.LAND", "AUTO.LOITER")


def test_a_link_cut_in_flight_px4_lands_and_disarms(tmp_path: Path, px4_sitl_dir: Path, capsys) -> None:
    n = free_px4_instance()
    bridge_port = free_udp_port()
    relay = MavRelay(bridge_port, sim_port=14540 + n)

    def via_relay(text: str) -> str:   # the bridge behind the relay, on an ephemeral port (not 145xx: stack_copy's)
        assert '"--url", "udpin:127.0.0.1:14543"' in text
        return text.replace('"--url", "udpin:127.0.0.1:14543"', f'"--url", "udpin:127.0.0.1:{bridge_port}"')

    try:
        with stack_run("sitl-px4-truth.toml", tmp_path, n, px4_sitl_dir, via_relay) as run:
            run.wait_ready()
            run.take_off()
            time.sleep(2.0)
            s = run.obs.last_status()
            assert s is not None and s.failsafe == "" and s.armed, ("a failsafe before the fault (load?)", s)
            n0, t0 = len(run.obs.truth), time.monotonic()
            relay.cut(CUT_S)
            f = safe_state_since(run, t0, n0, SAFE_MODES)
            reasons = {st.failsafe for st in run.obs.status if st.failsafe}
            with capsys.disabled():
                print(f"\nPX4, link cut {CUT_S:.0f} s at 1 m: {f}; failsafes {sorted(reasons)}")
    finally:
        relay.close()
    assert "link_lost" in reasons, reasons
    assert f.safe_mode_s is not None and f.ground_s is not None and f.disarmed_s is not None, f
    assert f.max_ne_m < 2.5, f
