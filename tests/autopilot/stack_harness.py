"""A shipped firmware-in-the-loop stack (deploy/stacks/sitl-ardupilot*.toml, sitl-px4*.toml) as
real processes: `contractflight up` on a copy with this run's free firmware instance, ports and
router, and the test as a Zenoh client of its router (tests/containers/observer.py's Observer:
truth, fcu/status, the MPC's status, operator commands).

Only the instance-dependent numbers change (ArduCopter -I N: SERIAL0 TCP 5760 + 10 N, JSON
UDP 9002 + 10 N; PX4 instance N: offboard UDP 14540 + N); the services, configs and
arguments are the shipped file's.
"""
from __future__ import annotations

import os
import re
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from schemas.messages import Health, StateEstimate, VoEstimate
from services.mpc.config import load_mpc_config
from services.mpc.reference import MinJerkTrajectory, load_trajectory
from services.runtime.session import SessionConfigError
from tests.containers.observer import Observer, tracking_error_m
from tests.procs import free_port, spawn, stop

ROOT = Path(__file__).resolve().parents[2]
STACKS = ROOT / "deploy" / "stacks"
GROUND_M, STILL_MPS = 0.08, 0.15   # on the ground: below this height [m] and slower than this [m/s]
CLIMB_S = 3.0          # `cmd bridge takeoff --value`: the MPC's climb time to the reference's start [s]


def stack_copy(name: str, tmp: Path, instance: int, firmware: Path, router_port: int,
               edit: Callable[[str], str] = lambda text: text) -> Path:
    """deploy/stacks/<name> with this run's instance, ports, router and firmware path (and
    ``edit`` applied to its text first)."""
    text = edit((STACKS / name).read_text())
    text = text.replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{router_port}").replace('"../', f'"{ROOT}/deploy/')
    text = text.replace('"--firmware", "default"', f'"--firmware", "{firmware}"')
    text = re.sub(r'"--firmware-instance", "\d+"', f'"--firmware-instance", "{instance}"', text)
    text = re.sub(r'"--json-port", "\d+"', f'"--json-port", "{9002 + 10 * instance}"', text)
    text = re.sub(r'"--hil-port", "\d+"', f'"--hil-port", "{4560 + instance}"', text)
    text = re.sub(r'"tcp:127\.0\.0\.1:57\d0"', f'"tcp:127.0.0.1:{5760 + 10 * instance}"', text)
    text = re.sub(r'"udpin:127\.0\.0\.1:145\d\d"', f'"udpin:127.0.0.1:{14540 + instance}"', text)
    out = tmp / name
    out.write_text(text)
    return out


def services_of(stack_file: Path) -> tuple[str, ...]:
    """The node services of a stack file (every [[services]] name but the router)."""
    names = re.findall(r'^name = "([^"]+)"', stack_file.read_text(), flags=re.M)
    return tuple(n for n in names if n != "router")


@dataclass
class Flight:
    """The figures of one hourglass flight."""

    samples: int
    rms_m: float
    max_m: float
    late_setpoints: int
    setpoints: int
    lag_s: float          # the shift of r(t - t0 - lag) that fits truth best (the loop's delay)
    rms_at_lag_m: float   # the rms at that shift


@dataclass
class SafeState:
    """Seconds from a fault to: a failsafe on fcu/status, one of the autopilot's safe modes
    reported, the safe state (on the ground and still, or still in a safe mode: a hold),
    disarmed; None = not within the wait. max_ne_m: the largest |N| or |E| after the fault
    [m]; end: the mode and height at the end."""

    failsafe_s: float | None
    safe_mode_s: float | None
    ground_s: float | None      # to the safe state: on the ground, or a still hold
    disarmed_s: float | None
    max_ne_m: float
    end: str = ""

    def __str__(self) -> str:
        def f(v: float | None) -> str:
            return "never" if v is None else f"+{v:.2f} s"
        return (f"failsafe {f(self.failsafe_s)}, safe mode {f(self.safe_mode_s)}, on the ground "
                f"{f(self.ground_s)}, disarmed {f(self.disarmed_s)}, max |N|,|E| {self.max_ne_m:.2f} m, "
                f"end {self.end}")


