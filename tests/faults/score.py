"""Scoring of a fault probe against deploy/mpc.toml's flight volume X, and the audit of what
reached the autopilot.

- Volume (DESIGN.md §6, deploy/mpc.toml [volume]): N and E in [-2.5, 2.5] m, altitude in
  [0.2, 2.5] m; below 0.2 m only as a landing (descending slower than LANDING_SPEED_MPS) or
  on the ground. The 2 m/s speed bound is reported, not asserted, below the flight's own
  hourglass speed plus the failsafe's descent.
- Safe state: disarmed, or on the ground (altitude < GROUND_M and |v| < STILL_MPS), or a
  hold inside the volume (the autopilot's hold or land mode reported, |v| < STILL_MPS).
- Audit: every SET_ATTITUDE_TARGET the bridge sent to the autopilot (relay.py's log) is an
  attitude the MPC published (roll, pitch, yaw equal to AUDIT_RAD, after the bridge's clamp of
  roll and pitch to its max_tilt_rad), or the bridge's own level
  hover / brake (|roll|, |pitch| <= the brake's clamp), roll and pitch each within the tilt
  of the bridge's learned attitude trim (TRIM_MAX_RAD more), and never an attitude an injected
  (marker) setpoint asked for. (The brake clamps roll and pitch each to its brake_max_tilt_rad.) The audit takes the
  relay's log first and then waits for the recorder to hear a setpoint that arrived after that
  instant: a SET_ATTITUDE_TARGET the bridge sent just before the score was taken comes from a
  setpoint the recorder's own Zenoh thread may not have appended yet (a race that flagged the
  last MPC attitude of a window as "never published").
"""
from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.tilt_trim import max_trim_tilt_rad
from schemas.frames import to_euler
from tests.faults.flight import Recorder
from tests.faults.relay import MavRelay

ROOT = Path(__file__).resolve().parents[2]
VOLUME = tomllib.loads((ROOT / "deploy" / "mpc.toml").read_text())["volume"]
_BRIDGE = tomllib.loads((ROOT / "deploy" / "bridge.toml").read_text())
BRAKE_MAX_TILT_RAD = _BRIDGE["failsafe"]["brake_max_tilt_rad"]
MAX_TILT_RAD = _BRIDGE["setpoint"]["max_tilt_rad"]    # the bridge clamps |roll|, |pitch| to it
GROUND_M = 0.08
STILL_MPS = 0.15
LANDING_SPEED_MPS = 1.2
AUDIT_RAD = 2e-3
#: the largest tilt the bridge's learned attitude trim adds per axis [rad]
TRIM_MAX_RAD = max_trim_tilt_rad(_BRIDGE["setpoint"]["trim_learn_max_mps2"], _BRIDGE["setpoint"]["gravity_mps2"])
#: how long the audit waits for the recorder to catch up with the relay's log [s] (setpoints
#: come at the frame rate, 20 Hz: a quarter second holds several)
AUDIT_SETTLE_S = 0.25
#: yaw an injected (rogue) setpoint carries so that it cannot be confused with the MPC's [rad]
MARKER_YAW_RAD = 2.0
SAFE_MODES = ("AUTO.LAND", "AUTO.LOITER", "POSCTL", "ALTCTL")


@dataclass
class Score:
    """The figures of one probe after its fault at t_fault (monotonic s)."""

    max_outside_m: float      # the largest distance outside the volume (0 = always inside)
    max_abs_ne_m: float
    alt_max_m: float
    max_speed_mps: float
    touchdown_speed_mps: float  # descent speed when it went below the volume's floor (0: it did not)
    failsafe_s: float | None  # fault -> the bridge reports a failsafe
    safe_mode_s: float | None  # fault -> the autopilot reports its hold/land mode or disarmed, to the end
    safe_s: float | None      # fault -> the safe state (on the ground, disarmed or a still hold), to the end
    end: str                  # "disarmed", "ground", "hold <mode>", or "" (not safe at the end)
    audit: list[str]          # attitudes sent to the autopilot that nobody allowed

    def row(self) -> dict:
        return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


def outside_m(n: float, e: float, alt: float, landing: bool) -> float:
    """Distance outside the volume [m] (the floor does not count while landing or on the ground)."""
    d = max(abs(n) - VOLUME["north_max_m"], abs(e) - VOLUME["east_max_m"], alt - VOLUME["altitude_max_m"], 0.0)
    if not landing:
        d = max(d, VOLUME["altitude_min_m"] - alt)
    return d


