"""The README's SITL stack as real processes (`contractflight up`), flown for a fault probe.

Derived from deploy/stacks/sitl.toml: free ports, a MAVLink signing key file shared by the
bridge and the sim (the hygiene of a real link; the shipped loopback stack is unsigned), and
the fault relay (relay.py) on the MAVLink link. The test process is a Zenoh peer of the
stack and records truth, fcu/status and the setpoints (Recorder), so a probe can inject its
fault in flight and score what followed (score.py).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from schemas.messages import AttitudeSetpoint, GroundTruth, Health, VehicleStatus
from schemas.stack import ZenohConfig
from services.runtime.bus import Bus
from services.runtime.cmd_cmd import send_command
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.session import SessionConfigError, open_session
from tests.bridge.harness import wait_until as wait
from tests.faults.relay import MavRelay
from tests.procs import free_port, spawn, stop

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ("sim", "bridge", "vo", "fusion", "mpc")
SIGNING_KEY = "contractflight fault campaign: a test passphrase, never a vehicle key"


@dataclass
class Recorder:
    """What the test process heard, each item with its monotonic arrival time [s]."""

    truth: list[tuple[float, GroundTruth]] = field(default_factory=list)
    status: list[tuple[float, VehicleStatus]] = field(default_factory=list)
    setpoints: list[tuple[float, AttitudeSetpoint]] = field(default_factory=list)
    health: dict[str, Health] = field(default_factory=dict)

    def last_status(self) -> VehicleStatus | None:
        return self.status[-1][1] if self.status else None


def stack_text(router_ep: str, relay_port: int, sim_port: int, bridge_port: int, key_file: Path,
               sim_restart: bool = False, personality: str = "px4", bridge_config: Path | None = None,
               tls_dir: Path | None = None) -> str:
    """deploy/stacks/sitl.toml with this run's ports, key file, autopilot (over UDP for both),
    bridge config, restart choices and, with tls_dir, the authenticated bus of the companion
    stacks (deploy/zenoh/router-tls.json5)."""
    text = (ROOT / "deploy" / "stacks" / "sitl.toml").read_text()
    if bridge_config is not None:
        text = text.replace('config = "../bridge.toml"', f'config = "{bridge_config}"')
    text = text.replace("tcp/127.0.0.1:7447", router_ep).replace('"../', f'"{ROOT}/deploy/')
    if tls_dir is not None:   # the companion stacks' bus: clients of the router over mutual TLS, access control
        text = text.replace('mode = "peer"', f'mode = "client"\ntls_dir = "{tls_dir}"')
        text = text.replace("shm = true", "shm = false")
        router_cfg = ROOT / "deploy" / "zenoh" / "router-tls.json5"
        text = text.replace('args = ["--listen", ', f'args = ["--config-file", "{router_cfg}", "--listen", ')
    sim_args = (f'args = ["--personality", "{personality}", "--links", "udp", "--no-camera", '
                f'"--offboard-port", "{relay_port}", '
                f'"--gcs-port", "{free_port()}", "--udp-local-ports", "0", "{sim_port}", '
                f'"--signing-key-file", "{key_file}"]')
    if sim_restart:
        sim_args += "\nrestart = true"
    text = text.replace('args = ["--personality", "px4", "--no-camera"]', sim_args)
    return text.replace('args = ["--url", "udpin:127.0.0.1:14540"]',
                        f'args = ["--url", "udpin:127.0.0.1:{bridge_port}", "--signing-key-file", "{key_file}"]')


class FaultStack:
    """A running stack: ``bus`` (the test's peer), ``rec``, ``relay``, ``sim_port`` (the sim's
    MAVLink UDP port, what the bridge would talk to without the relay), ``bridge_port``."""

    def __init__(self, tmp: Path, sim_restart: bool = False, personality: str = "px4",
                 bridge_config: Path | None = None, tls: bool = False) -> None:
        self.router_port = free_port()
        self.router_ep = f"{'tls' if tls else 'tcp'}/127.0.0.1:{self.router_port}"
        self.tls_dir = tmp / "tls" if tls else None
        self.bridge_port, self.sim_port = free_port(), free_port()
        self.key_file = tmp / "mavlink-signing.key"
        self.key_file.write_text(SIGNING_KEY + "\n")
        self.key_file.chmod(0o600)
        self.relay = MavRelay(self.bridge_port)
        self.stack_file = tmp / "faults-sitl.toml"
        self.stack_file.write_text(stack_text(self.router_ep, self.relay.sim_port, self.sim_port,
                                              self.bridge_port, self.key_file, sim_restart, personality,
                                              bridge_config, self.tls_dir))
        if self.tls_dir is not None:
            made = subprocess.run([sys.executable, "-m", "services.runtime.cli", "keys", str(self.tls_dir),
                                   "--stack", str(self.stack_file)], capture_output=True, text=True, timeout=120)
            assert made.returncode == 0, made.stdout + made.stderr
        self.log_file = tmp / "launcher.log"
        self.attempt = 1
        self.launcher = spawn("up", "--stack", str(self.stack_file), "--grace", "3",
                              env={"CF_LOG": "WARNING"}, stdout=self.log_file.open("w"))
        self.rec = Recorder()
        self._session_cm = None

    # -- the bus -----------------------------------------------------------------------------------
    def connect(self, timeout_s: float = 90.0) -> None:
        """Join the bus, record, and wait for every service's liveliness token."""
        time.sleep(1.0)
        self._session_cm, session = self._open()
        self.bus = Bus(session, "v1")
        self.watcher = LivelinessWatcher(session, "v1")
        now = time.monotonic
        self.bus.subscribe(GroundTruth, lambda m: self.rec.truth.append((now(), m)))
        self.bus.subscribe(VehicleStatus, lambda m: self.rec.status.append((now(), m)))
        self.bus.subscribe(AttitudeSetpoint, lambda m: self.rec.setpoints.append((now(), m)))
        self.bus.subscribe("health/{service}", lambda h: self.rec.health.__setitem__(h.service, h), service="*")
        for s in SERVICES:
            assert self.watcher.wait_for(s, True, timeout_s), f"{s} did not come up: {self.watcher.alive()}"
        assert wait(lambda: all(s in self.rec.health for s in SERVICES), 20), self.rec.health.keys()

    def _open(self, timeout_s: float = 60.0):
        """The test's session, retried while the router is still starting (a loaded machine)."""
        if self.tls_dir is None:
            cfg, identity = ZenohConfig(connect=[self.router_ep]), "gcs"
        else:   # the operator's identity: it reads and commands, and may publish nothing else
            cfg = ZenohConfig(mode="client", connect=[self.router_ep], shm=False, tls_dir=str(self.tls_dir))
            identity = "operator"
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                cm = open_session(cfg, identity=identity)
                return cm, cm.__enter__()
            except SessionConfigError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(1.0)

    def command(self, service: str, verb: str, argument: str = "", value: float = 0.0, timeout_s: float = 20):
        return send_command(self.bus, service, verb, argument=argument, value=value, timeout_s=timeout_s)

    def fly(self, hover_s: float = 1.0) -> float:
        """offboard, arm, take-off (3 s climb to the reference's start), start the hourglass; returns
        the monotonic instant the hourglass started, after ``hover_s`` more of flight."""
        assert wait(lambda: (s := self.rec.last_status()) is not None and s.connected, 30), self.rec.last_status()
        for verb, value in (("offboard", 0.0), ("arm", 0.0), ("takeoff", 3.0)):
            reply = self.command("bridge", verb, value=value)
            assert reply is not None and reply.ok, (verb, reply, self.rec.last_status())
        time.sleep(3.5)
        reply = self.command("bridge", "start")
        assert reply is not None and reply.ok, (reply, self.rec.last_status())
        t_start = time.monotonic()
        time.sleep(hover_s)
        alt = -self.rec.truth[-1][1].position_ned_m[2]
        assert alt > 0.5, f"not flying before the fault: altitude {alt:.2f} m"
        s = self.rec.last_status()
        if s is None or s.failsafe or not s.offboard:
            raise PreFaultError(f"a failsafe before the fault (machine load?): {s}")
        return t_start

    # -- processes ----------------------------------------------------------------------------------
    def pid(self, service: str) -> int:
        """The process id of a service (Health for nodes; the launcher's child for the router)."""
        if service != "router":
            return self.rec.health[service].pid
        for child in children(self.launcher.pid):
            if " router " in f" {cmdline(child)} ":
                return child
        raise LookupError("no router process under the launcher")

    def signal(self, service: str, sig: int) -> int:
        pid = self.pid(service)
        os.kill(pid, sig)
        return pid

    def close(self) -> int:
        for sv in SERVICES:  # a probe may leave one stopped
            h = self.rec.health.get(sv)
            if h is not None:
                try:
                    os.kill(h.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
        if self._session_cm is not None:
            self.watcher.close()
            self.bus.close()
            self._session_cm.__exit__(None, None, None)
        rc, _ = stop(self.launcher, timeout_s=20)
        self.relay.close()
        return rc


def children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(p) for p in text]
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


