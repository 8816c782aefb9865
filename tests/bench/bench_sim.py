"""Sim benchmarks: lockstep real-time factor of the whole stack's real nodes (the
experiment's flight: deploy/stacks/lockstep-injected.toml and lockstep-vo.toml, sim +
bridge over in-process MAVLink + estimator + fusion + MPC on the in-process bus), with
where its time goes (cProfile, own time by package); the bare simulated vehicle (physics
500 Hz RK4, attitude loop 250 Hz, IMU 250 Hz, range 20 Hz, a 20 Hz setpoint client) with
the downward camera on and off; render time per frame; and the cost of one physics step on
plain floats against the same RK4 written on numpy arrays (reference). Every real-time
factor is simulated seconds per wall second of the same run (real time = 1x)."""
from __future__ import annotations

import cProfile
import logging
import os
import pstats
import time
from collections import defaultdict

import cv2
import numpy as np

from services.experiment.config import STACK_FOR_ESTIMATOR, FlightConfig, Setting
from services.experiment.flight import Flight
from services.sim.physics import HexrotorPhysics
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import GRAVITY_MPS2, VehicleConfig
from tests.bench.machine import describe
from tests.sim.hover_client import hold_command

SIM_SECONDS = 20.0
TARGET_RTF_CAMERA = 20.0
TARGET_RTF_NO_CAMERA = 50.0
#: issue 9's targets for the lockstep stack (the experiment's flight)
TARGET_RTF_STACK = {"injected": 50.0, "vo": 25.0}
#: the flight each stack flies for the figure: RAMPC on the hourglass, take-off included
STACK_SETTING = Setting(controller="rampc", alpha=0.0)


def stack_rtf(stack: str, repeat: int = 3) -> tuple[float, float, float, float]:
    """(real-time factor, simulated s, wall s, CPU-time factor) of one experiment flight of
    ``stack``, the best of ``repeat`` flights (each the same, bit for bit: the spread is the
    machine's). The CPU-time factor (simulated s per CPU s of this process) is what the wall
    factor would be on an otherwise idle core: on a shared machine it is the steadier one."""
    best: tuple[float, float, float, float] | None = None
    for _ in range(repeat):
        flight = Flight(STACK_SETTING, FlightConfig(stack=stack))
        c0, t0 = time.process_time(), time.perf_counter()
        flight.run()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        run = (flight.sim_seconds / wall, flight.sim_seconds, wall, flight.sim_seconds / cpu)
        best = run if best is None else (max(best[0], run[0]), run[1], min(best[2], run[2]), max(best[3], run[3]))
    assert best is not None
    return best


#: source path fragment -> who owns that time (first match wins)
PACKAGES = (("pymavlink", "pymavlink (MAVLink pack/parse)"), ("services/sim", "sim"), ("bridge/", "bridge"),
            ("services/fusion", "fusion"), ("filterpy", "fusion"), ("services/mpc", "mpc"), ("osqp", "mpc"),
            ("services/vo", "vo"), ("services/camera", "camera"), ("services/runtime", "runtime"),
            ("services/experiment", "experiment"), ("numpy", "numpy (callers above)"))


def time_by_package(stack: str) -> list[tuple[str, float]]:
    """Own (tottime) seconds per package of one profiled flight of ``stack``, largest first;
    C builtins (cv2, osqp's solve, numpy ufuncs) count under "builtins / C"."""
    prof = cProfile.Profile()
    flight = Flight(STACK_SETTING, FlightConfig(stack=stack))
    prof.enable()
    flight.run()
    prof.disable()
    out: dict[str, float] = defaultdict(float)
    for (path, _, name), row in pstats.Stats(prof).stats.items():  # type: ignore[attr-defined]
        where = path if path != "~" else name
        owner = next((who for frag, who in PACKAGES if frag in where), "builtins / C (cv2, osqp, numpy)"
                     if path == "~" else "other Python")
        out[owner] += row[2]
    return sorted(out.items(), key=lambda kv: -kv[1])