def seconds_until(t0: float, what: Callable[[], bool], timeout_s: float) -> float | None:
    """Seconds from t0 until ``what()`` holds (polled at 20 Hz), None if not within timeout_s."""
    while time.monotonic() - t0 < timeout_s:
        if what():
            return time.monotonic() - t0
        time.sleep(0.05)
    return None


def kill_in_flight(run: StackRun, service: str, safe_modes: tuple[str, ...], hover_s: float = 2.0) -> SafeState:
    """After ``hover_s`` of hover, SIGKILL ``service``; time the way to the safe state.
    ``safe_modes``: the autopilot's land mode first (safe only once on the ground), then its
    hold modes (safe when still)."""
    time.sleep(hover_s)
    s = run.obs.last_status()
    assert s is not None and s.failsafe == "" and s.armed, ("a failsafe before the fault (load?)", s)
    n0 = len(run.obs.truth)
    t0 = time.monotonic()
    os.kill(run.health[service].pid, signal.SIGKILL)
    return safe_state_since(run, t0, n0, safe_modes)


def safe_state_since(run: StackRun, t0: float, n0: int, safe_modes: tuple[str, ...]) -> SafeState:
    """The SafeState of a fault at monotonic ``t0`` (truth samples from index ``n0`` on);
    ``safe_modes`` as in kill_in_flight."""
    failsafe_s = seconds_until(t0, lambda: run.obs.failsafe() != "", 10.0)
    mode_s = seconds_until(t0, lambda: run.obs.mode() in safe_modes, 15.0)

    def safe() -> bool:
        g = run.obs.truth[-1]
        still = float(np.linalg.norm(g.velocity_ned_mps)) < STILL_MPS
        return still and (-g.position_ned_m[2] < GROUND_M or run.obs.mode() in safe_modes[1:])
    ground_s = seconds_until(t0, safe, 30.0)
    disarmed_s = seconds_until(t0, lambda: (st := run.obs.last_status()) is not None and not st.armed, 20.0)
    ne = max(max(abs(g.position_ned_m[0]), abs(g.position_ned_m[1])) for g in run.obs.truth[n0:])
    return SafeState(failsafe_s, mode_s, ground_s, disarmed_s, ne, f"{run.obs.mode()} at {run.obs.altitude_m():.2f} m")