class PreFaultError(AssertionError):
    """The flight failed before any fault was injected (the stack's own failsafe on a loaded
    machine): not the probe's outcome; ``flying`` tries again with a fresh stack."""


@contextmanager
def flying(tmp: Path, hover_s: float = 1.0, attempts: int = 3, **kw):
    """A FaultStack flying the hourglass (fault_stack + fly); a flight that fails before the
    fault is flown again on a fresh stack, at most ``attempts`` times (fs.attempt says which)."""
    for n in range(1, attempts + 1):
        with fault_stack(tmp / f"attempt{n}", **kw) as fs:
            fs.attempt = n
            try:
                fs.t_start = fs.fly(hover_s)
            except PreFaultError as e:
                log_retry(tmp, n, str(e))
                if n == attempts:
                    raise
                continue
            yield fs
            return


def log_retry(tmp: Path, attempt: int, why: str) -> None:
    """One line per flight that failed before its fault, in out/faults/retries.jsonl."""
    path = ROOT / "out" / "faults" / "retries.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        f.write(json.dumps({"test": tmp.name, "attempt": attempt, "why": why[:300],
                            "time": time.strftime("%Y-%m-%dT%H:%M:%S")}) + "\n")


@contextmanager
def fault_stack(tmp: Path, sim_restart: bool = False, personality: str = "px4", bridge_config: Path | None = None,
                tls: bool = False):
    """A connected FaultStack, closed (every process stopped) at the end."""
    tmp.mkdir(parents=True, exist_ok=True)
    fs = FaultStack(tmp, sim_restart, personality, bridge_config, tls)
    try:
        fs.connect()
        yield fs
    except BaseException:
        print(fs.log_file.read_text()[-4000:])
        raise
    finally:
        fs.close()
