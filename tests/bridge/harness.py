"""Test harness of the bridge: the BridgeNode on a worker thread with its own Zenoh
session, a test session beside it, and two kinds of autopilot on real 127.0.0.1 sockets:

- ``PeerAutopilot``: a pymavlink connection the test drives (HEARTBEAT of a chosen
  autopilot type, COMMAND_ACK with a chosen result, telemetry with chosen stamps), which
  records every message the bridge sends with its arrival time (time.monotonic_ns, the
  bridge's stack clock): for timing and content checks;
- ``running_sim``: the sim's Simulator + MavlinkEndpoint paced in real time (services/sim).
"""
from __future__ import annotations

import contextlib
import socket
import threading
import time
from typing import Any

import msgspec

from bridge.config import BridgeConfig, FailsafeConfig, LinkConfig
from bridge.link import mavlink, mavutil
from bridge.node import BridgeNode
from schemas.mavlink_protocol import PX4_MODES, px4_custom_mode
from schemas.messages import Command, CommandReply, VehicleStatus
from schemas.stack import StackConfig, ZenohConfig
from services.runtime.bus import Bus
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.session import open_session
from tests.procs import free_endpoint


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(pred, timeout_s: float = 5.0, step_s: float = 0.01) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return bool(pred())


def bridge_config(url: str, **failsafe) -> BridgeConfig:
    """Defaults with the given URL; failsafe fields overridden (critical: none unless given)."""
    fs = {"critical_services": [], **failsafe}
    return BridgeConfig(link=LinkConfig(url=url), failsafe=FailsafeConfig(**fs))


class PeerAutopilot:
    """A pymavlink autopilot peer on a thread (see the module doc)."""

    def __init__(self, bridge_port: int, autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
                 ack_result: int | None = mavlink.MAV_RESULT_ACCEPTED, custom_mode: int = 0) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{bridge_port}", source_system=1,
                                               source_component=1)
        self.autopilot, self.ack_result, self.custom_mode = autopilot, ack_result, custom_mode
        self.armed = False
        self.cut = False          # the link is cut: nothing sent, everything received dropped
        self.received: list[tuple[int, Any]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> PeerAutopilot:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()

    def send(self, msg) -> None:
        with self._lock:
            self.conn.mav.send(msg)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb and not self.cut:
                next_hb = time.monotonic() + 0.2
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HEXAROTOR, self.autopilot, base,
                                                            self.custom_mode, mavlink.MAV_STATE_STANDBY, 3))
            m = self.conn.recv_match(blocking=True, timeout=0.005)
            if m is None or self.cut:
                continue
            now = time.monotonic_ns()
            with self._lock:
                self.received.append((now, m))
            if m.get_type() == "COMMAND_LONG" and self.ack_result is not None:
                if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and self.ack_result == 0:
                    self.armed = m.param1 > 0.5
                elif m.command == mavlink.MAV_CMD_NAV_LAND and self.ack_result == 0:   # PX4: AUTO.LAND
                    self.custom_mode = px4_custom_mode(*PX4_MODES["AUTO.LAND"])
                elif m.command == mavlink.MAV_CMD_DO_SET_MODE and self.ack_result == 0:  # PX4 main, sub
                    self.custom_mode = px4_custom_mode(int(m.param2), int(m.param3))
                self.send(mavlink.MAVLink_command_ack_message(m.command, self.ack_result, 0, 0, 0, 0))

    def messages(self, kind: str) -> list[tuple[int, Any]]:
        with self._lock:
            return [(t, m) for t, m in self.received if m.get_type() == kind]

    def fly(self) -> None:
        """Report OFFBOARD and armed from the next HEARTBEAT (the bridge then streams the
        setpoints applied after it sees that, with a live producer: bridge/stream.py)."""
        self.custom_mode, self.armed = px4_custom_mode(*PX4_MODES["OFFBOARD"]), True


