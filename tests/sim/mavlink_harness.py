"""Test harness: a Simulator with its MAVLink endpoint paced in real time on a thread,
on ephemeral 127.0.0.1 ports, and a stock pymavlink client on the other side."""
from __future__ import annotations

import contextlib
import socket
import threading
import time

from pymavlink import mavutil

from services.sim.mavlink_endpoint import EndpointConfig, MavlinkEndpoint
from services.sim.mavlink_links import TcpServerLink, UdpLink
from services.sim.realtime import RealTimeRunner
from services.sim.simulator import SimOptions, Simulator

mavlink = mavutil.mavlink


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def running_sim(personality: str = "px4", transport: str = "udp", signing_key: str = "",
                client_key: str | None = None):
    """Yield (sim, endpoint, client). UDP: the sim sends to the client's udpin port like
    PX4 SITL; TCP: the client connects to the sim's server like ArduPilot SITL."""
    sim = Simulator(options=SimOptions(personality=personality, camera_enabled=False, seed=1))
    if transport == "udp":
        port = free_udp_port()
        client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                            source_component=190)
        link = UdpLink(0, ("127.0.0.1", port))
    else:
        link = TcpServerLink(0)
        client = None
    ep = MavlinkEndpoint(sim, [link], EndpointConfig(signing_key=signing_key))
    runner = RealTimeRunner(sim, ep)
    stop = threading.Event()
    thread = threading.Thread(target=runner.run, args=(stop,), daemon=True)
    thread.start()
    try:
        if client is None:
            client = mavutil.mavlink_connection(f"tcp:127.0.0.1:{link.local_address[1]}",
                                                source_system=255, source_component=190)
        if client_key:
            client.setup_signing(signing_key(client_key), sign_outgoing=True)
        assert client.wait_heartbeat(timeout=5) is not None, "no HEARTBEAT from the sim"
        yield sim, ep, client
    finally:
        stop.set()
        thread.join(timeout=5)
        client.close()
        link.close()
        assert not thread.is_alive()


def command(client, cmd: int, *params: float, timeout: float = 3.0):
    """COMMAND_LONG and wait for its COMMAND_ACK; returns the ACK."""
    p = list(params) + [0.0] * (7 - len(params))
    client.mav.command_long_send(1, 1, cmd, 0, *p)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = client.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if m is not None and m.command == cmd:
            return m
    raise AssertionError(f"no COMMAND_ACK for command {cmd}")


def attitude_target(client, roll: float, pitch: float, thrust: float, yaw: float = 0.0) -> None:
    q = _euler_to_quat(roll, pitch, yaw)
    client.mav.set_attitude_target_send(0, 1, 1, 0b00000111, q, 0.0, 0.0, 0.0, thrust)


def _euler_to_quat(roll: float, pitch: float, yaw: float) -> list[float]:
    from scipy.spatial.transform import Rotation
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return [float(w), float(x), float(y), float(z)]


def param(client, name: str, timeout: float = 3.0) -> float:
    client.mav.param_request_read_send(1, 1, name.encode(), -1)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = client.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if m is not None and m.param_id == name:
            return m.param_value
    raise AssertionError(f"no PARAM_VALUE for {name}")


def latest(client, kind: str, store: dict) -> None:
    """Drain the client's socket, keeping the newest message of each type in store."""
    while True:
        m = client.recv_match(blocking=False)
        if m is None:
            return
        store[m.get_type()] = m
        if m.get_type() == "STATUSTEXT":
            store.setdefault("texts", []).append(m.text)


def stream_hold(client, hover: float, target_d: float, seconds: float, store: dict,
                ardupilot_climb: bool = False) -> list[tuple[float, float]]:
    """Act as the companion computer for `seconds`: 50 Hz SET_ATTITUDE_TARGET holding
    target_d (NED) from LOCAL_POSITION_NED. PX4: thrust 0..1 around hover; ArduPilot
    default semantics: thrust = 0.5 + climb-rate demand. Returns (t, z) samples."""
    from tests.sim.hover_client import hold_command
    out, t0, period = [], time.monotonic(), 0.02
    next_t = t0
    while time.monotonic() - t0 < seconds:
        latest(client, "", store)
        pos = store.get("LOCAL_POSITION_NED")
        if pos is None:
            attitude_target(client, 0.0, 0.0, 0.5 if ardupilot_climb else 0.0)
        else:
            p, v = (pos.x, pos.y, pos.z), (pos.vx, pos.vy, pos.vz)
            r, pi, thr = hold_command(p, v, (0.0, 0.0, target_d), hover)
            if ardupilot_climb:  # climb demand [m/s] -> 0.5 + c/(2*2.5) (WPNAV_SPEED_UP 250 cm/s)
                climb = max(-1.5, min(2.5, 1.5 * (pos.z - target_d)))
                thr = 0.5 + climb / (2 * (2.5 if climb >= 0 else 1.5))
            attitude_target(client, r, pi, thr)
            out.append((time.monotonic() - t0, pos.z))
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    return out
