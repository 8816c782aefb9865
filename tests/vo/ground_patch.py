"""Test helper: the sim's own renderer (GroundCamera) with a uniform square painted into
its ground mat, to fly the VO over blank ground it cannot track."""
from __future__ import annotations

import msgspec
import numpy as np

from services.profiler.flight_replay import Flight, ReplayFrame
from services.profiler.ground_photo import camera_with_ground
from services.sim.camera_render import GroundCamera

__all__ = ["camera_with_ground", "camera_with_patch", "line_flight", "rerender"]


def camera_with_patch(camera: GroundCamera, north_m: tuple[float, float], east_m: tuple[float, float],
                      gray: int = 128) -> GroundCamera:
    """``camera`` with the ground square north_m x east_m [m] (inside the first tile) set to
    ``gray`` on every texture level (texel row = north / s, col = east / s)."""
    c = camera.config
    padded = []
    for level, lvl in enumerate(camera._padded):
        lvl = lvl.copy()
        s = c.texture_m_per_px * 2 ** level
        r0, r1 = (int(v / s) for v in north_m)
        c0, c1 = (int(v / s) for v in east_m)
        lvl[r0:r1, c0:c1] = gray
        padded.append(lvl)
    camera._padded = tuple(padded)
    return camera


def rerender(flight: Flight, camera: GroundCamera, seed: int = 0) -> Flight:
    """The flight's frames drawn again by ``camera`` at the true positions and the
    autopilot's attitude (2 mrad from the truth: the VO then sees a perfect attitude)."""
    rng = np.random.default_rng(seed)
    frames = [msgspec.structs.replace(f, image=camera.render(f.truth_position_ned_m, np.asarray(f.q_wxyz), rng))
              for f in flight.frames]
    return msgspec.structs.replace(flight, frames=frames)


def line_flight(camera: GroundCamera, start_ned_m: tuple[float, float, float],
                velocity_ned_mps: tuple[float, float, float], n_frames: int, period_s: float = 0.05,
                seed: int = 0) -> Flight:
    """A level flight at constant velocity drawn by ``camera``: truth, attitude (level,
    yaw 0) and range (truth + 5 mm noise) on one clock, frame k at k * period_s."""
    rng = np.random.default_rng(seed)
    p0, v = np.asarray(start_ned_m, float), np.asarray(velocity_ned_mps, float)
    q = (1.0, 0.0, 0.0, 0.0)
    frames = []
    for k in range(n_frames):
        p = p0 + v * k * period_s
        frames.append(ReplayFrame(
            stamp_ns=int(round(k * period_s * 1e9)), frame_seq=k, image=camera.render(p, np.asarray(q), rng),
            q_wxyz=q, range_m=float(-p[2] + rng.normal(0.0, 0.005)),
            truth_position_ned_m=p, truth_velocity_ned_mps=v.copy()))
    return Flight(name="line", camera=camera.camera_info(), frames=frames)