class StackRun:
    """A running `contractflight up` and the test's Observer on its router (``obs``)."""

    def __init__(self, name: str, tmp: Path, instance: int, firmware: Path,
                 edit: Callable[[str], str] = lambda text: text) -> None:
        self.router_ep = f"tcp/127.0.0.1:{free_port()}"
        self.stack_file = stack_copy(name, tmp, instance, firmware, int(self.router_ep.rsplit(":", 1)[1]), edit)
        self.services = services_of(self.stack_file)
        self.log_file = tmp / "launcher.log"
        self.launcher = spawn("up", "--stack", str(self.stack_file), "--grace", "5",
                              env={"CF_LOG": "WARNING"}, stdout=self.log_file.open("w"))
        try:
            self.obs = self._observer(60.0)
        except BaseException:
            stop(self.launcher, timeout_s=30)
            raise
        self.vo: list[VoEstimate] = []
        self.state: list[StateEstimate] = []
        self.obs.bus.subscribe(VoEstimate, self.vo.append)
        self.obs.bus.subscribe(StateEstimate, self.state.append)
        self.errors: list[tuple[str, str]] = []   # (service, Health.last_error) as it changes
        self.health: dict[str, Health] = {}
        self.obs.bus.subscribe("health/{service}", self._on_health, service="*")

    def _observer(self, timeout_s: float) -> Observer:
        """The Observer, once the launcher's router accepts it (a loaded machine starts it late)."""
        end = time.monotonic() + timeout_s
        while True:
            time.sleep(1.0)
            try:
                return Observer(self.router_ep)
            except SessionConfigError:
                if time.monotonic() > end or self.launcher.poll() is not None:
                    raise

    def _on_health(self, h: Health) -> None:
        if h.last_error and (not self.errors or self.errors[-1] != (h.service, h.last_error)):
            self.errors.append((h.service, h.last_error))
        self.health[h.service] = h

    def log_tail(self, n: int = 6000) -> str:
        return self.log_file.read_text()[-n:]

    def trace(self, since_ns: int, every_s: float = 1.0) -> str:
        """Truth position, the MPC's frame/mode/fallback/flags and the bridge's status each
        ``every_s`` since ``since_ns``: what a failed flight did."""
        rows, next_ns = [], since_ns
        mpc = list(self.obs.mpc)
        status = list(self.obs.status)
        for g in self.obs.truth_since(0):
            if g.stamp_ns < next_ns:
                continue
            next_ns = g.stamp_ns + int(every_s * 1e9)
            m = next((c for c in reversed(mpc) if c.stamp_ns <= g.stamp_ns), None)
            s = next((v for v in reversed(status) if v.stamp_ns <= g.stamp_ns), None)
            v = next((e for e in reversed(self.vo) if e.stamp_ns <= g.stamp_ns), None)
            x = next((e for e in reversed(self.state) if e.stamp_ns <= g.stamp_ns), None)
            rows.append(f"{(g.stamp_ns - since_ns) * 1e-9:6.1f} s  p={np.round(g.position_ned_m, 2)}  "
                        f"vo={v and (np.round(v.position_ned_m, 2), v.quality)}  "
                        f"x={x and (np.round(x.position_ned_m, 2), x.quality)}  "
                        f"mpc={m and (m.frame_seq, m.chosen_mode, m.fallback, m.flags)}  "
                        f"fcu={s and (s.mode, s.armed, s.failsafe, s.late_setpoints, s.rejected_setpoints)} "
                        f"hover={s and round(s.hover_thrust, 3)} "
                        f"trim={s and tuple(round(t, 3) for t in s.trim_accel_ne_mps2)}")
        return "\n".join(rows + [f"{s}: {e}" for s, e in self.errors[-30:]])

    def command(self, verb: str, value: float = 0.0, service: str = "bridge"):
        return self.obs.command(service, verb, value=value)

    def wait_ready(self, timeout_s: float = 120.0) -> None:
        """Every service alive and the bridge connected to the firmware."""
        missing = self.obs.wait_alive(self.services, timeout_s)
        assert not missing, (missing, self.log_tail())
        assert self.obs.wait_until(lambda: (s := self.obs.last_status()) is not None and s.connected, 90.0), \
            (self.obs.last_status(), self.log_tail())

    def take_off(self, arm_timeout_s: float = 60.0) -> float:
        """offboard, arm (re-tried while the firmware's pre-arm checks refuse), take-off; the
        seconds from the first arm request to the vehicle above 0.9 m."""
        t0 = time.monotonic()
        reply = None
        while time.monotonic() - t0 < arm_timeout_s:
            reply = self.command("offboard")
            if reply is not None and reply.ok:
                reply = self.command("arm")
                if reply is not None and reply.ok:
                    break
            time.sleep(2.0)
        assert reply is not None and reply.ok, ("arm", reply, self.obs.last_status(), self.log_tail())
        reply = self.command("takeoff", CLIMB_S)
        assert reply is not None and reply.ok, ("takeoff", reply, self.obs.last_status())
        assert self.obs.wait_until(lambda: self.obs.altitude_m() > 0.9, 15.0), \
            (self.obs.altitude_m(), self.obs.last_status(), self.log_tail())
        return time.monotonic() - t0

    def hourglass(self) -> Flight:
        """`cmd bridge start`, the reference flown; its tracking error against truth."""
        reference: MinJerkTrajectory = load_trajectory(load_mpc_config(str(ROOT / "deploy" / "mpc.toml")).trajectory)
        time.sleep(1.5)
        start_ns, n, n_mpc = self.obs.truth[-1].stamp_ns, len(self.obs.truth), len(self.obs.mpc)
        before = self.obs.last_status()
        reply = self.command("start")
        assert reply is not None and reply.ok, (reply, self.obs.last_status())
        time.sleep(reference.duration_s + 1.0)
        t0_ns = self.obs.reference_start_ns(start_ns)
        assert t0_ns is not None, "the MPC never flew the reference"
        err = tracking_error_m(self.obs.truth_since(n), reference, t0_ns)
        after = self.obs.last_status()
        assert before is not None and after is not None
        sent = len(self.obs.mpc) - n_mpc   # one setpoint per MPC frame (ControllerStatus)
        truth = self.obs.truth_since(n)
        fits = [(float(np.sqrt(np.mean(tracking_error_m(truth, reference, t0_ns + int(lag * 1e9)) ** 2))), lag)
                for lag in np.arange(-0.1, 0.61, 0.02)]
        best_rms, best_lag = min(fits)
        return Flight(int(err.size), float(np.sqrt(np.mean(err ** 2))), float(err.max()),
                      after.late_setpoints - before.late_setpoints, sent, best_lag, best_rms)

    def land(self, timeout_s: float = 40.0) -> float:
        """`cmd bridge land`; the seconds until the firmware reports disarmed on the ground."""
        t0 = time.monotonic()
        reply = self.command("land")
        assert reply is not None and reply.ok, (reply, self.obs.last_status())
        assert self.obs.wait_until(lambda: self.obs.altitude_m() < 0.1, timeout_s), self.obs.altitude_m()
        assert self.obs.wait_until(lambda: (s := self.obs.last_status()) is not None and not s.armed, timeout_s), \
            self.obs.last_status()
        return time.monotonic() - t0

    def close(self) -> int:
        self.obs.__exit__(None, None, None)
        rc, _ = stop(self.launcher, timeout_s=30)
        return rc


