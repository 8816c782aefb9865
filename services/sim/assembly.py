"""Build the simulated vehicle and its MAVLink links from a SimConfig (shared by the
Zenoh node and the standalone command)."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from services.runtime import mavlink_pipe
from services.sim.ardupilot_lockstep import JsonLockstep
from services.sim.config import SimConfig
from services.sim.firmware_links import HilTcpServer, JsonUdpServer
from services.sim.firmware_process import FirmwareProcess, ardupilot_command, default_binary, px4_command, run_folder
from services.sim.mavlink_endpoint import MavlinkEndpoint
from services.sim.mavlink_links import InprocLink, TcpServerLink, UdpLink
from services.sim.px4_airframe import px4_rootfs
from services.sim.px4_lockstep import HilLockstep
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import DEFAULT_VEHICLE_FILE, VehicleConfig, load_vehicle

log = logging.getLogger(__name__)

#: PX4 SITL instance N's simulator_mavlink connects to TCP 4560 + N (init.d-posix/px4-rc.mavlinksim)
PX4_SIM_PORT_BASE = 4560


def build_simulator(cfg: SimConfig) -> Simulator:
    vehicle = load_vehicle(cfg.vehicle_file or DEFAULT_VEHICLE_FILE)
    return Simulator(vehicle, SimOptions(personality=cfg.personality, seed=cfg.seed,
                                         camera_enabled=cfg.camera_enabled,
                                         camera_rate_hz=cfg.camera_rate_hz, camera=cfg.camera,
                                         motors="autopilot" if cfg.backend == "builtin" else "external"))


def build_firmware_link(cfg: SimConfig, sim: Simulator) -> tuple[Any, Any]:
    """(socket server, lockstep core) of a firmware backend (firmware_links.serve runs them)."""
    host = cfg.links.host
    if cfg.backend == "ardupilot-json":
        server: Any = JsonUdpServer(cfg.ardupilot_json.port, host)
        log.info("ArduPilot JSON physics on udp %s:%d (arducopter --model JSON:%s --sim-port-out %d)",
                 *server.local_address, host, server.local_address[1])
        return server, JsonLockstep(sim, cfg.ardupilot_json)
    if cfg.backend == "px4-hil":
        want = PX4_SIM_PORT_BASE + cfg.firmware.instance
        if cfg.firmware.binary and cfg.px4_hil.port != want:
            raise ValueError(f"PX4 instance {cfg.firmware.instance} connects to TCP {want} (4560 + instance, "
                             f"its rcS), not {cfg.px4_hil.port}: give --hil-port {want}")
        server = HilTcpServer(cfg.px4_hil.port, host)
        log.info("PX4 simulator port on tcp %s:%d (PX4 SITL instance %d connects)", *server.local_address,
                 server.local_address[1] - PX4_SIM_PORT_BASE)
        return server, HilLockstep(sim, cfg.px4_hil)
    raise ValueError(f"backend {cfg.backend!r} has no firmware link")


def start_firmware(cfg: SimConfig, server: Any, vehicle: VehicleConfig) -> FirmwareProcess | None:
    """Start cfg.firmware.binary against ``server`` (None when no binary is configured)."""
    fc = cfg.firmware
    if not fc.binary:
        return None
    binary = default_binary(cfg.backend) if fc.binary == "default" else Path(fc.binary).expanduser()
    if not binary.exists():
        script = "build-ardupilot.sh" if cfg.backend == "ardupilot-json" else "build-px4.sh"
        raise FileNotFoundError(f"{cfg.backend} firmware not found at {binary}: build it with deploy/sitl/{script} "
                                "SOURCE_DIR, or give --firmware PATH")
    run_dir, owns = run_folder(fc)
    if cfg.backend == "ardupilot-json":
        argv = ardupilot_command(binary, fc, server.local_address[1], cfg.links.host)
        return FirmwareProcess(argv, run_dir, owns_dir=owns, reboot_argv=[a for a in argv if a != "--wipe"])
    if cfg.backend == "px4-hil":
        work = run_dir / "work"
        work.mkdir(exist_ok=True)
        argv, env = px4_command(binary, fc, px4_rootfs(binary, run_dir, vehicle, fc.params), work)
        return FirmwareProcess(argv, run_dir, env=env, owns_dir=owns)
    raise ValueError(f"backend {cfg.backend!r} cannot start a firmware")


def build_links(cfg: SimConfig) -> list:
    """The in-process links of links.urls, else the personality's SITL ports (see LinksConfig)."""
    lc = cfg.links
    if lc.urls:
        names = [mavlink_pipe.parse_url(u) for u in lc.urls]
        bad = [u for u, n in zip(lc.urls, names, strict=True) if n is None]
        if bad:
            raise ValueError(f"MAVLink URLs must be inproc:NAME (udp/tcp are set by the port options): {bad}")
        log.info("MAVLink in-process: %s", ", ".join(lc.urls))
        return [InprocLink(n) for n in names if n is not None]
    use = lc.use if lc.use != "auto" else ("udp" if cfg.personality == "px4" else "tcp")
    links: list = []
    if use in ("udp", "both"):
        links.append(UdpLink(lc.gcs_local_port, (lc.host, lc.gcs_remote_port), lc.host))
        links.append(UdpLink(lc.offboard_local_port, (lc.host, lc.offboard_remote_port), lc.host))
        log.info("MAVLink UDP: to %s:%d (GCS) from %d, to %s:%d (offboard) from %d", lc.host,
                 lc.gcs_remote_port, links[0].local_address[1], lc.host, lc.offboard_remote_port,
                 links[1].local_address[1])
    if use in ("tcp", "both"):
        links.append(TcpServerLink(lc.tcp_port, lc.host))
        log.info("MAVLink TCP server on %s:%d", lc.host, links[-1].local_address[1])
    return links


def build_endpoint(cfg: SimConfig, sim: Simulator) -> MavlinkEndpoint:
    return MavlinkEndpoint(sim, build_links(cfg), cfg.mavlink)
