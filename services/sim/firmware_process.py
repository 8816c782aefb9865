"""The firmware process of firmware-in-the-loop: the sim starts the real autopilot binary
beside its physics (as a vehicle carries its flight controller), keeps its output in a run
folder and stops it with the sim. One command then serves a whole stack.

ArduCopter SITL (``ardupilot_command``):
    arducopter -I N --model JSON:HOST --sim-port-out PORT --speedup 1 --wipe --home H
               --defaults copter.parm,copter-hexa.parm,deploy/sitl/fil-ardupilot.parm
  -I N adds 10 N to its ports: MAVLink TCP 5760 + 10 N (SERIAL0), 5762/5763 + 10 N
  (SERIAL1/2), RC input UDP 5501 + 10 N. --wipe: parameters come from the defaults files
  every boot (no eeprom.bin left from an earlier run).
PX4 SITL (``px4_command``): bin/px4 -d ROOTFS/etc -w WORK -i N with bin/ on PATH (rcS sources
  px4-alias.sh) and PX4_SIM_MODEL = our airframe (px4_airframe.py; not SIH, not gazebo), so
  rcS starts simulator_mavlink, which connects to TCP 4560 + N (px4_lockstep.py); MAVLink:
  UDP 18570 + N -> 14550 (GCS), 14580 + N -> 14540 + N (offboard API).

``binary`` "default" finds the build scripts' install: $CF_ARDUPILOT_SITL (the arducopter
file) / $CF_PX4_SITL (the install folder), else $CF_FIRMWARE_DIR (~/.cache/contractflight)
/ardupilot/arducopter and .../px4.
"""
from __future__ import annotations

import logging
import os
import shutil
import signal
import subprocess
import tempfile
import threading
from pathlib import Path
from typing import Annotated

import msgspec
from msgspec import Meta

from schemas.resources import resolve

log = logging.getLogger(__name__)

#: the default parameter files an ArduCopter SITL hexa boots with, beside the binary, in order
ARDUPILOT_DEFAULTS = ("copter.parm", "copter-hexa.parm")
#: our own parameters, loaded last (they win): frame, rangefinder, guided thrust, hover
ARDUPILOT_PROJECT_PARAMS = "deploy/sitl/fil-ardupilot.parm"
#: CMAC, ArduPilot's usual SITL home (lat [deg], lon [deg], alt AMSL [m], heading [deg])
DEFAULT_HOME = "-35.363261,149.165230,584,0"


class FirmwareProcessConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The firmware the sim starts (``binary`` "" = none: it is started by someone else).

    binary: the arducopter file or PX4 install folder, or "default" (module doc).
    instance: SITL instance N (ports + 10 N for ArduPilot, + N for PX4); never 0 here.
    run_dir: where it runs and logs ("" = a fresh temporary folder, removed at stop).
    home: ArduPilot --home "lat,lon,alt,heading" [deg, deg, m AMSL, deg].
    params: extra parameter files, loaded after ours (ArduPilot: --defaults; PX4: NAME VALUE lines, px4_airframe.py).
    px4_model: PX4_SIM_MODEL, the airframe (default ours, written from the vehicle file).
    speedup: ArduPilot --speedup / PX4_SIM_SPEED_FACTOR (sim s per wall s).
    """

    binary: str = ""
    instance: Annotated[int, Meta(ge=1, le=60)] = 3
    run_dir: str = ""
    home: str = DEFAULT_HOME
    params: list[str] = []
    px4_model: str = "cf_hexa_x"
    speedup: Annotated[float, Meta(gt=0.0, le=100.0)] = 1.0


def default_binary(backend: str) -> Path:
    """Where the build scripts install the firmware of ``backend`` (module doc)."""
    fw = Path(os.environ.get("CF_FIRMWARE_DIR", Path.home() / ".cache" / "contractflight")).expanduser()
    if backend == "ardupilot-json":
        return Path(os.environ.get("CF_ARDUPILOT_SITL", fw / "ardupilot" / "arducopter")).expanduser()
    return Path(os.environ.get("CF_PX4_SITL", fw / "px4")).expanduser()


def ardupilot_defaults(binary: Path) -> list[Path] | None:
    """copter.parm and copter-hexa.parm of ``binary``: beside it (the build script's install),
    else in the ArduPilot tree it was built in (build/sitl/bin/arducopter ->
    Tools/autotest/default_params); None when neither has both."""
    places = [binary.parent]
    if len(binary.parents) > 3:
        places.append(binary.parents[3] / "Tools" / "autotest" / "default_params")
    for d in places:
        files = [d / name for name in ARDUPILOT_DEFAULTS]
        if all(f.is_file() for f in files):
            return files
    return None


def ardupilot_command(binary: Path, cfg: FirmwareProcessConfig, json_port: int, host: str = "127.0.0.1") -> list[str]:
    """arducopter's command line for our JSON physics (module doc)."""
    files = ardupilot_defaults(binary)
    if files is None:
        raise FileNotFoundError(f"ArduCopter defaults {ARDUPILOT_DEFAULTS} neither beside {binary} nor in its "
                                "source tree's Tools/autotest/default_params")
    files += [resolve(ARDUPILOT_PROJECT_PARAMS).resolve(), *(Path(p).expanduser().resolve() for p in cfg.params)]
    return [str(binary), "-I", str(cfg.instance), "--model", f"JSON:{host}", "--sim-port-out", str(json_port),
            "--speedup", f"{cfg.speedup:g}", "--wipe", "--home", cfg.home,
            "--defaults", ",".join(str(f) for f in files)]


def px4_command(install: Path, cfg: FirmwareProcessConfig, rootfs: Path, work_dir: Path) -> tuple[list[str], dict]:
    """PX4's command line and environment (module doc); rootfs holds etc/ (px4_airframe.px4_rootfs)."""
    argv = [str(install / "bin" / "px4"), "-d", str(rootfs / "etc"), "-w", str(work_dir), "-i", str(cfg.instance)]
    env = {"PX4_SIM_MODEL": cfg.px4_model, "PATH": f"{install / 'bin'}:{os.environ.get('PATH', '')}"}
    if cfg.speedup != 1.0:
        env["PX4_SIM_SPEED_FACTOR"] = f"{cfg.speedup:g}"
    return argv, env


class FirmwareProcess:
    """A started firmware: ``reboot()`` restarts it, ``stop()`` ends it (SIGTERM, then
    SIGKILL) and removes its run folder when the folder is ours."""

    def __init__(self, argv: list[str], run_dir: Path, env: dict[str, str] | None = None,
                 owns_dir: bool = False, reboot_argv: list[str] | None = None) -> None:
        self.argv, self.run_dir, self.owns_dir, self.env = argv, run_dir, owns_dir, env
        self.reboot_argv = reboot_argv or argv
        self.log_path = run_dir / "firmware.log"
        self._log = open(self.log_path, "ab")  # noqa: SIM115 (kept open for the child's life)
        self.restarts = 0
        self._start(argv)

    def _start(self, argv: list[str]) -> None:
        log.info("starting firmware: %s (log %s)", " ".join(argv), self.log_path)
        self.proc = subprocess.Popen(_dies_with_us(argv), cwd=self.run_dir, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env={**os.environ, **(self.env or {})},
                                     start_new_session=True)
        log.info("firmware pid %d", self.proc.pid)

    def reboot(self) -> int | None:
        """End the process and start it again in the same folder, keeping its stored
        parameters (reboot_argv: e.g. without --wipe), as a flight controller reboots; the
        old process's exit code."""
        code = self._end()
        self.restarts += 1
        self._start(self.reboot_argv)
        return code

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self, lines: int = 15) -> str:
        """The last lines of the firmware's output (its log file)."""
        self._log.flush()
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError as e:
            return f"(log unreadable: {e})"

    def stop(self, timeout_s: float = 2.0) -> int | None:
        """End the firmware's process group and close its log (and its run folder when it is
        ours); its exit code (None if it had to be killed)."""
        code = self._end(timeout_s)
        self._log.close()
        if self.owns_dir:
            shutil.rmtree(self.run_dir, ignore_errors=True)
        return code

    def _end(self, timeout_s: float = 2.0) -> int | None:
        """SIGTERM to the process group, SIGKILL after timeout_s; the exit code."""
        code = self.proc.poll()
        if code is None:
            for sig, wait in ((signal.SIGTERM, timeout_s), (signal.SIGKILL, 2.0)):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    code = self.proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        return code


def _dies_with_us(argv: list[str]) -> list[str]:
    """argv under ``setpriv --pdeathsig KILL`` when started from the main thread: the firmware
    is killed if the sim is (a SIGKILLed sim would leave it blocked in its physics wait). Not
    from another thread: the death signal follows the thread that forked, not the process."""
    setpriv = shutil.which("setpriv")
    if setpriv is None or threading.current_thread() is not threading.main_thread():
        return argv
    return [setpriv, "--pdeathsig", "KILL", "--", *argv]


def run_folder(cfg: FirmwareProcessConfig) -> tuple[Path, bool]:
    """(the folder to run in, whether it is ours to remove)."""
    if cfg.run_dir:
        d = Path(cfg.run_dir).expanduser()
        d.mkdir(parents=True, exist_ok=True)
        return d, False
    return Path(tempfile.mkdtemp(prefix="cf-firmware-")), True