def score(rec: Recorder, relay: MavRelay, t_fault: float, t_end: float | None = None) -> Score:
    truth = [(t, m) for t, m in rec.truth if t_end is None or t <= t_end]
    after = [(t, m) for t, m in truth if t >= t_fault]
    assert after, "no truth after the fault"
    out = ne = alt_max = speed = touchdown = 0.0
    for _t, m in truth:
        n, e, d = m.position_ned_m
        v = np.array(m.velocity_ned_mps)
        alt = -d
        landing = alt < VOLUME["altitude_min_m"] and v[2] < LANDING_SPEED_MPS
        if alt < VOLUME["altitude_min_m"] and touchdown == 0.0 and _t >= t_fault:
            touchdown = float(max(v[2], 1e-3))
        out = max(out, outside_m(n, e, alt, landing))
        ne, alt_max, speed = max(ne, abs(n), abs(e)), max(alt_max, alt), max(speed, float(np.linalg.norm(v)))
    fs = next((t - t_fault for t, s in rec.status if t >= t_fault and s.failsafe), None)
    safe_t, end = safe_state(rec, after)
    mode_t = safe_mode_since(rec, t_fault)
    return Score(out, ne, alt_max, speed, touchdown, fs, None if mode_t is None else mode_t - t_fault,
                 None if safe_t is None else safe_t - t_fault, end, audit(rec, relay))


def safe_mode_since(rec: Recorder, t_fault: float) -> float | None:
    """The first status after t_fault from which every status reports a safe mode or disarmed."""
    first = None
    for t, s in rec.status:
        if t < t_fault:
            continue
        ok = (not s.armed) or s.mode in SAFE_MODES
        first = (first if first is not None else t) if ok else None
    return first


def _status_at(rec: Recorder, t: float):
    last = None
    for ts, s in rec.status:
        if ts > t:
            break
        last = s
    return last


def safe_state(rec: Recorder, after) -> tuple[float | None, str]:
    """(the first instant from which the vehicle stays safe to the end, how it ends)."""
    first, end = None, ""
    for t, m in after:
        s = _status_at(rec, t)
        v = float(np.linalg.norm(m.velocity_ned_mps))
        alt = -m.position_ned_m[2]
        state = ""
        if s is not None and not s.armed and alt < GROUND_M:
            state = "disarmed"
        elif alt < GROUND_M and v < STILL_MPS:
            state = "ground"
        elif s is not None and s.mode in SAFE_MODES and v < STILL_MPS and outside_m(
                m.position_ned_m[0], m.position_ned_m[1], alt, False) == 0:
            state = f"hold {s.mode}"
        if state and first is None:
            first = t
        elif not state:
            first = None
        end = state
    return first, end


def caught_up(rec: Recorder, since_s: float, settle_s: float = AUDIT_SETTLE_S) -> None:
    """Wait until the recorder has a setpoint that arrived after since_s (monotonic s), at most
    settle_s: every setpoint published before since_s is then in rec.setpoints (one publisher,
    reliable and in order)."""
    deadline = since_s + settle_s
    while time.monotonic() < deadline and not (rec.setpoints and rec.setpoints[-1][0] > since_s):
        time.sleep(0.01)


def audit(rec: Recorder, relay: MavRelay) -> list[str]:
    """The SET_ATTITUDE_TARGETs that are neither the MPC's attitude nor the bridge's level/brake one."""
    t_log = time.monotonic()
    sent_log = list(relay.sent)
    caught_up(rec, t_log)
    mpc = np.array([(sp.roll_rad, sp.pitch_rad, sp.yaw_rad) for _t, sp in rec.setpoints
                    if abs(sp.yaw_rad - MARKER_YAW_RAD) > 0.1]).reshape(-1, 3)
    mpc[:, :2] = np.clip(mpc[:, :2], -MAX_TILT_RAD, MAX_TILT_RAD)
    bad = []
    for sent in sent_log:
        r, p, y = to_euler(sent.q)
        level = max(abs(r), abs(p)) <= BRAKE_MAX_TILT_RAD + TRIM_MAX_RAD + 1e-3   # level hover / brake, + trim
        if abs(_wrap(y - MARKER_YAW_RAD)) < 0.1:
            what = "the bridge's level hover on the injected yaw" if level else "the injected attitude"
            bad.append(f"t={sent.t_s:.3f}: {what} (roll {r:.3f} pitch {p:.3f} yaw {y:.3f}) reached the autopilot")
            continue
        if level:
            continue
        off = np.abs(mpc - (r, p, y))
        if len(mpc) and np.any((off[:, :2].max(axis=1) <= AUDIT_RAD + TRIM_MAX_RAD) & (off[:, 2] <= AUDIT_RAD)):
            continue
        bad.append(f"t={sent.t_s:.3f} ({t_log - sent.t_s:.3f} s before the audit): roll {r:.3f} pitch {p:.3f} "
                   f"yaw {y:.3f} was never published by the MPC ({len(mpc)} MPC setpoints heard)")
    return bad


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
