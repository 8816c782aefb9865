"""Record one flight of the real simulator (services/sim) for the fusion tests.

A test-side PD position controller on the sim's truth flies a reference (take-off to 1 m,
then a horizontal circle at about 1 m/s with a small height wave) through the sim's own
attitude-target path. The recording keeps what the fusion node would receive: every IMU
sample, the autopilot attitude at each IMU stamp (the sim's true attitude: the SITL
autopilot reports it), every range reading, and the truth at every IMU stamp. VO
estimates are made from that truth by ``vo_estimates`` (the contract's profiled error).
"""
from __future__ import annotations

import math

import numpy as np

from schemas import AttitudeSample, ImuSample, RangeSample, VoEstimate
from schemas.profile import ContractProfile
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import VehicleConfig

G = 9.80665
CIRCLE_RADIUS_M = 1.0
CIRCLE_RATE_RADPS = 1.0


def reference(t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p, v, a) of the reference in NED: climb to 1 m over 3 s, then a circle."""
    if t_s < 3.0:
        s = 0.5 - 0.5 * math.cos(math.pi * t_s / 3.0)
        return np.array([0.0, 0.0, -s]), np.zeros(3), np.zeros(3)
    u = t_s - 3.0
    ramp = min(1.0, u / 2.0)  # ease into the circle
    w = CIRCLE_RATE_RADPS * ramp
    ang = CIRCLE_RATE_RADPS * (u - 1.0) if u > 2.0 else CIRCLE_RATE_RADPS * u * u / 4.0
    r = CIRCLE_RADIUS_M
    p = np.array([r * math.sin(ang), r * (1.0 - math.cos(ang)), -1.0 - 0.1 * math.sin(0.8 * u)])
    v = np.array([r * w * math.cos(ang), r * w * math.sin(ang), -0.08 * math.cos(0.8 * u)])
    a = np.array([-r * w * w * math.sin(ang), r * w * w * math.cos(ang), 0.064 * math.sin(0.8 * u)])
    return p, v, a


class Flight:
    """A recorded flight. imu: [(ImuSample, AttitudeSample)]; ranges: [RangeSample];
    truth_t_ns (n,), truth_p (n, 3), truth_v (n, 3): truth at every IMU stamp."""

    def __init__(self) -> None:
        self.imu: list[tuple[ImuSample, AttitudeSample]] = []
        self.ranges: list[RangeSample] = []
        self.truth_t_ns: np.ndarray = np.zeros(0, dtype=np.int64)
        self.truth_p = np.zeros((0, 3))
        self.truth_v = np.zeros((0, 3))

    def truth_at(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Truth (p, v) at an IMU or frame stamp (linear interpolation between IMU stamps)."""
        t = self.truth_t_ns
        i = int(np.clip(np.searchsorted(t, t_ns), 1, len(t) - 1))
        u = (t_ns - t[i - 1]) / (t[i] - t[i - 1])
        return ((1 - u) * self.truth_p[i - 1] + u * self.truth_p[i],
                (1 - u) * self.truth_v[i - 1] + u * self.truth_v[i])


def _command(sim: Simulator, t_s: float) -> None:
    st = sim.state()
    p_ref, v_ref, a_ref = reference(t_s)
    a = a_ref + 4.0 * (p_ref - np.array(st.position_ned_m)) + 3.5 * (v_ref - np.array(st.velocity_ned_mps))
    hover = sim.autopilot.hover_thrust
    roll = float(np.clip(a[1] / G, -0.4, 0.4))
    pitch = float(np.clip(-a[0] / G, -0.4, 0.4))
    thrust = float(np.clip(hover * (G - a[2]) / G / (math.cos(roll) * math.cos(pitch)), 0.0, 1.0))
    sim.set_attitude_target(roll, pitch, 0.0, thrust)


