"""Ground-station forwarding through the bridge (issue 15, bridge/gcs_forward.py), against
the project's sim as a process (``contractflight sim --personality px4``) on 127.0.0.1 UDP,
the bridge node as it runs in a process (tests/bridge/harness.py), and ground stations from
PyPI: a pymavlink GCS and MAVProxy on ``gcs_url``. Then the rule set, against the scripted
UDP peer, whose armed state the test sets. Generous waits, no wall-clock assertion."""
from __future__ import annotations

import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec
import pytest

from bridge.config import BridgeConfig
from bridge.gcs_forward import GcsRules
from bridge.link import mavlink, mavutil
from tests.bridge.harness import PeerAutopilot, bridge_config, free_udp_port, running_bridge, wait_until
from tests.procs import running, stop
from tests.sim.test_stock_clients import _reader, expect


def _with_gcs(cfg: BridgeConfig, gcs_url: str, **link) -> BridgeConfig:
    return msgspec.structs.replace(cfg, link=msgspec.structs.replace(cfg.link, gcs_url=gcs_url, **link))


@pytest.fixture
def px4_sim_and_bridge():
    """The px4 sim (MAVLink only) sending its offboard link to the bridge, which forwards to
    a ground station expected on udpin 127.0.0.1:<gcs port>; yields (harness, gcs port)."""
    offboard, gcs_of_sim, gcs = free_udp_port(), free_udp_port(), free_udp_port()
    with running("sim", "--personality", "px4", "--no-bus", "--no-camera", "--gcs-port", str(gcs_of_sim),
                 "--offboard-port", str(offboard), "--udp-local-ports", "0", "0") as proc:
        cfg = _with_gcs(bridge_config(f"udpin:127.0.0.1:{offboard}"), f"udpout:127.0.0.1:{gcs}")
        with running_bridge(cfg) as h:
            assert wait_until(lambda: h.node.fcu.personality == "px4", 20), "the bridge found no autopilot"
            yield h, gcs
        assert proc.poll() is None


def test_a_pymavlink_gcs_on_gcs_url_sees_the_autopilots_heartbeat_and_attitude_and_reads_a_parameter(
        px4_sim_and_bridge):
    h, gcs_port = px4_sim_and_bridge
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    try:
        seen: dict[str, object] = {}
        end = time.monotonic() + 20
        next_hb = 0.0
        while time.monotonic() < end and not {"HEARTBEAT", "ATTITUDE", "PARAM_VALUE"} <= seen.keys():
            if time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 0.5
                gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                gcs.mav.param_request_read_send(1, 1, b"MPC_THR_HOVER", -1)
            m = gcs.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_srcSystem() != 1:
                continue
            if m.get_type() == "HEARTBEAT" and m.autopilot != mavlink.MAV_AUTOPILOT_PX4:
                continue
            seen.setdefault(m.get_type(), m)
        assert {"HEARTBEAT", "ATTITUDE", "PARAM_VALUE"} <= seen.keys(), sorted(seen)
        assert seen["PARAM_VALUE"].param_id == "MPC_THR_HOVER"          # type: ignore[attr-defined]
        fwd = h.node.link.gcs
        assert fwd.forwarded > 0 and fwd.to_gcs > 0 and h.node.link.handler_errors == 0
    finally:
        gcs.close()


def test_mavproxy_on_gcs_url_sees_the_autopilot_and_fetches_its_parameters(px4_sim_and_bridge, tmp_path: Path):
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    if not Path(exe).is_file():
        pytest.skip("MAVProxy not installed (pip install MAVProxy)")
    h, gcs_port = px4_sim_and_bridge
    proc = subprocess.Popen([exe, f"--master=udpin:127.0.0.1:{gcs_port}", f"--state-basedir={tmp_path}",
                             "--default-modules=param,misc"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(proc, lines), daemon=True).start()
    seen: list[str] = []
    try:
        expect(lines, "online system 1", seen, 30.0)
        expect(lines, "Received", seen, 30.0)       # "Received N parameters": the list came through
    finally:
        stop(proc)
    assert not any("Traceback" in line for line in seen), seen


def _gcs_msgs():
    return {
        "attitude": mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.9),
        "arm": mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        "mode": mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 6, 0, 0, 0, 0),
        "land": mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0),
        "rates": mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 105, 1e6,
                                                      0, 0, 0, 0, 0),
        "param_set": mavlink.MAVLink_param_set_message(1, 1, b"MPC_THR_HOVER", 0.9, 9),
        "param_read": mavlink.MAVLink_param_request_read_message(1, 1, b"MPC_THR_HOVER", -1),
        "rc": mavlink.MAVLink_rc_channels_override_message(1, 1, *([1500] * 8)),
        "request": mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0,
                                                        0, 0, 0),
        "heartbeat": mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3),
    }


