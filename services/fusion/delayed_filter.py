"""The UKF over a short history: delayed, out-of-order and duplicate measurements fused exactly.

The filter keeps, in stamp order, every measurement of the last ``history_s`` together
with the posterior (x, P) just after it, and the IMU samples of that span. A measurement
stamped t_k is fused at t_k: the filter rolls back to the posterior of the measurement
before t_k, propagates with the stored IMU to t_k (model.py's pre-integration: exact
for the zero-order-hold IMU), updates, and re-fuses every later measurement in order.
The result depends only on the set of measurements, not on their arrival order (a
duplicate, same stamp and sensor, is dropped). A measurement stamped after the newest
IMU sample does not wait for the next one (DESIGN.md §1: the downstream latency budget
holds compute and bus only): it is fused at once on the newest sample held to its stamp
(the zero-order hold of imu_history.py), and fused again, exactly, when IMU covers its
stamp; only the first fusion is returned (a frame estimate is published once). The
current state is the newest posterior propagated with the IMU to "now" (holding the last
sample).
"""
from __future__ import annotations

import bisect
import math
from collections import Counter
from collections.abc import Iterator

import numpy as np

from services.fusion.config import FusionConfig
from services.fusion.imu_history import ImuHistory
from services.fusion.measurements import Measurement
from services.fusion.model import DIM_X, process_noise, propagate_sigmas
from services.fusion.ukf import BatchedUKF

State = tuple[int, np.ndarray, np.ndarray]  # (t_ns, x (9,), P (9, 9))
MAX_PENDING = 256


def _key(m: Measurement) -> tuple[int, int]:
    return m.key


