"""Take-off and hover law used by the MPC node before the reference starts (the report's
flights start in hover): a PD on the fused estimate toward a moving target, giving
u = [roll, pitch, thrust_accel] in the MPC's convention (DESIGN.md §2). Linearised hover
model: a_n = -g*pitch, a_e = g*roll, a_d = -thrust_accel.

The contract MPC cannot take off by itself: on the ground the state is below X's
altitude floor, so every mode's QP is infeasible until the vehicle is in the air."""
from __future__ import annotations

import numpy as np

G = 9.81


def takeoff_target(t_s: float, duration_s: float, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """[p, v] of a smooth (cosine) climb from start to goal over duration_s."""
    s = min(max(t_s / duration_s, 0.0), 1.0)
    blend = 0.5 - 0.5 * np.cos(np.pi * s)
    rate = 0.5 * np.pi / duration_s * np.sin(np.pi * s) if s < 1.0 else 0.0
    return np.r_[start + blend * (goal - start), rate * (goal - start)]


def pd_input(x_hat: np.ndarray, target: np.ndarray, kp: float = 2.5, kd: float = 2.5,
             tilt_max_rad: float = 0.35, accel_max_mps2: float = 4.0) -> np.ndarray:
    """Desired acceleration a = kp (p* - p) + kd (v* - v) [m/s^2] mapped to u, clamped."""
    a = kp * (target[:3] - x_hat[:3]) + kd * (target[3:] - x_hat[3:])
    roll = np.clip(a[1] / G, -tilt_max_rad, tilt_max_rad)
    pitch = np.clip(-a[0] / G, -tilt_max_rad, tilt_max_rad)
    thrust = np.clip(-a[2], -accel_max_mps2, accel_max_mps2)
    return np.array([roll, pitch, thrust])


def takeoff_input(x_hat: np.ndarray, target: np.ndarray, had_estimate: bool,
                  blind_climb_mps2: float = 1.0) -> np.ndarray:
    """u during take-off: the PD law on a finite estimate; without one, a level blind climb
    (thrust blind_climb_mps2 above hover) while there never was an estimate (a downward
    camera on the ground sees a blank, out-of-focus mat: the VO starts in the air), and
    level hover thrust after a loss."""
    if np.all(np.isfinite(x_hat)):
        return pd_input(x_hat, target)
    return np.array([0.0, 0.0, 0.0 if had_estimate else blind_climb_mps2])