def test_the_rule_set_flying_and_on_the_ground():
    rules, msgs = GcsRules([]), _gcs_msgs()
    flying = {k for k, m in msgs.items() if rules.verdict(m, True) == ""}
    ground = {k for k, m in msgs.items() if rules.verdict(m, False) == ""}
    assert flying == {"param_read", "request", "heartbeat"}
    assert ground == set(msgs) - {"rates"}
    assert "MAV_CMD_COMPONENT_ARM_DISARM while the stack flies" == rules.verdict(msgs["arm"], True)
    allowed = GcsRules(["MAV_CMD_NAV_LAND", "RC_CHANNELS_OVERRIDE"])
    assert {k for k, m in msgs.items() if allowed.verdict(m, True) == ""} == flying | {"land", "rc"}


def test_ground_station_messages_reach_the_autopilot_only_as_the_rules_allow():
    port, gcs_port = free_udp_port(), free_udp_port()
    cfg = _with_gcs(bridge_config(f"udpin:127.0.0.1:{port}"), f"udpin:127.0.0.1:{gcs_port}")
    with running_bridge(cfg) as h, PeerAutopilot(port) as peer:
        assert wait_until(lambda: h.node.fcu.personality == "px4", 10)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
        msgs = _gcs_msgs()
        try:
            def send_all():
                for m in msgs.values():
                    gcs.mav.send(m)

            def received(kind):
                return [m for _, m in peer.messages(kind) if m.get_srcSystem() == 255]

            gcs.mav.send(msgs["heartbeat"])                               # udpin: the first HEARTBEAT locks
            assert wait_until(lambda: h.node.link.gcs.transport.locked, 10)
            peer.armed = True                                              # the stack flies
            assert wait_until(lambda: h.node.fcu.ap.armed, 10)
            n_hb = len(received("HEARTBEAT"))
            send_all()                                                     # in order, the HEARTBEAT last:
            assert wait_until(lambda: len(received("HEARTBEAT")) > n_hb, 10)   # all before it were handled
            assert received("PARAM_REQUEST_READ")
            assert [m.command for m in received("COMMAND_LONG")] == [mavlink.MAV_CMD_REQUEST_MESSAGE]
            assert not received("SET_ATTITUDE_TARGET") and not received("PARAM_SET")
            assert not received("RC_CHANNELS_OVERRIDE") and received("HEARTBEAT")
            dropped = h.node.link.gcs.dropped
            assert dropped["MAV_CMD_COMPONENT_ARM_DISARM while the stack flies"] == 1
            assert dropped["SET_ATTITUDE_TARGET while the stack flies"] == 1
            peer.armed = False                                             # on the ground, no stream
            assert wait_until(lambda: not h.node.fcu.ap.armed, 10)
            send_all()
            assert wait_until(lambda: received("SET_ATTITUDE_TARGET") and received("PARAM_SET"), 10)
            cmds = {m.command for m in received("COMMAND_LONG")}
            assert mavlink.MAV_CMD_COMPONENT_ARM_DISARM in cmds and mavlink.MAV_CMD_DO_SET_MODE in cmds
            assert mavlink.MAV_CMD_SET_MESSAGE_INTERVAL not in cmds             # never
            assert all(m.get_srcComponent() == 190 for m in received("COMMAND_LONG"))
        finally:
            gcs.close()
