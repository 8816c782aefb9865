"""Command-line overrides of SimConfig, shared by the Zenoh node and ``--no-bus``."""
from __future__ import annotations

import argparse

import msgspec

from schemas.toml_io import describe
from services.sim.config import SimConfig


def add_sim_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("simulation (override the --config file)")
    g.add_argument("--personality", choices=["px4", "ardupilot"],
                   help="autopilot to imitate: px4 (UDP 14550 GCS + 14540 offboard) or ardupilot (TCP 5760)")
    g.add_argument("--backend", choices=["builtin", "ardupilot-json", "px4-hil"],
                   help="who flies: builtin (the personality's autopilot), ardupilot-json (real ArduPilot "
                        "SITL on its JSON port), px4-hil (real PX4 SITL on its simulator TCP port)")
    g.add_argument("--json-port", type=int, metavar="PORT",
                   help="ArduPilot JSON UDP port we listen on (its --sim-port-out; 9032 = 9002 + 10 x -I3)")
    g.add_argument("--hil-port", type=int, metavar="PORT",
                   help="PX4 simulator TCP port we listen on (4560 + PX4 instance; default 4563)")
    g.add_argument("--firmware", metavar="PATH",
                   help="start this firmware with the physics: the arducopter binary / PX4 install folder, "
                        "or 'default' ($CF_ARDUPILOT_SITL / $CF_PX4_SITL, else ~/.cache/contractflight/...)")
    g.add_argument("--firmware-instance", type=int, metavar="N",
                   help="SITL instance of the started firmware (ArduPilot: MAVLink TCP 5760 + 10 N; default 3)")
    g.add_argument("--firmware-run-dir", metavar="DIR",
                   help="where the started firmware runs and logs (firmware.log; kept); default a temporary folder")
    g.add_argument("--no-bus", action="store_true",
                   help="MAVLink only: do not open a Zenoh session (no truth/camera topics)")
    g.add_argument("--lockstep", action="store_true",
                   help="time moves only on `step` commands on cmd/sim; published on the clock topic")
    g.add_argument("--speed", type=float, help="real-time pacing factor (sim s per wall s)")
    g.add_argument("--no-camera", action="store_true", help="do not render the downward camera")
    g.add_argument("--vehicle-file", metavar="TOML", help="vehicle file (default deploy/vehicles/hexrotor.toml)")
    g.add_argument("--seed", type=int, help="noise seed")
    g.add_argument("--links", choices=["auto", "udp", "tcp", "both"], help="MAVLink transports")
    g.add_argument("--gcs-port", type=int, metavar="PORT", help="UDP port of the ground station (14550)")
    g.add_argument("--offboard-port", type=int, metavar="PORT", help="UDP port of the offboard API (14540)")
    g.add_argument("--udp-local-ports", type=int, nargs=2, metavar=("GCS", "OFFBOARD"),
                   help="our UDP source ports (18570 14580; 0 = ephemeral)")
    g.add_argument("--tcp-port", type=int, metavar="PORT", help="TCP server port (5760; 0 = ephemeral)")
    g.add_argument("--mavlink", action="append", metavar="URL",
                   help="in-process MAVLink link inproc:NAME (repeatable; lockstep stacks): replaces the ports")
    g.add_argument("--signing-key-file", metavar="FILE",
                   help="file holding the MAVLink 2 signing key (64 hex chars or a passphrase; shared with "
                        "the bridge); unsigned input is then ignored. Never the key itself on a command line")


def apply_sim_arguments(cfg: SimConfig, args: argparse.Namespace) -> SimConfig:
    """cfg with every option that was given on the command line applied."""
    rep = msgspec.structs.replace
    get = lambda name: getattr(args, name, None)  # noqa: E731
    if get("personality"):
        cfg = rep(cfg, personality=args.personality)
    if get("backend"):
        cfg = rep(cfg, backend=args.backend)
    if get("json_port") is not None:
        cfg = rep(cfg, ardupilot_json=rep(cfg.ardupilot_json, port=args.json_port))
    if get("hil_port") is not None:
        cfg = rep(cfg, px4_hil=rep(cfg.px4_hil, port=args.hil_port))
    if get("firmware"):
        cfg = rep(cfg, firmware=rep(cfg.firmware, binary=args.firmware))
    if get("firmware_instance") is not None:
        cfg = rep(cfg, firmware=rep(cfg.firmware, instance=args.firmware_instance))
    if get("firmware_run_dir"):
        cfg = rep(cfg, firmware=rep(cfg.firmware, run_dir=args.firmware_run_dir))
    if get("lockstep"):
        cfg = rep(cfg, clock="lockstep")
    if get("speed"):
        cfg = rep(cfg, speed=args.speed)
    if get("no_camera"):
        cfg = rep(cfg, camera_enabled=False)
    if get("vehicle_file"):
        cfg = rep(cfg, vehicle_file=args.vehicle_file)
    if get("seed") is not None:
        cfg = rep(cfg, seed=args.seed)
    links = cfg.links
    for opt, field in (("links", "use"), ("gcs_port", "gcs_remote_port"),
                       ("offboard_port", "offboard_remote_port"), ("tcp_port", "tcp_port")):
        if get(opt) is not None:
            links = rep(links, **{field: getattr(args, opt)})
    if get("udp_local_ports"):
        links = rep(links, gcs_local_port=args.udp_local_ports[0], offboard_local_port=args.udp_local_ports[1])
    if get("mavlink"):
        links = rep(links, urls=list(args.mavlink))
    cfg = rep(cfg, links=links)
    if get("signing_key_file"):
        cfg = rep(cfg, mavlink=rep(cfg.mavlink, signing_key_file=args.signing_key_file))
    data = msgspec.to_builtins(cfg)
    try:
        return msgspec.convert(data, SimConfig)  # re-validate the overrides
    except msgspec.ValidationError as e:    # names the field and value (speed = -5.0: ...)
        raise ValueError(f"sim command line: {describe(str(e), data)}") from None
