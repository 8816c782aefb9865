"""Benchmark: end to end in the real-time SITL stack as real processes (`contractflight up`,
tests/faults/flight.py: router, sim, bridge over UDP, the injected contract estimator,
fusion, MPC; a MAVLink relay in front of the sim's socket). Per frame k: frame exposure
stamp t_s,k (the estimate's and the setpoint's stamp) -> estimate -> state -> setpoint ->
SET_ATTITUDE_TARGET arriving at the relay, i.e. at the autopilot's socket (time.monotonic,
the stack's clock in a wall-clock stack). Each SET_ATTITUDE_TARGET is matched to its
setpoint by its attitude (roll, pitch from the quaternion, to 1e-4 rad) and order.

Per mode: p50/p99/max of (arrival - t_s,k) against delta_k; (arrival - apply_at) p50/p99/max;
the share of frames whose setpoint met its LET instant (on the bus before apply_at_ns and on
the wire within LET_TOL_S after it); one run on the machine as it is, one with both cores
loaded by two busy processes.

The downstream latency budget L (deploy/mpc.toml downstream_latency_s, DESIGN.md §1):
apply_at = t_s + delta_k + L, and L must hold everything after the estimate's release at
t_s + delta_k. Measured here: (setpoint on the test's bus - (t_s,k + delta_k)), the
estimator's release (estimate on the bus - (t_s,k + delta_k)), and the share of setpoints
the bridge itself counted late (fcu/status late_setpoints over the flown window), with the
load average at the start of each run.

Run: .venv/bin/python -m tests.bench.bench_e2e
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgspec
import numpy as np

from schemas.frames import to_euler
from schemas.messages import AttitudeSetpoint, VehicleStatus, VoEstimate
from services.mpc.config import load_mpc_config
from tests.bench.machine import describe
from tests.faults.flight import ROOT, fault_stack
from tests.faults.relay import Sent

FLY_S = 15.0
LET_TOL_S = 1e-3
MATCH_TOL_RAD = 1e-4


def pin(pid: int, cpus: set[int]) -> None:
    """Every thread of process pid onto cpus (threads started later inherit it)."""
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            os.sched_setaffinity(int(task.name), cpus)
        except OSError:
            pass


class Run(msgspec.Struct, kw_only=True):
    """One flight: setpoints and estimates with their bus arrival [s], the relay's arrivals,
    the bridge's late count over the window, the load average at the start."""

    setpoints: list[tuple[float, AttitudeSetpoint]]
    estimates: list[tuple[float, VoEstimate]]
    sent: list[Sent]
    late: int
    load: tuple[float, float, float]


def fly_once(loaded: bool, pinned: bool = False) -> Run:
    """One flight. pinned: the burners on CPU 0, every service of the stack and this process on CPU 1."""
    burner_cpus = {0} if pinned else set(range(os.cpu_count() or 1))
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                                preexec_fn=lambda: os.sched_setaffinity(0, burner_cpus))
               for _ in range(2 if loaded else 0)]
    try:
        with tempfile.TemporaryDirectory(prefix="cf-e2e-") as tmp, fault_stack(Path(tmp)) as fs:
            if pinned:
                for pid in [os.getpid(), fs.pid("router")] + [h.pid for h in fs.rec.health.values()]:
                    pin(pid, {1})
            load = os.getloadavg()
            estimates: list[tuple[float, VoEstimate]] = []
            fs.bus.subscribe(VoEstimate, lambda m: estimates.append((time.monotonic(), m)))
            t_start = fs.fly(hover_s=0.5)
            late0 = _late(fs.rec.status, t_start)
            time.sleep(FLY_S)
            t_end = time.monotonic()
            sps = [(t, sp) for t, sp in fs.rec.setpoints if t_start <= t <= t_end]
            sent = [s for s in fs.relay.sent if s.t_s >= t_start - 0.1]
            ests = [(t, e) for t, e in estimates if t_start <= t <= t_end]
            return Run(setpoints=sps, estimates=ests, sent=sent, late=_late(fs.rec.status, t_end) - late0, load=load)
    finally:
        for b in burners:
            b.kill()


def _late(status: list[tuple[float, VehicleStatus]], t_s: float) -> int:
    """The bridge's late_setpoints count in the last fcu/status heard by t_s."""
    return next((st.late_setpoints for t, st in reversed(status) if t <= t_s), 0)


def match(sps: list[tuple[float, AttitudeSetpoint]], sent: list[Sent]) -> list[tuple[AttitudeSetpoint, float, float]]:
    """[(setpoint, bus arrival s, wire arrival s)]: the first SET_ATTITUDE_TARGET at or after
    the setpoint's bus arrival with its roll and pitch."""
    out: list[tuple[AttitudeSetpoint, float, float]] = []
    j = 0
    att = [to_euler(s.q) for s in sent]
    for t_bus, sp in sps:
        k = j
        while k < len(sent) and (sent[k].t_s < t_bus - 1e-3 or
                                 abs(att[k][0] - sp.roll_rad) > MATCH_TOL_RAD or
                                 abs(att[k][1] - sp.pitch_rad) > MATCH_TOL_RAD):
            k += 1
            if k < len(sent) and sent[k].t_s > t_bus + 1.0:
                k = len(sent)
        if k < len(sent):
            out.append((sp, t_bus, sent[k].t_s))
            j = k + 1
    return out


