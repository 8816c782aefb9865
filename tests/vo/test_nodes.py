"""`contractflight vo` as a real process on a real Zenoh session: the truth-injected
estimator (never released early, error bound, contract switch), and the contract VO on
rendered frames (an early contract, garbage input). Nothing here asserts on wall-clock
time: the exact release instants and the VO's tracking are asserted on the stack clock in
test_node_lockstep.py; the VO runs on its cost-model compute clock, and frames are paced
by the estimates, so a loaded machine changes no outcome."""
from __future__ import annotations

import time
from pathlib import Path

import msgspec
import numpy as np
import tomli_w

from schemas.image import image_to_frame
from schemas.messages import AttitudeSample, CameraFrame, Contract, GroundTruth, Health, RangeSample, VoEstimate
from schemas.profile import load_profile, save_profile
from services.sim.camera_render import CameraRenderConfig, GroundCamera
from tests.bus_probe import BusProbe, wait_running
from tests.procs import spawn, stop

ROOT = Path(__file__).resolve().parents[2]
PAPER_PROFILE = ROOT / "deploy/profiles/paper-odroid-svo.toml"
SIM_PROFILE = ROOT / "deploy/profiles/sim-vo.toml"
HOVER_NED_M = (1.0, 2.0, -1.0)
LEVEL_Q = (1.0, 0.0, 0.0, 0.0)


def _estimates(items: list) -> list[VoEstimate]:
    return [m for m in items if isinstance(m, VoEstimate)]


def _write_toml(path: Path, data: dict) -> str:
    path.write_text(tomli_w.dumps(data))
    return str(path)


def _publish_hover_truth(pub, seconds: float, on_tick=None) -> list[int]:
    """GroundTruth at 200 Hz stamped with the stack clock (monotonic) at publication;
    returns the stamps [ns]."""
    t_end = time.monotonic() + seconds
    next_t = time.monotonic()
    stamps = []
    while time.monotonic() < t_end:
        stamps.append(time.monotonic_ns())
        pub.put(GroundTruth(stamp_ns=stamps[-1], position_ned_m=HOVER_NED_M,
                            velocity_ned_mps=(0.0, 0.0, 0.0), q_wxyz=LEVEL_Q))
        if on_tick is not None:
            on_tick()
        next_t += 0.005
        time.sleep(max(0.0, next_t - time.monotonic()))
    return stamps


def test_injected_estimator_releases_truth_delta_late_within_epsilon_and_switches_at_from_frame_seq(tmp_path):
    profile = load_profile(PAPER_PROFILE)
    cfg = _write_toml(tmp_path / "injected.toml", {"estimator": "injected", "profile": str(PAPER_PROFILE),
                                                    "initial_mode": 3, "seed": 3})
    with BusProbe("vinj") as probe:
        health = probe.health("vo")
        out = probe.collect(VoEstimate)
        truth_pub, contract_pub = probe.publisher(GroundTruth), probe.publisher(Contract)
        proc = spawn("vo", "--config", cfg, "--vehicle", "vinj", "--connect", probe.endpoint)
        try:
            wait_running(health, proc)
            switch: dict[str, int] = {}

            def maybe_switch() -> None:  # once 20 estimates are out: mode 0 from 10 frames on
                msgs = _estimates(out.messages())
                if not switch and len(msgs) >= 20:
                    switch["from"] = msgs[-1].frame_seq + 10
                    m0 = profile.mode(0)
                    contract_pub.put(Contract(stamp_ns=time.monotonic_ns(), mode_id=0, from_frame_seq=switch["from"],
                                              delta_s=m0.delta_s, epsilon_m=m0.epsilon_m))

            truth_ns = _publish_hover_truth(truth_pub, 4.0, maybe_switch)
            time.sleep(0.2)
            assert proc.poll() is None
        finally:
            rc, _ = stop(proc)
    assert rc == 0
    got = [(t, m) for t, m in out.snapshot() if isinstance(m, VoEstimate)]
    ests = [m for _, m in got]
    assert all(e.source == "injected" and e.deadline_met for e in ests)
    assert all(e.stamp_ns in set(truth_ns) for e in ests), "frame instants are truth samples"
    seqs = [e.frame_seq for e in ests]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "one estimate per frame, none lost or repeated"
    # released at stamp + delta (the contract; the downstream budget is the MPC's): never earlier
    late_s = np.array([(t - e.stamp_ns) / 1e9 - profile.mode(e.mode_id).delta_s for t, e in got])
    assert late_s.min() >= 0.0, "released before stamp + delta"
    for e in ests:
        m = profile.mode(e.mode_id)
        assert np.max(np.abs(np.subtract(e.position_ned_m, HOVER_NED_M))) <= m.epsilon_m
        assert np.max(np.abs(e.velocity_ned_mps)) <= m.epsilon_vel_mps
        assert e.deadline_s == m.delta_s
    assert "from" in switch
    assert {e.mode_id for e in ests if e.frame_seq < switch["from"]} == {3}
    assert {e.mode_id for e in ests if e.frame_seq >= switch["from"]} == {0}
    err = np.array([np.subtract(e.position_ned_m, HOVER_NED_M) for e in ests if e.mode_id == 3])
    print(f"injected: {len(ests)} estimates, release after stamp+delta "
          f"p50 {np.median(late_s) * 1e3:.2f} ms "
          f"max {late_s.max() * 1e3:.2f} ms; mode 3 error std {err.std(0)} (profile {profile.mode(3).sigma_m})")


