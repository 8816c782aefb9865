"""Record one flight of the real simulator (services/sim) for the fusion tests.

A test-side PD position controller on the sim's truth flies a reference (take-off to 1 m,
then a horizontal circle at about 1 m/s with a small height wave) through the sim's own
attitude-target path. The recording keeps what the fusion node would receive: every IMU
sample, the autopilot attitude at each IMU stamp (the sim's true attitude: the SITL
autopilot reports it), every range reading, the truth at every IMU stamp, and the sim's
GroundTruth at every frame instant. VO estimates come from the project's truth-injected
estimator (services/vo/injected.py) driven by those GroundTruths (``injected_arrivals``):
the truth delayed by the contract mode's delta with its profiled, truncated error.
"""
from __future__ import annotations

import math

import numpy as np

from schemas import AttitudeSample, GroundTruth, ImuSample, RangeSample, StateEstimate, VoEstimate
from schemas.profile import ContractProfile
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import VehicleConfig
from services.vo.injected import InjectedConfig, InjectedEstimator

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
    truth_t_ns (n,), truth_p (n, 3), truth_v (n, 3): truth at every IMU stamp and frame
    instant; frame_truths: the sim's GroundTruth message at every frame instant."""

    def __init__(self) -> None:
        self.imu: list[tuple[ImuSample, AttitudeSample]] = []
        self.ranges: list[RangeSample] = []
        self.truth_t_ns: np.ndarray = np.zeros(0, dtype=np.int64)
        self.truth_p = np.zeros((0, 3))
        self.truth_v = np.zeros((0, 3))
        self.frame_truths: list[GroundTruth] = []

    def truth_at(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Truth (p, v) at a stamp (exact at IMU stamps and frame instants, linear in between)."""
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


def fly(duration_s: float, seed: int = 0, frame_period_ns: int = 50_000_000) -> Flight:
    """Fly the reference for duration_s (after the sim's offboard start) and record it.
    The sim also stops at every frame instant k * frame_period_ns (on its physics grid, so
    the physics is the same), where its GroundTruth is kept for the injected estimator."""
    sim = Simulator(VehicleConfig(), SimOptions(camera_enabled=False, seed=seed))
    sim.start_offboard()
    sim.drain_imu()
    t0, flight = sim.now_ns, Flight()
    ts, ps, vs = [], [], []
    last_range, step, cmd_ns = -1, 4_000_000, 20_000_000
    t_end, next_cmd = t0 + int(duration_s * 1e9 / step) * step, t0
    while sim.now_ns < t_end:
        if sim.now_ns >= next_cmd:
            _command(sim, (sim.now_ns - t0) * 1e-9)
            next_cmd += cmd_ns
        t = sim.now_ns
        sim.step_to(min(t0 + ((t - t0) // step + 1) * step, (t // frame_period_ns + 1) * frame_period_ns))
        st = sim.state()
        ts.append(sim.now_ns)
        ps.append(st.position_ned_m)
        vs.append(st.velocity_ned_mps)
        for s in sim.drain_imu():
            flight.imu.append((s, AttitudeSample(seq=s.seq, stamp_ns=s.stamp_ns, q_wxyz=st.q_wxyz)))
        r = sim.range()
        if r is not None and r.stamp_ns != last_range:
            last_range = r.stamp_ns
            flight.ranges.append(r)
        if sim.now_ns % frame_period_ns == 0:
            flight.frame_truths.append(sim.truth())
    flight.truth_t_ns, flight.truth_p, flight.truth_v = np.array(ts), np.array(ps), np.array(vs)
    return flight


def injected_arrivals(flight: Flight, estimator: InjectedEstimator,
                      modes: list[int] | None = None) -> list[tuple[int, VoEstimate]]:
    """Drive the project's truth-injected estimator (services/vo/injected.py) with the sim's
    GroundTruth at each frame instant, as the VO node does; [(release_ns, estimate)] with
    release_ns = stamp + the mode's delta (its ``due`` time). ``modes``: the contract mode
    requested for each next frame, cycling (None: the estimator keeps its mode)."""
    out: list[tuple[int, VoEstimate]] = []

    def release_until(t_ns: int) -> None:
        while (r := estimator.next_release_ns()) is not None and r <= t_ns:
            out.extend((r, m) for m in estimator.due(r))

    for truth in flight.frame_truths:
        release_until(truth.stamp_ns)
        if estimator.on_truth(truth) is not None and modes:
            estimator.request_mode(modes[estimator.frame_seq % len(modes)], estimator.frame_seq)
    release_until(2**62)
    return out


def vo_estimates(flight: Flight, profile: ContractProfile, frame_period_ns: int, rng,
                 modes=None) -> list[VoEstimate]:
    """The injected estimator's estimates over the flight (stamped at their frames), the
    contract mode cycling through ``modes`` (default: every mode of the profile)."""
    modes = modes or [m.id for m in profile.modes]
    est = InjectedEstimator(profile, rng, InjectedConfig(frame_period_s=frame_period_ns * 1e-9),
                            initial_mode=modes[0])
    return [m for _, m in injected_arrivals(flight, est, modes)]


class Run:
    """What a core produced over a flight: frame estimates, and at every control tick
    (t_ns, current estimate or None, status flags)."""

    def __init__(self) -> None:
        self.frames: list[StateEstimate] = []
        self.ticks: list[tuple[int, StateEstimate | None, list[str]]] = []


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
