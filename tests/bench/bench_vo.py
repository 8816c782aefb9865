"""Benchmark: contract VO compute time per mode at 640x480, camera ingest overhead and
the sim camera renderer. Run: .venv/bin/python -m tests.bench.bench_vo"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from schemas.messages import CameraInfo
from schemas.profile import Knobs, load_profile
from services.camera.ingest import FrameIngest
from services.profiler.flight_eval import run_modes_interleaved, run_vo_on_flight
from services.profiler.flight_replay import load_flight
from services.profiler.synth_flight import SynthFlightConfig, record_synthetic_flight
from services.vo.deadline import CostModel
from services.vo.vo_config import VoMode

PROFILE = "deploy/profiles/sim-vo.toml"


def _pct(x) -> tuple[float, float, float]:
    p50, p90, p99 = (float(v) * 1e3 for v in np.percentile(np.asarray(x), [50, 90, 99]))
    return p50, p90, p99


def _plain_cv2(frames, n_corners: int) -> list[float]:
    """Reference: detect + KLT + RANSAC homography, no anytime checks, no refinement."""
    out, prev, pts = [], None, None
    for f in frames:
        t0 = time.perf_counter()
        if prev is not None and pts is not None and len(pts) >= 8:
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, f.image, pts, None, winSize=(21, 21), maxLevel=3)
            good = st.ravel() == 1
            if good.sum() >= 4:
                cv2.findHomography(pts[good], nxt[good], cv2.RANSAC, 2.0)
            pts = nxt[good].reshape(-1, 1, 2)
        if pts is None or len(pts) < 0.7 * n_corners:
            pts = cv2.goodFeaturesToTrack(f.image, n_corners, 0.01, 8)
        prev = f.image
        out.append(time.perf_counter() - t0)
    return out


def _vo_section(flight) -> list[str]:
    profile = load_profile(PROFILE)
    modes = [VoMode(mode_id=m.id, knobs=m.knobs, deadline_s=0.045) for m in profile.modes]
    results = run_modes_interleaved(flight, modes)
    rows = ["| mode | #C | p50 ms | p90 ms | p99 ms | plain cv2 p90 ms | ratio p90 |", "|---|---|---|---|---|---|---|"]
    for m, r in zip(modes, results, strict=True):
        ref = _pct(_plain_cv2(flight.frames, m.knobs.n_corners))
        p = _pct(r.compute_s[3:])
        rows.append(f"| {m.mode_id} | {m.knobs.n_corners} | {p[0]:.2f} | {p[1]:.2f} | {p[2]:.2f} | "
                    f"{ref[1]:.2f} | {p[1] / ref[1]:.2f} |")
    return rows


def _ingest_section(flight) -> list[str]:
    info = CameraInfo(width=640, height=480, k=(400.0, 0, 319.5, 0, 400.0, 239.5, 0, 0, 1), d=[-0.2, 0.05, 0, 0, 0])
    ingest, half = FrameIngest(info), FrameIngest(info, width_px=320)
    bgr = [cv2.cvtColor(f.image, cv2.COLOR_GRAY2BGR) for f in flight.frames[:100]]
    rows = ["| stage | p50 ms | p90 ms | p99 ms |", "|---|---|---|---|"]
    for name, fn in (("ingest BGR->mono8+undistort", lambda im, k: ingest.process(im, 0, k)),
                     ("ingest BGR->mono8+undistort+downsize 320", lambda im, k: half.process(im, 0, k)),
                     ("reference: cv2.cvtColor only", lambda im, k: cv2.cvtColor(im, cv2.COLOR_BGR2GRAY))):
        ts = []
        for k, im in enumerate(bgr):
            t0 = time.perf_counter()
            fn(im, k)
            ts.append(time.perf_counter() - t0)
        p = _pct(ts)
        rows.append(f"| {name} | {p[0]:.3f} | {p[1]:.3f} | {p[2]:.3f} |")
    return rows


def _deadline_section(flight) -> list[str]:
    """The wall-clock figures the tests do not assert: a mode's deadline set to the p90 it was
    just measured at, and how often the anytime cut-off then meets it (target >= 99 %), next
    to the same run on the VO's cost model (the tests' deterministic clock)."""
    rows = ["| #C | measured p90 ms | met (wall) | model p90 ms | met (model) |", "|---|---|---|---|---|"]
    for n_c in (100, 300):
        relaxed = {0: VoMode(mode_id=0, knobs=Knobs(n_corners=n_c), deadline_s=0.045)}
        wall = run_vo_on_flight(flight, relaxed, 0)
        model = run_vo_on_flight(flight, relaxed, 0, cost_model=CostModel())
        p90, p90_model = (float(np.percentile(r.compute_s, 90)) for r in (wall, model))
        tight = run_vo_on_flight(flight, {0: VoMode(mode_id=0, knobs=Knobs(n_corners=n_c), deadline_s=p90)}, 0)
        tight_model = run_vo_on_flight(flight, {0: VoMode(mode_id=0, knobs=Knobs(n_corners=n_c),
                                                          deadline_s=p90_model)}, 0, cost_model=CostModel())
        rows.append(f"| {n_c} | {p90 * 1e3:.2f} | {tight.deadline_met.mean() * 100:.1f} % | "
                    f"{p90_model * 1e3:.2f} | {tight_model.deadline_met.mean() * 100:.1f} % |")
    return rows


def _at_delta_section(flight) -> list[str]:
    """Every shipped mode at its own delta on the wall clock (issue 12: p99 <= delta on an
    idle core), next to the same mode with a deadline that never binds (reference, same run)."""
    profile = load_profile(PROFILE)
    free = run_modes_interleaved(flight, [VoMode(mode_id=m.id, knobs=m.knobs, deadline_s=0.045)
                                          for m in profile.modes])
    at = run_modes_interleaved(flight, [VoMode(mode_id=m.id, knobs=m.knobs, deadline_s=m.delta_s)
                                        for m in profile.modes])
    rows = ["| mode | #C | delta ms | p50 ms | p99 ms | p99 / delta | late | free-run p99 ms (reference) | target |",
            "|---|---|---|---|---|---|---|---|---|"]
    for m, r, f in zip(profile.modes, at, free, strict=True):
        c = r.compute_s[3:]
        p50, _, p99 = _pct(c)
        ok = "ok" if p99 <= m.delta_s * 1e3 else "MISSED"
        rows.append(f"| {m.id} | {m.knobs.n_corners} | {m.delta_s * 1e3:.2f} | {p50:.2f} | {p99:.2f} | "
                    f"{p99 / (m.delta_s * 1e3):.2f} | {np.mean(c > m.delta_s) * 100:.1f} % | "
                    f"{_pct(f.compute_s[3:])[2]:.2f} | p99 <= delta {ok} |")
    return rows


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        record_synthetic_flight(path, SynthFlightConfig(duration_s=10.0), seed=42)
        flight = load_flight(path)
    lines = ["## VO", "",
             "Contract VO compute time per frame (frame arrival to estimate, 640x480, 10 s synthetic",
             "flight at 1 m, modes of deploy/profiles/sim-vo.toml run interleaved), against a plain",
             "cv2 detect+KLT+RANSAC pipeline at the same #C measured in the same run.",
             "Targets: best mode p90 <= 15 ms, fastest mode p90 <= 5 ms; ingest <= 1 ms per frame.",
             "(The renderer that makes these frames is measured in the Sim section, against a bare",
             "cv2.warpPerspective of the same size.)", ""]
    lines += _vo_section(flight) + [""] + _ingest_section(flight)
    lines += ["", "Deadline = the p90 compute time just measured (wall clock, then the cost model);",
              "share of frames that meet it with the anytime cut-off on. Target (wall): >= 99 %.", ""]
    lines += _deadline_section(flight)
    lines += ["", "Every mode of the shipped profile at its own delta (wall clock, the same flight, first",
              "3 frames left out), against the same mode with no binding deadline:", ""]
    lines += _at_delta_section(flight)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