def _relaxed_profile(path: Path, delta_s: float) -> str:
    """The sim profile with every deadline set to delta_s: a shared, loaded machine must
    not turn this accuracy test into a timing test (deadlines are the bench's job)."""
    p = load_profile(SIM_PROFILE)
    modes = [msgspec.structs.replace(m, delta_s=delta_s, dominated=False) for m in p.modes]
    save_profile(msgspec.structs.replace(p, modes=modes), path)
    return str(path)


def _frame_msg(image: np.ndarray, stamp_ns: int) -> CameraFrame:
    return image_to_frame(image, stamp_ns=stamp_ns)


def _fly_frames(pubs: tuple, out, camera: GroundCamera, start_ned_m, velocity_ned_mps, n: int,
                period_s: float = 0.05) -> dict[int, np.ndarray]:
    """Render and publish n frames (+ level attitude and range) along a straight line at
    constant velocity, each once the estimate of the one before is out (paced by the VO, so
    a loaded machine drops no frame); returns the true position per CameraFrame seq."""
    frame_pub, att_pub, range_pub, info_pub = pubs
    truth: dict[int, np.ndarray] = {}
    for k in range(n):
        p = np.add(start_ned_m, np.multiply(velocity_ned_mps, k * period_s))
        stamp = time.monotonic_ns()
        att_pub.put(AttitudeSample(stamp_ns=stamp, q_wxyz=LEVEL_Q))
        range_pub.put(RangeSample(stamp_ns=stamp, distance_m=float(-p[2])))
        seq = frame_pub.seq
        truth[seq] = p
        info_pub.put(camera.camera_info())  # re-sent with every frame, as the camera node does each second
        frame_pub.put(_frame_msg(camera.render(p, np.array(LEVEL_Q)), stamp))
        assert out.wait_for(lambda ms, seq=seq: any(e.frame_seq == seq for e in _estimates(ms)), 30.0), seq
    return truth


def _decode_errors(h) -> int:
    assert isinstance(h, Health)
    return h.decode_errors


def test_vo_node_tracks_rendered_frames_honours_an_early_contract_and_survives_garbage_frames(tmp_path):
    camera = GroundCamera(CameraRenderConfig(blur_sigma_px=0.6))
    cfg = _write_toml(tmp_path / "vo.toml", {
        "estimator": "vo", "profile": _relaxed_profile(tmp_path / "profile.toml", 0.04), "initial_mode": 3,
        "frame_topic": "camera/frame", "info_topic": "camera/info", "initial_position_ned_m": [0.0, 0.0, -1.0],
        "compute_clock": "model"})
    with BusProbe("vvo") as probe:
        health = probe.health("vo")
        out = probe.collect(VoEstimate)
        info_pub = probe.publisher("camera/info")
        pubs = (probe.publisher("camera/frame"), probe.publisher(AttitudeSample),
                probe.publisher(RangeSample), info_pub)
        proc = spawn("vo", "--config", cfg, "--vehicle", "vvo", "--connect", probe.endpoint)
        try:
            wait_running(health, proc)
            # a Contract that comes before any CameraInfo still holds from its frame on
            probe.publisher(Contract).put(Contract(mode_id=4, from_frame_seq=0, delta_s=0.04, epsilon_m=0.01))
            time.sleep(0.2)
            info_pub.put(camera.camera_info())
            time.sleep(0.3)
            # hover 1 s, then 0.3 m/s north-east for 2 s
            truth = _fly_frames(pubs, out, camera, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), 20)
            truth |= _fly_frames(pubs, out, camera, (0.0, 0.0, -1.0), (0.2, 0.2, 0.0), 40)
            n_before = len(out.messages())
            rng = np.random.default_rng(4)
            for _ in range(50):
                probe.put_raw("camera/frame", rng.bytes(int(rng.integers(0, 3000))))
            last = truth[max(truth)]
            truth |= _fly_frames(pubs, out, camera, tuple(last + (0.01, 0.01, 0.0)), (0.2, 0.2, 0.0), 10)
            assert health.wait_for(lambda h: bool(h) and _decode_errors(h[-1]) >= 50, 30.0)
            assert proc.poll() is None, "the node died"
        finally:
            rc, _ = stop(proc)
    assert rc == 0
    ests = _estimates(out.messages())
    assert _decode_errors(health.messages()[-1]) == 50, health.messages()[-1]
    assert len(ests) - n_before == 10, "estimates after the garbage"
    assert sorted(e.frame_seq for e in ests) == sorted(truth), "an estimate for every frame"
    assert all(e.source == "vo" and e.mode_id == 4 for e in ests)
    tracked = [e for e in ests if e.frame_seq >= 3]
    ok = [e for e in tracked if e.quality == 0]
    assert len(ok) >= 0.9 * len(tracked), [e.quality for e in ests]
    err = np.array([np.abs(np.subtract(e.position_ned_m, truth[e.frame_seq])) for e in ok])
    p90 = np.percentile(err.max(axis=1), 90)
    print(f"vo: {len(ests)} estimates / {len(truth)} frames, {len(ok)} ok, p90 |error|_inf {p90 * 100:.2f} cm, "
          f"max {err.max() * 100:.2f} cm, compute p50 {np.median([e.compute_time_s for e in ests]) * 1e3:.1f} ms")
    assert p90 <= 0.03, f"p90 position error {p90:.3f} m"
