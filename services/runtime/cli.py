"""`contractflight`: one command, one subcommand per tool or service.

Each subcommand lives in its own module exposing ``main(argv: list[str]) -> int`` with
its own argparse parser (so ``contractflight sim --help`` is the sim's own help); this
file only dispatches, importing the module lazily.
"""
from __future__ import annotations

import importlib
import logging
import os
import sys

#: subcommand -> (module with main(argv), one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("services.runtime.demo", "set-up check and demo flight; prints the result"),
    "up": ("services.runtime.launcher", "start a stack's services (--stack FILE) and supervise them"),
    "router": ("services.runtime.router_cmd", "run a Zenoh router in-process (stands in for zenohd)"),
    "keys": ("services.runtime.keys_cmd", "make a vehicle's CA, TLS certificates and MAVLink signing key"),
    "echo": ("services.runtime.echo_cmd", "print live messages of a topic, decoded (like ros2 topic echo)"),
    "status": ("services.runtime.status_cmd", "live table of every node's health and liveliness"),
    "cmd": ("services.runtime.cmd_cmd", "send a command to a service (e.g. `cmd bridge arm`) and print the reply"),
    "selfcheck": ("services.runtime.selfcheck", "bus self-check: typed ping-pong between two processes"),
    "sim": ("services.sim.cli", "SITL hexrotor + autopilot (PX4/ArduPilot MAVLink) + downward camera"),
    "camera": ("services.camera.cli", "camera ingest (OpenCV device/file/URL or sim camera); calibrate"),
    "vo": ("services.vo.cli", "contract visual odometry, or the truth-injected contract estimator"),
    "profile": ("services.profiler.profile_cli", "profile the VO over a data set; write the contract profile"),
    "record": ("services.recorder.node", "record the bus (every key by default) to a new MCAP file"),
    "replay": ("services.recorder.replay", "republish a recording into the bus, in real time or in lockstep"),
    "report": ("services.recorder.report_cli", "a recording's flight figures (PNG) and summary (--json)"),
    "viz": ("services.recorder.viz", "Foxglove WebSocket server of the live bus (127.0.0.1:8765)"),
    "mocap": ("services.mocap.node", "motion capture (Vicon/OptiTrack/Qualisys/VRPN via motioncapture) on vo/estimate"),
    "fusion": ("services.fusion.cli", "UKF state fusion with delayed VO measurements"),
    "experiment": ("services.experiment.cli", "the report's Sec. VIII in lockstep SITL: grid of settings, report"),
    "mpc": ("services.mpc.cli", "contract MPC (RAMPC / SAMPC / baselines); `mpc sets` prints tightened sets"),
    "bridge": ("bridge.cli", "MAVLink bridge to PX4/ArduPilot: setpoints out, telemetry in, failsafe"),
}

#: environment defaults of a subcommand's process, set before its module is imported: on
#: import pymavlink's mavutil loads the dialect MAVLINK_DIALECT names ("all" unless set,
#: ~12 MB); the sim and the bridge use ardupilotmega and its common subset only
#: (bridge/link.py sets ardupilotmega), so they load that one dialect, not two.
_ENV_DEFAULTS: dict[str, dict[str, str]] = {
    "sim": {"MAVLINK_DIALECT": "ardupilotmega"},
    "bridge": {"MAVLINK_DIALECT": "ardupilotmega"},
}

#: optional imports a subcommand's process goes without: mavutil imports the MAVLink 1
#: "all" dialect only for pyinstaller bundles, inside a try that tolerates its absence
#: (~5 MB and 30 ms here); None in sys.modules makes that import fail, as documented
#: for the import system, and nothing else imports it.
_SKIPPED_IMPORTS: dict[str, tuple[str, ...]] = {
    "sim": ("pymavlink.dialects.v10.all",),
    "bridge": ("pymavlink.dialects.v10.all",),
}


def _usage() -> str:
    width = max(len(c) for c in COMMANDS)
    lines = [
        "usage: contractflight COMMAND [options]   (contractflight COMMAND --help for its options)",
        "",
        "contractflight: anytime (delay, error) contract estimation and MPC for a multirotor",
        "companion computer. Services exchange msgspec messages over Zenoh on cf/<vehicle>/...",
        "",
        "commands:",
    ]
    for name, (_, text) in COMMANDS.items():
        lines.append(f"  {name:<{width}}  {text}")
    lines += [
        "",
        "environment: ZENOH_CONFIG=file.json5 overrides the session config;",
        "             CF_LOG=DEBUG|INFO|WARNING sets the log level (default INFO).",
    ]
    return "\n".join(lines)


def setup_logging() -> None:
    level = os.environ.get("CF_LOG", "INFO").upper()
    logging.basicConfig(
        level=getattr(logging, level, logging.INFO),
        format="%(asctime)s %(levelname).1s %(name)s: %(message)s",
    )


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"contractflight: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    setup_logging()
    module_name, _ = COMMANDS[name]
    for key, value in _ENV_DEFAULTS.get(name, {}).items():
        os.environ.setdefault(key, value)
    for skipped in _SKIPPED_IMPORTS.get(name, ()):
        sys.modules.setdefault(skipped, None)  # type: ignore[arg-type]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        print(f"contractflight {name}: cannot load {module_name}: {e}", file=sys.stderr)
        return 2
    try:
        return int(module.main(rest) or 0)
    except KeyboardInterrupt:
        return 130
    except Exception as e:   # the last resort: one line, never a traceback (CF_LOG=DEBUG has it)
        log = logging.getLogger(f"cf.{name}")
        log.error("contractflight %s failed: %s: %s", name, type(e).__name__, e,
                  exc_info=log.isEnabledFor(logging.DEBUG))
        return 1


if __name__ == "__main__":
    sys.exit(main())