@contextmanager
def stack_run(name: str, tmp: Path, instance: int, firmware: Path,
              edit: Callable[[str], str] = lambda text: text) -> Iterator[StackRun]:
    run = StackRun(name, tmp, instance, firmware, edit)
    try:
        yield run
    except BaseException:
        print(run.log_tail())
        raise
    finally:
        run.close()


#: the bridge's late budget and stale-setpoint timeout widened (0.05 -> 0.25 s, 0.25 -> 0.6 s):
#: for flights whose figure is not the loop's timing, so a loaded machine's late MPC frames do
#: not end them in the stale-setpoint failsafe
LOAD_TOLERANT = (("late_budget_s = 0.05", "late_budget_s = 0.25"), ("stale_after_s = 0.25", "stale_after_s = 0.6"))


def config_copy(src: Path, dest: Path, replacements: tuple[tuple[str, str], ...]) -> Path:
    """``src`` with each (old, new) replaced (each old must be in it), written to ``dest``."""
    text = src.read_text()
    for old, new in replacements:
        assert old in text, (src, old)
        text = text.replace(old, new)
    dest.write_text(text)
    return dest


def service_configs(configs: dict[str, tuple[str, Path]]) -> Callable[[str], str]:
    """A stack-file edit: service -> (its shipped config line's path, the new file); a service
    without a config line ("" as the path) gets one after its command."""
    def edit(text: str) -> str:
        for service, (shipped, new) in configs.items():
            if shipped:
                assert f'"{shipped}"' in text, shipped
                text = text.replace(f'"{shipped}"', f'"{new}"')
            else:
                text = text.replace(f'command = "{service}"\n', f'command = "{service}"\nconfig = "{new}"\n', 1)
        return text
    return edit


#: the PX4 stacks' bridge config (its path as the stack files give it, and the file)
PX4_BRIDGE_ENTRY = "../autopilots/px4/bridge.toml"
PX4_BRIDGE = ROOT / "deploy" / "autopilots" / "px4" / "bridge.toml"


def px4_bridge_edit(tmp: Path, replacements: tuple[tuple[str, str], ...] = (),
                    sim_config: Path | None = None) -> Callable[[str], str]:
    """The stack-file edit of a PX4 stack: its bridge config copied with ``replacements`` and
    LOAD_TOLERANT applied; the sim given ``sim_config`` when set."""
    bridge = config_copy(PX4_BRIDGE, tmp / "bridge-edited.toml", (*replacements, *LOAD_TOLERANT))
    configs = {"bridge": (PX4_BRIDGE_ENTRY, bridge)}
    if sim_config is not None:
        configs["sim"] = ("", sim_config)
    return service_configs(configs)