def rows(label: str, sps: list[tuple[float, AttitudeSetpoint]], sent: list[Sent]) -> list[str]:
    pairs = match(sps, sent)
    out = []
    for mode in sorted({sp.mode_id for _, sp in sps}):
        mine = [(sp, tb, tw) for sp, tb, tw in pairs if sp.mode_id == mode]
        n_sp = sum(sp.mode_id == mode for _, sp in sps)
        if not mine:
            out.append(f"| {label} | {mode} | {n_sp} | 0 | | | | | | |")
            continue
        delta_ms = (mine[0][0].apply_at_ns - mine[0][0].stamp_ns) / 1e6
        e2e = np.array([(tw - sp.stamp_ns * 1e-9) * 1e3 for sp, _, tw in mine])
        let = np.array([(tw - sp.apply_at_ns * 1e-9) * 1e3 for sp, _, tw in mine])
        met = sum(tb <= sp.apply_at_ns * 1e-9 and 0.0 <= tw - sp.apply_at_ns * 1e-9 <= LET_TOL_S
                  for sp, tb, tw in mine)
        bus = np.array([(tb - sp.stamp_ns * 1e-9) * 1e3 for sp, tb, _ in mine])
        in_time = sum(tb <= sp.apply_at_ns * 1e-9 for sp, tb, _ in mine)
        out.append(f"| {label} | {mode} | {n_sp} | {len(mine)} | {delta_ms:.1f} | "
                   f"{np.percentile(e2e, 50):.2f} / {np.percentile(e2e, 99):.2f} / {e2e.max():.2f} | "
                   f"{np.percentile(let, 50):.3f} / {np.percentile(let, 99):.3f} / {let.max():.3f} | "
                   f"{np.percentile(bus, 50):.2f} / {np.percentile(bus, 99):.2f} | "
                   f"{100.0 * in_time / n_sp:.1f} | {100.0 * met / n_sp:.1f} |")
    return out


def budget_row(label: str, run: Run, budget_s: float) -> str:
    """The downstream latency against L: setpoint and estimate on the bus after t_s + delta_k."""
    def after_release_ms(t: float, stamp_ns: int, delta_s: float) -> float:
        return (t - stamp_ns * 1e-9 - delta_s) * 1e3
    down = np.array([after_release_ms(t, sp.stamp_ns, (sp.apply_at_ns - sp.stamp_ns) * 1e-9 - budget_s)
                     for t, sp in run.setpoints])
    est = np.array([after_release_ms(t, e.stamp_ns, e.deadline_s) for t, e in run.estimates])
    n = len(run.setpoints)
    load = "/".join(f"{v:.2f}" for v in run.load)
    est_ms = f"{np.percentile(est, 50):.2f} / {np.percentile(est, 99):.2f}" if est.size else "none heard"
    return (f"| {label} | {load} | {n} | {est_ms} | "
            f"{np.percentile(down, 50):.2f} / {np.percentile(down, 99):.2f} / {down.max():.2f} | "
            f"{100.0 * np.mean(down <= budget_s * 1e3):.1f} | {run.late} ({100.0 * run.late / max(n, 1):.2f} %) |")


def main() -> None:
    head = describe()
    budget_s = load_mpc_config(ROOT / "deploy" / "mpc.toml").downstream_latency_s
    table, budget = [], []
    for label, loaded, pinned in (("as is", False, False), ("both cores loaded", True, False),
                                  ("loaded, burners on CPU 0, stack pinned to CPU 1", True, True)):
        try:
            run = fly_once(loaded, pinned)
        except AssertionError as e:   # e.g. the bridge failed safe before the hourglass: say so, fly the next
            why = str(e).splitlines()[0][:160].replace("|", "/")
            table.append(f"| {label} | | | | | | | | | not flown: {why} |")
            budget.append(f"| {label} | {'/'.join(f'{v:.2f}' for v in os.getloadavg())} | | | | | not flown |")
            continue
        table += rows(label, run.setpoints, run.sent)
        budget.append(budget_row(label, run, budget_s))
    print("\n".join([
        "## End to end", "", f"Machine: {head}", "",
        f"The SITL stack as processes (`contractflight up`: sim, bridge over UDP through a relay, the "
        f"injected contract estimator, fusion, MPC), {FLY_S:.0f} s of the hourglass after take-off. Per "
        "frame: t_s,k = the frame's exposure stamp carried by estimate, state and setpoint; arrival = "
        "the SET_ATTITUDE_TARGET reaching the relay in front of the autopilot's socket; the same "
        "monotonic clock. Loaded: two busy-loop processes for the whole run. LET met: the setpoint was "
        f"on the bus before apply_at and on the wire within {LET_TOL_S * 1e3:.0f} ms after it.", "",
        "| run | mode | setpoints | matched on the wire | delta_k (ms) | arrival - t_s,k p50 / p99 / max "
        "(ms) | arrival - apply_at p50 / p99 / max (ms) | setpoint on the bus - t_s,k p50 / p99 (ms) | "
        "on the bus before apply_at (%) | LET met (%) |",
        "|---|---:|---:|---:|---:|---|---|---|---:|---:|", *table, "",
        "Target: p99 of (arrival - apply_at) <= 1 ms on the idle machine.", "",
        f"Downstream latency budget L = {budget_s * 1e3:.1f} ms (deploy/mpc.toml downstream_latency_s; "
        "apply_at = t_s,k + delta_k + L). After the estimator's release at t_s,k + delta_k: the estimate and "
        "the setpoint on the test's bus (one hop, like the bridge's); late = the bridge's own count "
        "(fcu/status late_setpoints) over the flown window.", "",
        "| run | load average at start | setpoints | estimate on the bus - (t_s + delta) p50 / p99 (ms) | "
        "setpoint on the bus - (t_s + delta) p50 / p99 / max (ms) | within L (%) | late (bridge) |",
        "|---|---|---:|---|---|---:|---|", *budget, "",
        "Target: late <= 1 % on the idle machine."]))


if __name__ == "__main__":
    main()