class DelayedFilter:
    """Measurement history + IMU history + one BatchedUKF doing the arithmetic.

    counts: Counter of events ("duplicate", "too_old", "gate_reject", "reinit", ...).
    """

    def __init__(self, cfg: FusionConfig) -> None:
        self.cfg = cfg
        self.ukf = BatchedUKF(DIM_X, cfg.ukf.alpha, cfg.ukf.beta, cfg.ukf.kappa)
        self.imu = ImuHistory()
        self.meas: list[Measurement] = []
        self.n_done = 0  # meas[:n_done] fused (posterior known); the rest wait for any IMU
        self.n_held = 0  # meas[n_held:n_done] fused on the held last IMU sample (beyond the IMU)
        self.base: State | None = None  # state just before meas[0]; None = not initialised
        self.counts: Counter[str] = Counter()
        self.consecutive_vo_rejects = 0
        self._history_ns = int(cfg.history_s * 1e9)

    # --- inputs -------------------------------------------------------------------------
    def add_imu(self, t_ns: int, rf: np.ndarray, rot: np.ndarray) -> list[Measurement]:
        """A new IMU sample (R f and R at t_ns, newer than the last: caller checks);
        returns the measurements fused for the first time (those that came before any IMU);
        a measurement fused on the held sample whose stamp this one covers is fused again."""
        self.imu.append(t_ns, rf, rot)
        if self.n_held < self.n_done and self.meas[self.n_held].t_ns <= t_ns:
            self.n_done = self.n_held  # IMU now covers a measurement fused on a held sample: redo it
        fresh = self._advance()
        self._prune(t_ns - self._history_ns)
        return fresh

    def add_measurement(self, m: Measurement) -> list[Measurement]:
        """Insert a measurement at its stamp (rolling back when it is older than fused
        ones); returns the measurements fused for the first time ([] when it waits)."""
        return [f for fresh in self.add_measurement_steps(m) for f in fresh]

    def add_measurement_steps(self, m: Measurement) -> Iterator[list[Measurement]]:
        """add_measurement in two steps: yields the first-time fusions as soon as they are
        made, then re-fuses the later measurements of a roll-back when resumed (the same
        arithmetic in the same order; a frame estimate can go out before the re-fusion).
        Exhaust it before the next input (an input left half-done is finished by the next
        one's fusion, not necessarily in the same order)."""
        horizon = self.imu.last_ns
        if (horizon is not None and m.t_ns < horizon - self._history_ns) or (
                self.base is not None and m.t_ns <= self.base[0]):
            self.counts["too_old"] += 1
            return
        j = bisect.bisect_left(self.meas, m.key, key=_key)
        if j < len(self.meas) and self.meas[j].key == m.key:
            self.counts["duplicate"] += 1
            return
        if len(self.meas) - self.n_done >= MAX_PENDING and (horizon is None or m.t_ns > horizon):
            self.counts["pending_overflow"] += 1
            return
        self.meas.insert(j, m)
        if j < self.n_done:
            self.counts["rolled_back"] += 1
            self.n_done, self.n_held = j, min(self.n_held, j)
        yield from self._advance_steps()

    def reset(self, from_ns: int | None = None) -> None:
        """Forget the state: the next usable VO estimate at or after from_ns initialises
        the filter (measurements before from_ns are dropped; None = all)."""
        self.counts["reinit"] += 1
        self.consecutive_vo_rejects = 0
        self.meas = [] if from_ns is None else [m for m in self.meas if m.t_ns >= from_ns]
        self.base = None
        self.n_done = self.n_held = 0

    # --- outputs ------------------------------------------------------------------------
    @property
    def initialised(self) -> bool:
        return self._state_before(self.n_done) is not None

    def latest(self) -> State | None:
        """Newest posterior (t, x, P), None before initialisation."""
        return self._state_before(self.n_done)

    def state_at(self, t_ns: int) -> State | None:
        """Newest posterior propagated with IMU to t_ns (>= its stamp), not stored."""
        s = self.latest()
        if s is None or len(self.imu) == 0:
            return s
        if t_ns <= s[0]:
            return s
        self._predict(s, t_ns)
        return (t_ns, self.ukf.x.copy(), self.ukf.P.copy())

    # --- internals ----------------------------------------------------------------------
    def _state_before(self, i: int) -> State | None:
        if i == 0:
            return self.base
        m = self.meas[i - 1]
        return None if m.x_post is None or m.p_post is None else (m.t_ns, m.x_post, m.p_post)

    def _predict(self, s: State, t_ns: int) -> None:
        self.ukf.set_state(s[1], s[2])
        if t_ns > s[0]:
            pre = self.imu.preintegrate(s[0], t_ns)
            q = process_noise(pre.dt_s, self.cfg.noise.accel_noise_mps2_rthz,
                              self.cfg.noise.accel_bias_rw_mps3_rthz)
            self.ukf.predict_batch(lambda sig: propagate_sigmas(sig, pre), q)

    def _advance(self) -> list[Measurement]:
        """Fuse meas[n_done:] (on the held last IMU sample beyond the IMU); first-time fusions returned."""
        return [f for fresh in self._advance_steps() for f in fresh]

    def _advance_steps(self) -> Iterator[list[Measurement]]:
        """_advance, yielding the first-time fusions so far after each one whose posterior is
        final (one that re-initialises the filter is yielded once re-fused as the initialiser)."""
        horizon = self.imu.last_ns
        fresh: list[Measurement] = []
        while self.n_done < len(self.meas) and horizon is not None:
            i = self.n_done
            m = self.meas[i]
            first = not m.seen
            try:
                self._fuse(i, m)
            except np.linalg.LinAlgError:
                self.counts["numerical_reset"] += 1
                self.reset(from_ns=m.t_ns + 1)
                continue
            m.seen = True
            self.n_done += 1
            if m.t_ns <= horizon:
                self.n_held = self.n_done
            if first:
                fresh.append(m)
                if self._count_first(m):
                    self.reset(from_ns=m.t_ns)  # m is fused again below, as the initialiser
                else:
                    yield fresh
                    fresh = []
        if fresh:
            yield fresh

    def _count_first(self, m: Measurement) -> bool:
        """Count a first-time outcome; True when consecutive VO rejections call for re-init."""
        if m.kind != "vo" or m.x_post is None:
            return False
        if m.fused:
            self.consecutive_vo_rejects = 0
            return False
        self.counts["gate_reject_vo"] += 1
        self.consecutive_vo_rejects += 1
        if self.consecutive_vo_rejects >= self.cfg.vo.reinit_after_rejects:
            return True
        return False

    def _fuse(self, i: int, m: Measurement) -> None:
        prior = self._state_before(i)
        if prior is None:
            self._initialise(m)
            return
        self._predict(prior, m.t_ns)
        m.initialiser = False
        m.fused = self.ukf.update_batch(m.z, m.r, m.obs.batch, m.gate)
        m.nis_pos = self.ukf.nis(slice(0, 3) if m.kind == "vo" else None)
        if not m.seen and m.kind == "range":
            self.counts["fused_range" if m.fused else "gate_reject_range"] += 1
        x, p = self.ukf.x, self.ukf.P
        if not math.isfinite(float(x.sum() + p.sum())):
            raise np.linalg.LinAlgError("non-finite state")
        m.x_post, m.p_post = x.copy(), p.copy()

    def _initialise(self, m: Measurement) -> None:
        """First usable VO estimate: x = [p_vo, v_vo or 0, 0], P from its noise."""
        m.fused = False
        m.nis_pos = 0.0
        m.initialiser = m.kind == "vo"
        if m.kind != "vo":
            m.x_post = m.p_post = None
            return
        nz = m.obs.idx.size
        x = np.zeros(DIM_X)
        x[:nz] = m.z
        p = np.zeros((DIM_X, DIM_X))
        p[:nz, :nz] = m.r
        noise = self.cfg.noise
        if nz == 3:
            p[3:6, 3:6] = np.eye(3) * noise.init_vel_sigma_mps**2
        p[6:9, 6:9] = np.eye(3) * noise.init_bias_sigma_mps2**2
        m.x_post, m.p_post = x, p
        m.fused = True
        if not m.seen:
            self.counts["initialised"] += 1

    def _prune(self, before_ns: int) -> None:
        """Drop fused measurements older than before_ns, keeping the state after them as base."""
        k = 0
        while k < self.n_done and self.meas[k].t_ns < before_ns:
            k += 1
        if k:
            self.base = self._state_before(k)
            del self.meas[:k]
            self.n_done -= k
            self.n_held = max(self.n_held - k, 0)
        t_keep = before_ns if self.base is None else min(before_ns, self.base[0])
        self.imu.prune_before(t_keep)
