"""``contractflight sim``: the SITL vehicle. With the bus (default) it is a Zenoh node
(sim/truth, sim/camera, clock); with ``--no-bus`` only the MAVLink endpoint runs.

    contractflight sim --personality px4          # UDP 14550 (GCS) + 14540 (offboard)
    contractflight sim --personality ardupilot    # TCP 5760
    contractflight sim --backend ardupilot-json   # physics for real ArduCopter SITL (UDP 9032):
        arducopter -I3 --model JSON:127.0.0.1 --sim-port-out 9032 --defaults copter.parm,copter-hexa.parm,...
    mavproxy.py --master=udp:127.0.0.1:14550      # or --master=tcp:127.0.0.1:5760
"""
from __future__ import annotations

import logging
import threading

from schemas.stack import StackError, load_toml_struct
from services.runtime.node import build_parser, install_signal_handlers, run_node
from services.sim.assembly import build_endpoint, build_firmware_link, build_simulator, start_firmware
from services.sim.config import SimConfig
from services.sim.firmware_loop import FirmwareLoop
from services.sim.node import SimNode
from services.sim.realtime import RealTimeRunner
from services.sim.sim_args import apply_sim_arguments

log = logging.getLogger("cf.sim")


def run_standalone(cfg: SimConfig) -> int:
    """MAVLink-only SITL in real time until SIGINT/SIGTERM."""
    if cfg.clock == "lockstep":
        log.error("--lockstep needs the bus (steps arrive as commands on cmd/sim)")
        return 2
    sim = build_simulator(cfg)
    stop = threading.Event()
    install_signal_handlers(stop.set)

    def discard_frames() -> None:  # no bus: rendered frames have nowhere to go
        sim.drain_frames()

    if cfg.backend != "builtin":
        server, core = build_firmware_link(cfg, sim)
        log.info("sim physics for %s firmware (no bus); Ctrl-C stops", cfg.backend)
        loop = FirmwareLoop(server, core, discard_frames)
        loop.start(lambda: start_firmware(cfg, server, sim.vehicle))
        try:
            while not stop.wait(0.5) and loop.alive():
                pass
        finally:
            log.info("firmware stopped (exit %s)", loop.stop())
        log.info("sim stopped at t=%.1f s", sim.now_ns / 1e9)
        return 0
    endpoint = build_endpoint(cfg, sim)
    log.info("sim %s running (MAVLink only, speed %.1fx); Ctrl-C stops", cfg.personality, cfg.speed)
    try:
        RealTimeRunner(sim, endpoint, cfg.speed, on_tick=discard_frames).run(stop)
    finally:
        for link in endpoint.links:
            link.close()
    log.info("sim stopped at t=%.1f s", sim.now_ns / 1e9)
    return 0


def main(argv: list[str]) -> int:
    parser = build_parser(SimNode, "contractflight sim")
    parser.epilog = __doc__
    args = parser.parse_args(argv)
    if not args.no_bus:
        return run_node(SimNode, argv, "contractflight sim")
    try:
        cfg = load_toml_struct(args.config, SimConfig) if args.config else SimConfig()
    except StackError as e:
        log.error("%s", e)
        return 2
    return run_standalone(apply_sim_arguments(cfg, args))
