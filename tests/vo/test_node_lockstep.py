"""The VO node in lockstep (LocalBus + LockstepExecutor on the SteppedClock): the same
VoNode that runs as a process, asserted exactly on the stack clock. The truth-injected
estimator releases each estimate at exactly stamp + delta and switches
mode at a Contract's frame; the contract VO on rendered frames (compute time from its cost
model) tracks, honours an early Contract, and a second run repeats the first bit for bit."""
from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import tomli_w

from schemas.codec import codec_for
from schemas.image import image_to_frame
from schemas.messages import AttitudeSample, Contract, GroundTruth, RangeSample, VoEstimate
from schemas.profile import load_profile, save_profile
from services.runtime.lockstep import LockstepStack
from services.sim.camera_render import CameraRenderConfig, GroundCamera

ROOT = Path(__file__).resolve().parents[2]
PAPER_PROFILE = ROOT / "deploy/profiles/paper-odroid-svo.toml"
SIM_PROFILE = ROOT / "deploy/profiles/sim-vo.toml"
HOVER_NED_M = (1.0, 2.0, -1.0)
LEVEL_Q = (1.0, 0.0, 0.0, 0.0)
MS = 1_000_000


def _vo_stack(tmp_path: Path, config: dict) -> LockstepStack:
    cfg = tmp_path / "vo.toml"
    cfg.write_text(tomli_w.dumps(config))
    stack_file = tmp_path / "stack.toml"
    stack_file.write_text(f'vehicle = "lv"\nclock = "lockstep"\n[[services]]\nname = "vo"\ncommand = "vo"\n'
                          f'config = "{cfg}"\n')
    return LockstepStack.from_file(stack_file, check_encoding=True)


def test_injected_estimates_are_released_at_exactly_stamp_plus_delta(tmp_path):
    profile = load_profile(PAPER_PROFILE)
    stack = _vo_stack(tmp_path, {"estimator": "injected", "profile": str(PAPER_PROFILE),
                                 "initial_mode": 3, "seed": 3})
    got: list[tuple[int, VoEstimate]] = []
    with stack:
        stack.tap(VoEstimate, lambda e: got.append((stack.now_ns(), e)))
        truth, contract = stack.bus.publisher(GroundTruth), stack.bus.publisher(Contract)
        t0 = stack.now_ns() + 1000 * MS
        switch_from = None
        for t in range(t0, t0 + 3000 * MS, 5 * MS):   # truth at 200 Hz
            stack.run_until(t)
            truth.put(GroundTruth(stamp_ns=t, position_ned_m=HOVER_NED_M, velocity_ned_mps=(0.0, 0.0, 0.0),
                                  q_wxyz=LEVEL_Q))
            if switch_from is None and len(got) >= 20:
                switch_from = got[-1][1].frame_seq + 10
                m0 = profile.mode(0)
                contract.put(Contract(stamp_ns=t, mode_id=0, from_frame_seq=switch_from, delta_s=m0.delta_s,
                                      epsilon_m=m0.epsilon_m))
        stack.run_for(1.0)
        assert stack.callback_errors() == {"vo": 0}
    ests = [e for _, e in got]
    period_ns = int(round(profile.frame_period_s * 1e9))
    assert [e.frame_seq for e in ests] == list(range(60)), "one estimate per 50 ms frame instant in 3 s"
    assert [e.stamp_ns for e in ests] == [t0 + k * period_ns for k in range(60)]
    for t, e in got:
        m = profile.mode(e.mode_id)
        assert t == e.stamp_ns + int(round(m.delta_s * 1e9))
        assert e.deadline_s == m.delta_s and e.deadline_met and e.source == "injected"
        assert np.max(np.abs(np.subtract(e.position_ned_m, HOVER_NED_M))) <= m.epsilon_m
        assert np.max(np.abs(e.velocity_ned_mps)) <= m.epsilon_vel_mps
    assert switch_from is not None
    assert [e.mode_id for e in ests] == [3] * switch_from + [0] * (60 - switch_from)


def _relaxed_profile(path: Path, delta_s: float) -> str:
    """The sim profile with every deadline set to delta_s."""
    p = load_profile(SIM_PROFILE)
    save_profile(msgspec.structs.replace(p, modes=[msgspec.structs.replace(m, delta_s=delta_s, dominated=False)
                                                   for m in p.modes]), path)
    return str(path)


def _fly_vo(tmp_path: Path, images: list[np.ndarray], truth: list[np.ndarray],
            camera: GroundCamera) -> list[tuple[int, VoEstimate]]:
    stack = _vo_stack(tmp_path, {"estimator": "vo", "profile": _relaxed_profile(tmp_path / "p.toml", 0.01),
                                 "initial_mode": 3, "compute_clock": "model",
                                 "initial_position_ned_m": [float(v) for v in truth[0]]})
    got: list[tuple[int, VoEstimate]] = []
    with stack:
        stack.tap(VoEstimate, lambda e: got.append((stack.now_ns(), e)))
        frame_pub, info_pub = stack.bus.publisher("camera/frame"), stack.bus.publisher("camera/info")
        att_pub, range_pub = stack.bus.publisher(AttitudeSample), stack.bus.publisher(RangeSample)
        stack.bus.publisher(Contract).put(Contract(mode_id=4, from_frame_seq=0, delta_s=0.01, epsilon_m=0.01))
        # ^ before any CameraInfo: it still holds from its frame on
        stack.run_for(0.1)
        info_pub.put(camera.camera_info())
        t0 = stack.now_ns() + 100 * MS
        for k, (image, p) in enumerate(zip(images, truth, strict=True)):
            t = t0 + k * 50 * MS
            stack.run_until(t)
            att_pub.put(AttitudeSample(stamp_ns=t, q_wxyz=LEVEL_Q))
            range_pub.put(RangeSample(stamp_ns=t, distance_m=float(-p[2])))
            frame_pub.put(image_to_frame(image, seq=k, stamp_ns=t))
        stack.run_for(0.1)
        assert stack.callback_errors() == {"vo": 0}
    return got


def test_vo_node_tracks_rendered_frames_honours_an_early_contract_and_repeats_bit_for_bit(tmp_path):
    camera = GroundCamera(CameraRenderConfig(blur_sigma_px=0.6))
    truth = [np.add((0.0, 0.0, -1.0), np.multiply((0.2, 0.2, 0.0), max(k - 10, 0) * 0.05)) for k in range(40)]
    images = [camera.render(p, np.array(LEVEL_Q)) for p in truth]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first = _fly_vo(tmp_path / "a", images, truth, camera)
    assert [e.frame_seq for _, e in first] == list(range(40)), "an estimate for every frame"
    assert all(t == e.stamp_ns for t, e in first), "published at the frame's own stack time"
    assert all(e.source == "vo" and e.mode_id == 4 and e.deadline_s == 0.01 for _, e in first)
    ok = [e for _, e in first[3:] if e.quality == 0]
    assert len(ok) >= 0.9 * 37, [e.quality for _, e in first]
    err = np.array([np.abs(np.subtract(e.position_ned_m, truth[e.frame_seq])).max() for e in ok])
    assert np.percentile(err, 90) <= 0.03
    second = _fly_vo(tmp_path / "b", images, truth, camera)
    enc = codec_for(VoEstimate).encode
    assert [(t, enc(e)) for t, e in first] == [(t, enc(e)) for t, e in second]
