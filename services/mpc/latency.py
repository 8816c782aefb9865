"""The sensing-to-actuation delay of a mode (DESIGN.md §1): the estimator's delta_i (the
contract, as profiled) plus the downstream latency budget L (fusion, MPC, bus and the
bridge's LET scheduler; MpcConfig.downstream_latency_s, measured by tests/bench/bench_e2e.py).

    tau_i = delta_i + L;   apply_at_ns = t_s,k + tau_k

tau_i is the delay of the MPC's prediction model (eq. 2 discretised at tau_i) and the LET
instant of every setpoint, so the timing the controller plans for is the timing the plant
sees, in lockstep and in real time alike.
"""
from __future__ import annotations


def actuation_delay_s(delta_s: float, downstream_latency_s: float) -> float:
    """tau = delta + L [s]."""
    return delta_s + downstream_latency_s


def apply_at_ns(stamp_ns: int, delta_s: float, downstream_latency_s: float) -> int:
    """LET instant t_s + delta + L [ns] of the setpoint of a frame stamped stamp_ns."""
    return stamp_ns + int(round(actuation_delay_s(delta_s, downstream_latency_s) * 1e9))
