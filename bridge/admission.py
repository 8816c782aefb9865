"""Which MPC setpoints the bridge admits to the LET (core, time passed in).

1. Window: apply_at_ns in [now - late_budget_s, now + max_contract_delta_s + margin_s].
   apply_at = t_s,k + delta_k + L (DESIGN.md §1) with t_s,k <= now and delta_k + L below
   the frame period, so a later instant is not a contract the stack can have
   made (a wrong clock, a corrupt message); an instant older than the late budget is
   history, and applying it now would act on a stale state.
2. Order: frame_seq strictly increasing (one setpoint per frame; a repeat or an older
   frame is a duplicate or a reordered message). Reset rule: the next setpoint is taken
   whatever its frame_seq after ``reset()``: the producer's liveliness token came (back),
   or the failsafe was reset.
3. Rate (of setpoints that passed 1 and 2): a token bucket of ``burst`` setpoints refilled
   at ``max_rate_hz`` (the MPC sends one per frame, 20 Hz; the default admits twice that): a flood is cut to that rate
   before it can reach the LET, whoever publishes it. It bounds what a rogue on an
   unauthenticated bus can do per second; only the authenticated bus refuses it outright.

Rejections are counted per reason (``too_late``, ``too_early``, ``too_fast``,
``out_of_sequence``).
"""
from __future__ import annotations

from bridge.config import AdmissionConfig


class SetpointAdmission:
    """``admit(apply_at_ns, frame_seq, now_ns)`` -> "" (admitted) or the reason it is not."""

    def __init__(self, cfg: AdmissionConfig) -> None:
        self.late_ns = int(cfg.late_budget_s * 1e9)
        self.ahead_ns = int((cfg.max_contract_delta_s + cfg.margin_s) * 1e9)
        self.period_ns = int(round(1e9 / cfg.max_rate_hz))
        self.burst_ns = self.period_ns * cfg.burst
        self._credit_ns: int | None = None     # token bucket, in ns of refill time
        self._credit_at_ns = 0
        self.last_seq: int | None = None
        self.too_late = self.too_early = self.too_fast = self.out_of_sequence = 0

    @property
    def dropped(self) -> int:
        return self.too_late + self.too_early + self.too_fast + self.out_of_sequence

    def _take_token(self, now_ns: int) -> bool:
        """Token bucket: credit grows 1 ns per ns up to burst * period; a setpoint costs one period."""
        credit = self.burst_ns if self._credit_ns is None else self._credit_ns
        credit = min(self.burst_ns, credit + max(0, now_ns - self._credit_at_ns))
        self._credit_at_ns = now_ns
        if credit < self.period_ns:
            self._credit_ns = credit
            return False
        self._credit_ns = credit - self.period_ns
        return True

    def admit(self, apply_at_ns: int, frame_seq: int, now_ns: int) -> str:
        if apply_at_ns < now_ns - self.late_ns:
            self.too_late += 1
            return f"apply_at {(now_ns - apply_at_ns) / 1e6:.1f} ms in the past (late budget " \
                   f"{self.late_ns / 1e6:.1f} ms)"
        if apply_at_ns > now_ns + self.ahead_ns:
            self.too_early += 1
            return f"apply_at {(apply_at_ns - now_ns) / 1e6:.1f} ms ahead (at most {self.ahead_ns / 1e6:.1f} ms)"
        if self.last_seq is not None and frame_seq <= self.last_seq:
            self.out_of_sequence += 1
            return f"frame_seq {frame_seq} after {self.last_seq}"
        if not self._take_token(now_ns):
            self.too_fast += 1
            return f"more than {1e9 / self.period_ns:.0f} setpoints/s (burst {self.burst_ns // self.period_ns})"
        self.last_seq = frame_seq
        return ""

    def reset(self) -> None:
        """Forget the last frame_seq (producer restarted, failsafe reset)."""
        self.last_seq = None
