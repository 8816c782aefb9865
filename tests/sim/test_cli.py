"""`contractflight sim` as a real process: the SITL ports a PX4 / ArduPilot user expects
(ephemeral here so parallel runs do not clash), and the Zenoh topics of the node."""
from __future__ import annotations

import time

from pymavlink import mavutil

from schemas.codec import codec_for
from schemas.messages import CameraFrame, ClockTick, Command, GroundTruth
from schemas.topics import key_for
from tests.procs import free_endpoint, free_port, running, stop
from tests.sim.mavlink_harness import free_udp_port

mavlink = mavutil.mavlink


def _heartbeat(conn, timeout: float = 15.0):
    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout)
    assert hb is not None, "no HEARTBEAT from the sim process"
    return hb


def test_px4_personality_sends_to_gcs_and_offboard_udp_ports():
    gcs, api = free_udp_port(), free_udp_port()
    gcs_conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}")
    api_conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{api}")
    with running("sim", "--no-bus", "--personality", "px4", "--no-camera", "--gcs-port", str(gcs),
                 "--offboard-port", str(api), "--udp-local-ports", "0", "0") as proc:
        for conn in (gcs_conn, api_conn):
            hb = _heartbeat(conn)
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_HEXAROTOR
        assert gcs_conn.recv_match(type="ATTITUDE", blocking=True, timeout=3) is not None
        assert api_conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=3) is not None
        rc, _took = stop(proc)
    assert rc == 0                       # a clean exit on SIGTERM
    gcs_conn.close()
    api_conn.close()


def test_ardupilot_personality_serves_tcp():
    port = free_port()
    with running("sim", "--no-bus", "--personality", "ardupilot", "--no-camera", "--tcp-port", str(port)):
        conn, end = None, time.monotonic() + 15
        while conn is None and time.monotonic() < end:
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", retries=1)
            except OSError:
                time.sleep(0.2)
        assert conn is not None
        hb = _heartbeat(conn)
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0
        conn.close()


def test_node_publishes_truth_and_camera_and_steps_in_lockstep():
    from schemas.stack import ZenohConfig
    from services.runtime.session import open_session

    endpoint = free_endpoint()
    got: dict[str, list] = {"truth": [], "frame": [], "tick": []}
    with running("sim", "--personality", "px4", "--lockstep", "--listen", endpoint, "--vehicle", "t1",
                 "--udp-local-ports", "0", "0", "--gcs-port", str(free_udp_port()),
                 "--offboard-port", str(free_udp_port())):
        with open_session(ZenohConfig(connect=[endpoint])) as s:
            def collect(name: str, typ: type):
                return lambda smp: got[name].append(codec_for(typ).decode(smp.payload.to_bytes()))

            subs = [s.declare_subscriber(key_for(t, "t1"), collect(name, typ))
                    for name, t, typ in (("truth", GroundTruth, GroundTruth), ("frame", "sim/camera", CameraFrame),
                                         ("tick", ClockTick, ClockTick))]
            pub = s.declare_publisher(key_for("cmd/{service}", "t1", "sim"))
            end = time.monotonic() + 20
            while not got["tick"] and time.monotonic() < end:   # until the node is up and stepping
                pub.put(codec_for(Command).encode(Command(target="sim", verb="step", value=0.5)))
                time.sleep(0.5)
            time.sleep(0.5)
            for sub in subs:
                sub.undeclare()
    assert got["tick"], "no ClockTick after step commands"
    tick = got["tick"][0]
    assert tick.step_ns == 500_000_000 and tick.stamp_ns % 500_000_000 == 0
    assert got["truth"] and got["truth"][0].position_ned_m == (0.0, 0.0, 0.0)
    assert got["frame"] and got["frame"][0].stamp_ns % 50_000_000 == 0
    assert (got["frame"][0].width, got["frame"][0].height) == (640, 480)