TARGET_RENDER_P50_MS, TARGET_RENDER_P99_MS = 1.0, 5.0


def lockstep_rtf(camera: bool) -> tuple[float, Simulator]:
    """Sim seconds per wall second of a hover at 1 m driven like the experiment runner."""
    sim = Simulator(VehicleConfig(), SimOptions(camera_enabled=camera, seed=0))
    sim.start_offboard()
    hover = sim.autopilot.hover_thrust
    t0 = time.perf_counter()
    start = sim.now_ns
    while sim.now_ns - start < SIM_SECONDS * 1e9:
        t = sim.truth()
        r, p, thr = hold_command(t.position_ned_m, t.velocity_ned_mps, (0.0, 0.0, -1.0), hover)
        sim.set_attitude_target(r, p, 0.0, thr)
        sim.step_to(sim.now_ns + 50_000_000)
        sim.drain_imu()
        sim.drain_frames()
    return SIM_SECONDS / (time.perf_counter() - t0), sim


def _numpy_deriv(s: np.ndarray, thrust: float, tau: np.ndarray, m: float, j: np.ndarray) -> np.ndarray:
    """The same rigid-body derivative as physics.py, written on numpy arrays (reference)."""
    v, q, w = s[3:6], s[6:10], s[10:13]
    qw, qx, qy, qz = q
    z_body = np.array([2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)])
    acc = -thrust * z_body / m + np.array([0.0, 0.0, GRAVITY_MPS2])
    omega = np.array([[0, -w[0], -w[1], -w[2]], [w[0], 0, w[2], -w[1]],
                      [w[1], -w[2], 0, w[0]], [w[2], w[1], -w[0], 0]])
    dw = (tau - np.cross(w, j * w)) / j
    return np.concatenate([v, acc, 0.5 * omega @ q, dw])


def physics_step_us(n: int = 3000) -> tuple[float, float]:
    """(plain-float step, numpy-array RK4 reference) [us per step]."""
    v = VehicleConfig()
    phys = HexrotorPhysics(v.airframe)
    phys.reset((0.0, 0.0, -5.0), rotor_cmd=[0.7] * 6)
    cmds = [0.7] * 6
    t0 = time.perf_counter()
    for _ in range(n):
        phys.step(0.002, cmds)
    plain = (time.perf_counter() - t0) / n * 1e6
    s = np.zeros(13)
    s[6] = 1.0
    j, tau, h = np.array(v.airframe.inertia_kgm2), np.zeros(3), 0.002
    t0 = time.perf_counter()
    for _ in range(n):
        k1 = _numpy_deriv(s, 14.7, tau, 1.5, j)
        k2 = _numpy_deriv(s + 0.5 * h * k1, 14.7, tau, 1.5, j)
        k3 = _numpy_deriv(s + 0.5 * h * k2, 14.7, tau, 1.5, j)
        k4 = _numpy_deriv(s + h * k3, 14.7, tau, 1.5, j)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        s[6:10] /= np.linalg.norm(s[6:10])
    ref = (time.perf_counter() - t0) / n * 1e6
    return plain, ref


def bare_warp_ms(n: int = 200) -> float:
    """Reference: one cv2.warpPerspective of a 640x480 mono8 image, nothing else [ms p50]."""
    src = np.random.default_rng(0).integers(0, 255, (480, 640), dtype=np.uint8)
    hmat = np.array([[1.0, 0.01, 3.0], [0.0, 1.0, 2.0], [0.0, 0.0, 1.0]])
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        cv2.warpPerspective(src, hmat, (640, 480))
        out.append(time.perf_counter() - t0)
    return float(np.median(out) * 1e3)