class BridgeHarness:
    """The bridge node running, plus a test Bus on the session it connects to."""

    def __init__(self, session, bus: Bus, node: BridgeNode, vehicle: str) -> None:
        self.session, self.bus, self.node, self.vehicle = session, bus, node, vehicle
        self.endpoint = ""                  # the test session's Zenoh endpoint (running_bridge sets it)
        self.status: list[VehicleStatus] = []
        self.replies: list[CommandReply] = []
        bus.subscribe(VehicleStatus, self.status.append)
        bus.subscribe("cmd/{service}/reply", self.replies.append, "bridge")
        self._cmd = bus.publisher("cmd/{service}", "bridge")
        self._req = 0

    def command(self, verb: str, argument: str = "", timeout_s: float = 5.0) -> CommandReply | None:
        self._req += 1
        rid = self._req
        self._cmd.put(Command(target="bridge", verb=verb, request_id=rid, argument=argument))
        wait_until(lambda: any(r.request_id == rid for r in self.replies), timeout_s)
        return next((r for r in self.replies if r.request_id == rid), None)

    def last_status(self) -> VehicleStatus:
        """The latest fcu/status; before the first, a disconnected one with no mode."""
        return self.status[-1] if self.status else VehicleStatus(connected=False, armed=False, mode="")


@contextlib.contextmanager
def running_bridge(cfg: BridgeConfig, vehicle: str = "bt"):
    ep = free_endpoint()
    with open_session(ZenohConfig(listen=[ep], shm=False)) as session:
        bus = Bus(session, vehicle, shm=False)
        watcher = LivelinessWatcher(session, vehicle)
        stack = StackConfig(vehicle=vehicle, zenoh=ZenohConfig(connect=[ep], shm=False))
        node = BridgeNode(stack, cfg)
        thread = threading.Thread(target=node.run, name="bridge-node", daemon=True)
        h = BridgeHarness(session, bus, node, vehicle)
        h.endpoint = ep                     # where other processes (a sim) can connect
        thread.start()
        try:
            assert watcher.wait_for("bridge", True, 10), "bridge never came up"
            time.sleep(0.2)  # let the bridge's subscriptions meet ours
            yield h
        finally:
            node.stop()
            thread.join(5)
            watcher.close()
            bus.close()
    assert not thread.is_alive(), "bridge node did not stop"


@contextlib.contextmanager
def running_sim(personality: str = "px4", signing_key: str = "", tcp_port: int = 0):
    """Yield (sim, endpoint, bridge_url): UDP like PX4 SITL (the sim sends to the
    bridge's udpin port), TCP like ArduPilot SITL (the bridge connects)."""
    from services.sim.mavlink_endpoint import EndpointConfig, MavlinkEndpoint
    from services.sim.mavlink_links import TcpServerLink, UdpLink
    from services.sim.realtime import RealTimeRunner
    from services.sim.simulator import SimOptions, Simulator

    sim = Simulator(options=SimOptions(personality=personality, camera_enabled=False, seed=3))
    if personality == "px4":
        port = free_udp_port()
        link: Any = UdpLink(0, ("127.0.0.1", port))
        url = f"udpin:127.0.0.1:{port}"
    else:
        link = TcpServerLink(tcp_port)
        url = f"tcp:127.0.0.1:{link.local_address[1]}"
    ep = MavlinkEndpoint(sim, [link], EndpointConfig(signing_key=signing_key))
    stop = threading.Event()
    thread = threading.Thread(target=RealTimeRunner(sim, ep).run, args=(stop,), daemon=True)
    thread.start()
    try:
        yield sim, ep, url
    finally:
        stop.set()
        thread.join(5)
        link.close()


def replace_failsafe(cfg: BridgeConfig, **kw) -> BridgeConfig:
    return msgspec.structs.replace(cfg, failsafe=msgspec.structs.replace(cfg.failsafe, **kw))