def fly(duration_s: float, seed: int = 0) -> Flight:
    """Fly the reference for duration_s (after the sim's offboard start) and record it."""
    sim = Simulator(VehicleConfig(), SimOptions(camera_enabled=False, seed=seed))
    sim.start_offboard()
    sim.drain_imu()
    t0, flight = sim.now_ns, Flight()
    ts, ps, vs = [], [], []
    last_range, step = -1, 4_000_000
    for k in range(int(duration_s * 1e9 / step)):
        if k % 5 == 0:
            _command(sim, (sim.now_ns - t0) * 1e-9)
        sim.step_to(sim.now_ns + step)
        st = sim.state()
        for s in sim.drain_imu():
            flight.imu.append((s, AttitudeSample(seq=s.seq, stamp_ns=s.stamp_ns, q_wxyz=st.q_wxyz)))
            ts.append(s.stamp_ns)
            ps.append(st.position_ned_m)
            vs.append(st.velocity_ned_mps)
        r = sim.range()
        if r is not None and r.stamp_ns != last_range:
            last_range = r.stamp_ns
            flight.ranges.append(r)
    flight.truth_t_ns, flight.truth_p, flight.truth_v = np.array(ts), np.array(ps), np.array(vs)
    return flight


def vo_estimates(flight: Flight, profile: ContractProfile, frame_period_ns: int, rng,
                 modes=None) -> list[VoEstimate]:
    """Truth plus the contract's profiled error (white, per-axis sigma of the frame's mode)
    at every frame instant, stamped at the frame; modes cycle through ``modes``."""
    modes = modes or [m.id for m in profile.modes]
    out = []
    t_first, t_last = int(flight.truth_t_ns[0]), int(flight.truth_t_ns[-1])
    k0 = -(-t_first // frame_period_ns)
    for k in range(k0, t_last // frame_period_ns + 1):
        t = k * frame_period_ns
        mode = profile.mode(modes[k % len(modes)])
        p, v = flight.truth_at(t)
        out.append(VoEstimate(
            seq=k, stamp_ns=t, frame_seq=k, mode_id=mode.id, source="injected",
            position_ned_m=tuple((p + rng.standard_normal(3) * mode.sigma_m).tolist()),
            velocity_ned_mps=tuple((v + rng.standard_normal(3) * mode.sigma_vel_mps).tolist()),
            covariance=[0.0] * 36, compute_time_s=mode.delta_s, deadline_s=mode.delta_s,
            deadline_met=True))
    return out


class Run:
    """What a core produced over a flight: frame estimates, and at every control tick
    (t_ns, current estimate or None, status flags)."""

    def __init__(self) -> None:
        self.frames = []
        self.ticks = []


def feed(core, flight: Flight, arrivals, control_period_ns: int = 20_000_000) -> Run:
    """Drive a FusionCore in arrival order: per IMU stamp attitude, IMU, then the range
    readings and VO estimates (``arrivals``: [(arrival_ns, VoEstimate)], sorted) that have
    arrived by then; a control tick every control_period_ns. Late arrivals go at the end."""
    run, j, r = Run(), 0, 0
    ranges = flight.ranges
    for sample, att in flight.imu:
        t = sample.stamp_ns
        core.on_attitude(att)
        run.frames += core.on_imu(sample)
        while r < len(ranges) and ranges[r].stamp_ns <= t:
            run.frames += core.on_range(ranges[r])
            r += 1
        while j < len(arrivals) and arrivals[j][0] <= t:
            run.frames += core.on_vo(arrivals[j][1])
            j += 1
        if t % control_period_ns == 0:
            run.ticks.append((t, core.current(t), core.status(t).flags))
    for _, m in arrivals[j:]:
        run.frames += core.on_vo(m)
    return run


def sim_tuned_config(vehicle: VehicleConfig | None = None, **overrides):
    """FusionConfig whose noise comes from the sim vehicle's sensor data sheet: white
    accel density = 1.5 x per-sample std / sqrt(rate) (1.5 covers the zero-order hold),
    bias walk and range noise as configured."""
    import msgspec

    from services.fusion.config import FusionConfig, NoiseConfig, RangeConfig

    v = vehicle or VehicleConfig()
    noise = NoiseConfig(accel_noise_mps2_rthz=1.5 * v.imu.accel_noise_mps2 / math.sqrt(v.imu.rate_hz),
                        accel_bias_rw_mps3_rthz=max(v.imu.accel_bias_walk_mps2_sqrt_s, 1e-4),
                        init_bias_sigma_mps2=max(2.5 * v.imu.accel_bias_init_mps2, 0.01))
    cfg = FusionConfig(noise=noise, range=RangeConfig(sigma_m=max(v.range_finder.noise_m, 1e-3)))
    return msgspec.structs.replace(cfg, **overrides)
