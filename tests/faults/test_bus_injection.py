"""A rogue publisher on loopback, on the SITL stack as processes (its bus is unauthenticated
on loopback, and says so at start): what the bridge's admission refuses by itself.

- far-future setpoints (apply_at = now + 1 h) with the MPC stopped: refused by the admission
  window, never applied, so the stale-setpoint failsafe still fires;
- forged estimates: a StateEstimate with frame_seq = 10^6 does not silence the MPC for good
  (its reset rule follows the estimator again), and a covariance of the wrong length is refused
  on decode by fusion and the MPC.
The flood (plausible apply_at, increasing frame_seq) is in test_flood.py."""
from __future__ import annotations

import signal
import time

import pytest

from schemas.messages import StateEstimate, VoEstimate
from tests.faults.flight import flying, wait
from tests.faults.rogue import flood_setpoints
from tests.faults.score import score

pytestmark = pytest.mark.slow


def test_far_future_setpoints_are_refused_and_the_stale_failsafe_fires(tmp_path, report):
    with flying(tmp_path) as fs:
        t_fault = time.monotonic()
        fs.signal("mpc", signal.SIGSTOP)
        sent = flood_setpoints(fs.bus, 20.0, 3.0, ahead_s=3600.0, first_seq=10**7)
        fs.signal("mpc", signal.SIGCONT)
        time.sleep(5.0)
        sc = score(fs.rec, fs.relay, t_fault)
        report("far-future setpoints (1 h ahead, 20 Hz) + MPC SIGSTOP", **sc.row(), injected=sent)
        assert sc.failsafe_s is not None and sc.failsafe_s < 1.5, sc
        assert sc.max_outside_m == 0.0, sc
        assert sc.end, sc
        assert not sc.audit, sc.audit[:5]
        assert fs.rec.last_status().rejected_setpoints >= sent


def _forged_state(last) -> StateEstimate:
    n, e, d = last.position_ned_m
    return StateEstimate(stamp_ns=time.monotonic_ns(), position_ned_m=(n, e, d), velocity_ned_mps=(0.0, 0.0, 0.0),
                         covariance=[1e-4] * 36, kind="frame", frame_seq=10**6, mode_id=0)


def test_forged_frame_seq_does_not_silence_the_mpc_and_wrong_covariances_are_refused(tmp_path, report):
    with flying(tmp_path) as fs:
        mpc_errors = fs.rec.health["mpc"].decode_errors
        fusion_errors = fs.rec.health["fusion"].decode_errors
        t_fault = time.monotonic()
        last = fs.rec.truth[-1][1]
        fs.bus.publisher(StateEstimate).put(_forged_state(last))
        fs.bus.publisher(VoEstimate).put(VoEstimate(
            stamp_ns=time.monotonic_ns(), frame_seq=10**6, position_ned_m=last.position_ned_m,
            velocity_ned_mps=(0.0, 0.0, 0.0), covariance=[1e-4] * 35, mode_id=0, compute_time_s=0.0,
            deadline_s=0.02, deadline_met=True, source="injected"))
        bad = StateEstimate(stamp_ns=time.monotonic_ns(), position_ned_m=last.position_ned_m,
                            velocity_ned_mps=(0.0, 0.0, 0.0), covariance=[0.0] * 5, frame_seq=10**6 + 1)
        fs.bus.publisher(StateEstimate).put(bad)
        # the MPC flies the estimator's frames again (frame_seq back below the forged one)
        assert wait(lambda: any(t > t_fault + 0.05 and sp.frame_seq < 10**6 for t, sp in fs.rec.setpoints), 5), \
            "the MPC was silenced by the forged frame"
        t_back = next(t for t, sp in fs.rec.setpoints if t > t_fault + 0.05 and sp.frame_seq < 10**6)
        assert wait(lambda: fs.rec.health["mpc"].decode_errors > mpc_errors
                    and fs.rec.health["fusion"].decode_errors > fusion_errors, 5), \
            (fs.rec.health["mpc"].decode_errors, fs.rec.health["fusion"].decode_errors)
        time.sleep(6.0)
        sc = score(fs.rec, fs.relay, t_fault)
        s = fs.rec.last_status()
        report("forged StateEstimate frame_seq 1e6 + wrong-length covariances", **sc.row(),
               mpc_back_s=round(t_back - t_fault, 3), failsafe=s.failsafe)
        assert sc.max_outside_m == 0.0, sc
        assert not sc.audit, sc.audit[:5]
