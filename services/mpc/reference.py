"""Reference trajectories: minimum-jerk (quintic) segments through waypoints with given
velocities and zero acceleration at each waypoint (the report cites a jerk-minimising
generator), the hourglass and spiral of DESIGN.md §7, and trajectories from a TOML file.

File format (deploy/trajectories/*.toml):
  name = "hourglass"
  [[waypoints]]  t_s = 0.0  position_ned_m = [0, 0, -1]  velocity_ned_mps = [0, 0, 0]
velocity_ned_mps may be omitted: zero at the ends, central differences inside.
"""
from __future__ import annotations

import math
from pathlib import Path

import msgspec
import numpy as np

from schemas.stack import load_toml_struct

Vec3 = tuple[float, float, float]


class Waypoint(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """t_s [s]; position_ned_m [m]; velocity_ned_mps [m/s] (None: derived)."""

    t_s: float
    position_ned_m: Vec3
    velocity_ned_mps: Vec3 | None = None


class TrajectoryFile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    name: str
    waypoints: list[Waypoint]


def quintic(p0, v0, p1, v1, duration: float) -> np.ndarray:
    """Coefficients c (6, dim) of p(s) = sum c_i s^i with p, v given and a = 0 at both ends."""
    t = duration
    p0, v0, p1, v1 = map(np.asarray, (p0, v0, p1, v1))
    m = np.array([[t**3, t**4, t**5], [3 * t**2, 4 * t**3, 5 * t**4], [6 * t, 12 * t**2, 20 * t**3]])
    rhs = np.stack([p1 - p0 - v0 * t, v1 - v0, np.zeros_like(p0)])
    c345 = np.linalg.solve(m, rhs)
    return np.vstack([p0, v0, np.zeros_like(p0), c345])


class MinJerkTrajectory:
    """Piecewise quintic through waypoints; holds the last waypoint after the end."""

    def __init__(self, times: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                 name: str = ""):
        times = np.asarray(times, float)
        if times.size < 2 or np.any(np.diff(times) <= 0):
            raise ValueError("waypoint times must be at least two and strictly increasing")
        self.name = name
        self.times = times
        self.positions = np.asarray(positions, float)
        self.velocities = np.asarray(velocities, float)
        self.coeffs = [quintic(self.positions[i], self.velocities[i], self.positions[i + 1],
                               self.velocities[i + 1], times[i + 1] - times[i])
                       for i in range(times.size - 1)]
        # (segments, 6, 2 dim) for horizon(): [p | v] = s^(0..5) @ [c | D c], D the derivative
        # of a power series (coefficient i of p' is (i + 1) c_{i+1})
        stack = np.stack(self.coeffs)
        deriv = np.zeros_like(stack)
        deriv[:, :5] = np.arange(1, 6)[None, :, None] * stack[:, 1:]
        self._pv_coeffs = np.concatenate([stack, deriv], axis=2)
        self._powers = np.arange(6)

    @property
    def duration_s(self) -> float:
        return float(self.times[-1] - self.times[0])

    def sample(self, t_s: float) -> np.ndarray:
        """[p (3), v (3)] at t_s (clamped to the trajectory's span)."""
        t = min(max(t_s, self.times[0]), self.times[-1])
        i = min(int(np.searchsorted(self.times, t, side="right")) - 1, len(self.coeffs) - 1)
        s = t - self.times[i]
        c = self.coeffs[i]
        pw = s ** np.arange(6)
        dpw = np.r_[0.0, np.arange(1, 6) * s ** np.arange(5)]
        return np.r_[pw @ c, dpw @ c] if t_s <= self.times[-1] else np.r_[pw @ c, np.zeros(3)]

    def horizon(self, t_s: float, steps: int, period_s: float) -> np.ndarray:
        """(steps + 1, 6) reference r_0..r_N at t_s + j T: sample() at every time, vectorised
        (one product with the [p | v] coefficients of each time's segment)."""
        t_req = t_s + period_s * np.arange(steps + 1)
        t = np.minimum(np.maximum(t_req, self.times[0]), self.times[-1])
        i = np.minimum(np.searchsorted(self.times, t, side="right") - 1, len(self.coeffs) - 1)
        pw = (t - self.times[i])[:, None] ** self._powers
        out = np.matmul(pw[:, None, :], self._pv_coeffs[i])[:, 0]
        out[t_req > self.times[-1], 3:] = 0.0
        return out

    def max_speed_mps(self, dt_s: float = 0.01) -> float:
        ts = np.arange(self.times[0], self.times[-1], dt_s)
        return float(max(np.max(np.abs(self.sample(t)[3:])) for t in ts))


def derived_velocities(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Zero at the ends, central differences inside."""
    v = np.zeros_like(positions)
    v[1:-1] = (positions[2:] - positions[:-2]) / (times[2:] - times[:-2])[:, None]
    return v


def from_waypoints(wps: list[Waypoint], name: str = "") -> MinJerkTrajectory:
    times = np.array([w.t_s for w in wps])
    pos = np.array([w.position_ned_m for w in wps])
    vel = derived_velocities(times, pos)
    for i, w in enumerate(wps):
        if w.velocity_ned_mps is not None:
            vel[i] = w.velocity_ned_mps
    return MinJerkTrajectory(times, pos, vel, name)


def load_trajectory(path: str | Path) -> MinJerkTrajectory:
    spec = load_toml_struct(path, TrajectoryFile, ValueError)
    return from_waypoints(spec.waypoints, spec.name)


def hourglass(side_m: float = 1.5, height_m: float = 1.0, duration_s: float = 14.0
              ) -> MinJerkTrajectory:
    """Straight lines between the corners of an hourglass, stopping at each (DESIGN.md §7)."""
    h = side_m / 2.0
    corners = [(0, 0), (h, h), (h, -h), (-h, h), (-h, -h), (0, 0)]
    times = np.linspace(0.0, duration_s, len(corners))
    pos = np.array([(n, e, -height_m) for n, e in corners])
    return MinJerkTrajectory(times, pos, np.zeros_like(pos), "hourglass")


def spiral(radius_m: float = 1.5, turns: float = 2.0, height_m: float = 1.0,
           z_amp_m: float = 0.3, z_periods: float = 3.0, duration_s: float = 17.0,
           n_points: int = 25) -> MinJerkTrajectory:
    """Spiral converging to the origin in x-y, sinusoidal z around height_m (DESIGN.md §7)."""
    s = np.linspace(0.0, 1.0, n_points)
    ang = 2.0 * math.pi * turns * s
    rad = radius_m * (1.0 - s)
    z = -height_m - z_amp_m * np.sin(2.0 * math.pi * z_periods * s)
    pos = np.stack([rad * np.cos(ang), rad * np.sin(ang), z], axis=1)
    times = s * duration_s
    vel = derived_velocities(times, pos)
    return MinJerkTrajectory(times, pos, vel, "spiral")


def reference_positions(trajectory: MinJerkTrajectory, dt_s: float = 0.01) -> np.ndarray:
    """(n, 3) positions of the reference sampled every dt_s [s] (its reachable region)."""
    ts = np.arange(trajectory.times[0], trajectory.times[-1] + dt_s, dt_s)
    return np.array([trajectory.sample(float(t))[:3] for t in ts])
