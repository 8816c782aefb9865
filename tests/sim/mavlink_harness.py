"""Test harness: a Simulator with its MAVLink endpoint paced in real time on a thread,
on ephemeral 127.0.0.1 ports, and a stock pymavlink client on the other side. Waits are
generous deadlines (a loaded machine is slow, not wrong)."""
from __future__ import annotations

import contextlib
import socket
import threading
import time

from pymavlink import mavutil

from schemas.mavlink_protocol import signing_key as key_bytes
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
    link: UdpLink | TcpServerLink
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
            client.setup_signing(key_bytes(client_key), sign_outgoing=True)
        assert client.wait_heartbeat(timeout=20) is not None, "no HEARTBEAT from the sim"
        yield sim, ep, client
    finally:
        stop.set()
        thread.join(timeout=5)
        client.close()
        link.close()
        assert not thread.is_alive()


def command(client, cmd: int, *params: float, timeout: float = 20.0):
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


def param(client, name: str, timeout: float = 20.0) -> float:
    client.mav.param_request_read_send(1, 1, name.encode(), -1)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = client.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if m is not None and m.param_id == name:
            return m.param_value
    raise AssertionError(f"no PARAM_VALUE for {name}")
