"""The two knobs of the sensitivity study (DESIGN.md §7: does the verdict depend on whether
the tightened constraints bind?): fly the reference faster, and shrink the flight volume.

time_scaled: p_S(t) = p(S t), so the waypoint times become t_i / S and the waypoint
velocities S v_i (accelerations stay zero at the waypoints), rebuilt as a
services.mpc.reference.MinJerkTrajectory: the quintic through the scaled boundary
conditions is exactly the time-scaled quintic, so speeds scale by S and accelerations by S^2.
scaled_volume: X's box shrunk toward its centre by V per axis, and the speed limit times V.
Scale 1 returns the input unchanged (today's flight, bit for bit).
"""
from __future__ import annotations

import msgspec

from services.mpc.config import FlightVolume
from services.mpc.reference import MinJerkTrajectory


def time_scaled(trajectory: MinJerkTrajectory, scale: float) -> MinJerkTrajectory:
    """The same path flown `scale` times faster (scale > 1: faster)."""
    if scale <= 0.0:
        raise ValueError(f"time scale must be > 0, got {scale}")
    if scale == 1.0:
        return trajectory
    return MinJerkTrajectory(trajectory.times / scale, trajectory.positions,
                             trajectory.velocities * scale, trajectory.name)


def _shrunk(lo: float, hi: float, scale: float) -> tuple[float, float]:
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return centre - scale * half, centre + scale * half


def scaled_volume(volume: FlightVolume, scale: float) -> FlightVolume:
    """X shrunk toward its centre by `scale` in north, east and altitude; speed_max times scale."""
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"volume scale must be in (0, 1], got {scale}")
    if scale == 1.0:
        return volume
    n = _shrunk(volume.north_min_m, volume.north_max_m, scale)
    e = _shrunk(volume.east_min_m, volume.east_max_m, scale)
    a = _shrunk(volume.altitude_min_m, volume.altitude_max_m, scale)
    return msgspec.structs.replace(volume, north_min_m=n[0], north_max_m=n[1], east_min_m=e[0],
                                   east_max_m=e[1], altitude_min_m=a[0], altitude_max_m=a[1],
                                   speed_max_mps=volume.speed_max_mps * scale)