def stack_section(bare_rtf: float) -> None:
    print("Lockstep real-time factor of the stack's real nodes, one experiment flight each (connect, offboard, "
          "arm, 3 s take-off, 1.5 s hover, the 14 s hourglass + 0.5 s, RAMPC alpha = 0): "
          f"{', '.join(STACK_FOR_ESTIMATOR.values())}. Beside it, the bare simulated vehicle's factor of the "
          f"same run ({bare_rtf:.0f}x, camera off, below): the stack's share of a loaded machine.\n")
    print(f"Load average at the start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs. Each row is the best "
          "of 3 flights (the same flight bit for bit; the spread is the machine's).\n")
    print("| stack | simulated | wall | real-time factor | CPU-time factor | bare sim / stack | target |")
    print("|---|---|---|---|---|---|---|")
    for kind, stack in STACK_FOR_ESTIMATOR.items():
        rtf, sim_s, wall_s, cpu_rtf = stack_rtf(stack)
        target = TARGET_RTF_STACK[kind]
        print(f"| {stack} | {sim_s:.1f} s | {wall_s:.1f} s | {rtf:.1f}x | {cpu_rtf:.1f}x | {bare_rtf / rtf:.1f} | "
              f">= {target:.0f}x: "
              f"{'met' if rtf >= target else 'NOT met'} |")
    for stack in STACK_FOR_ESTIMATOR.values():
        rows = time_by_package(stack)
        total = sum(t for _, t in rows)
        print(f"\nWhere the time of {stack} goes (cProfile own time, {total:.1f} s profiled):\n")
        print("| package | share |")
        print("|---|---|")
        for who, t in rows[:9]:
            print(f"| {who} | {100 * t / total:.0f} % |")
    print()


def main() -> None:
    logging.disable(logging.WARNING)   # the VO flight's late-setpoint warnings are not figures
    print("## Sim\n")
    print(f"Machine: {describe()}.\n")
    rtf_off, _ = lockstep_rtf(camera=False)
    stack_section(rtf_off)
    rtf_on, sim_cam = lockstep_rtf(camera=True)
    render = np.array(sim_cam.render_times_s) * 1e3
    r50, r99 = float(np.percentile(render, 50)), float(np.percentile(render, 99))
    plain_us, numpy_us = physics_step_us()
    warp_ms = bare_warp_ms()
    ok = lambda c: "met" if c else "NOT met"  # noqa: E731
    print(f"The bare simulated vehicle in lockstep: hover at 1 m for {SIM_SECONDS:.0f} s of simulated time: "
          "physics RK4 500 Hz, attitude "
          "loop 250 Hz, IMU 250 Hz, range 20 Hz, a 20 Hz setpoint client; camera "
          f"640x480 at 20 Hz ({len(render)} frames).\n")
    print("| figure | value | reference (same run) | ratio | target |")
    print("|---|---|---|---|---|")
    print(f"| lockstep real-time factor, camera off | {rtf_off:.0f}x | real time 1x | {rtf_off:.0f} | "
          f">= {TARGET_RTF_NO_CAMERA:.0f}x: {ok(rtf_off >= TARGET_RTF_NO_CAMERA)} |")
    print(f"| lockstep real-time factor, camera on | {rtf_on:.0f}x | real time 1x | {rtf_on:.0f} | "
          f">= {TARGET_RTF_CAMERA:.0f}x: {ok(rtf_on >= TARGET_RTF_CAMERA)} |")
    print(f"| render time per frame p50 | {r50:.2f} ms | bare warpPerspective 640x480 {warp_ms:.2f} ms | "
          f"{r50 / warp_ms:.1f} | <= {TARGET_RENDER_P50_MS:.0f} ms: {ok(r50 <= TARGET_RENDER_P50_MS)} |")
    print(f"| render time per frame p99 | {r99:.2f} ms | - | - | <= {TARGET_RENDER_P99_MS:.0f} ms: "
          f"{ok(r99 <= TARGET_RENDER_P99_MS)} |")
    print(f"| one physics step (RK4, plain floats) | {plain_us:.1f} us | same RK4 on numpy arrays "
          f"{numpy_us:.1f} us | {numpy_us / plain_us:.1f}x faster | - |")


if __name__ == "__main__":
    main()
