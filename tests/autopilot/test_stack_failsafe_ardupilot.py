"""The failsafe chain on real ArduCopter firmware, the stack as processes
(deploy/stacks/sitl-ardupilot-fcu.toml: ArduCopter's EKF as the source, no camera, the lightest
stack that flies the MPC through the bridge): in a hover at 1 m a service is killed (SIGKILL).
The MPC: the bridge reports dead:mpc, streams the level hover with the brake, asks ArduCopter
for LAND until it reports it. The bridge: the launcher restarts it; the restarted bridge finds
an armed vehicle it did not fly (stream rule: idle only) while ArduCopter's GUID_TIMEOUT holds
level at climb rate 0. Each must end on the ground inside the volume (figures printed:
fault -> failsafe reported, -> LAND reported, -> on the ground and still, -> disarmed).

Two faults of the link and the firmware itself, the same stack:
- a link cut (tests/autopilot/tcp_relay.py between the bridge and SERIAL0 drops every byte
  both ways for CUT_S, the connection kept): the bridge reports link_lost after its
  connection_timeout_s; ArduCopter's GUID_TIMEOUT levels it at climb rate 0, and its GCS
  failsafe (deploy/sitl/fil-ardupilot.parm: the bridge's HEARTBEAT is the GCS it watches)
  lands it FS_GCS_TIMEOUT after the last heartbeat, holding position on its EKF; when the
  link is back the bridge asks for LAND until it is reported, and ArduCopter disarms;
- a firmware restart in flight (`cmd sim firmware_reboot`: ArduCopter ends and starts again,
  its stored parameters kept): the motors stop, the vehicle drops to the ground; the bridge
  finds the restarted firmware (its clock went back: discovery again), which is disarmed, and
  neither arms it nor streams to it."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from tests.autopilot.stack_harness import GROUND_M, SafeState, StackRun, kill_in_flight, safe_state_since, stack_run
from tests.autopilot.tcp_relay import TcpRelay
from tests.autopilot.test_firmware_boots import free_ardupilot_instance

SAFE_MODES = ("LAND", "ALT_HOLD", "LOITER")
CUT_S = 5.0            # longer than the bridge's connection_timeout_s (3 s) and ArduCopter's GUID_TIMEOUT (3 s)


@pytest.mark.parametrize("service", ["mpc", "bridge"])
def test_a_service_killed_in_flight_arducopter_ends_on_the_ground(tmp_path: Path, ardupilot_sitl_bin: Path, capsys,
                                                                  service: str) -> None:
    with stack_run("sitl-ardupilot-fcu.toml", tmp_path, free_ardupilot_instance(), ardupilot_sitl_bin) as run:
        run.wait_ready()
        assert run.obs.wait_until(lambda: len(run.vo) > 50, 90.0), (len(run.vo), run.log_tail())
        run.take_off()
        f = kill_in_flight(run, service, SAFE_MODES)
        with capsys.disabled():
            print(f"\nArduCopter, {service} SIGKILL at 1 m: {f}")
        if service == "mpc":   # the bridge's chain; a killed bridge: its restart's or ArduCopter's own
            assert f.failsafe_s is not None and f.safe_mode_s is not None, (f, run.obs.last_status())
        assert f.ground_s is not None, (f, run.obs.altitude_m())
        assert f.max_ne_m < 2.5, f


def hover_then(run: StackRun, fault, hover_s: float = 2.0) -> SafeState:
    """Take off, hover ``hover_s``, apply ``fault()``; the SafeState timed from the fault."""
    run.wait_ready()
    assert run.obs.wait_until(lambda: len(run.vo) > 50, 90.0), (len(run.vo), run.log_tail())
    run.take_off()
    time.sleep(hover_s)
    s = run.obs.last_status()
    assert s is not None and s.failsafe == "" and s.armed, ("a failsafe before the fault (load?)", s)
    n0, t0 = len(run.obs.truth), time.monotonic()
    fault()
    return safe_state_since(run, t0, n0, SAFE_MODES)


def test_a_link_cut_in_flight_arducopter_lands_when_the_link_is_back(tmp_path: Path, ardupilot_sitl_bin: Path,
                                                                     capsys) -> None:
    n = free_ardupilot_instance()
    with TcpRelay(5760 + 10 * n) as relay:
        def via_relay(text: str) -> str:
            return text.replace('"--url", "tcp:127.0.0.1:5790"', f'"--url", "tcp:127.0.0.1:{relay.port}"')
        with stack_run("sitl-ardupilot-fcu.toml", tmp_path, n, ardupilot_sitl_bin, via_relay) as run:
            f = hover_then(run, lambda: relay.cut(CUT_S))
            reasons = {st.failsafe for st in run.obs.status if st.failsafe}
            with capsys.disabled():
                print(f"\nArduCopter, link cut {CUT_S:.0f} s at 1 m: {f}; failsafes {sorted(reasons)}, "
                      f"bytes dropped {relay.dropped}")
    assert "link_lost" in reasons, reasons
    assert f.failsafe_s is not None and f.safe_mode_s is not None and f.safe_mode_s > CUT_S, f
    assert f.ground_s is not None and f.disarmed_s is not None, f
    assert f.max_ne_m < 2.5, f


def test_a_firmware_restart_in_flight_ends_on_the_ground_and_is_not_flown_again(tmp_path: Path,
                                                                                ardupilot_sitl_bin: Path,
                                                                                capsys) -> None:
    with stack_run("sitl-ardupilot-fcu.toml", tmp_path, free_ardupilot_instance(), ardupilot_sitl_bin) as run:
        replies = []
        f = hover_then(run, lambda: replies.append(run.command("firmware_reboot", service="sim")))
        back = run.obs.wait_until(lambda: (st := run.obs.last_status()) is not None and st.connected, 30.0)
        time.sleep(5.0)   # the bridge has found the restarted firmware: it must not arm it or fly it
        end, height_m = run.obs.last_status(), run.obs.altitude_m()
        with capsys.disabled():
            print(f"\nArduCopter, firmware restart at 1 m: {f}; reply {replies[0] and replies[0].message!r}; "
                  f"bridge connected again {back}, then {end and (end.mode, end.armed, end.failsafe, end.message)}")
    assert replies[0] is not None and replies[0].ok, replies
    assert f.ground_s is not None and f.disarmed_s is not None, f
    assert back and end is not None and end.connected and not end.armed, end
    assert height_m < GROUND_M, height_m
    assert f.max_ne_m < 2.5, f
