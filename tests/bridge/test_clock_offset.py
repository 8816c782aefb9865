"""The clock-offset estimator against a drifting autopilot clock, in simulated time (issue
17: PX4 SITL's clock ran at 0.982x wall time; stamps must stay within 5 ms, p99, over a
2-minute flight). The autopilot stamps its samples on its own clock; they reach the stack
after a random latency (a floor, an exponential tail, and bursts of delay as a loaded
machine gives); the error of a stamp is the mapped stamp minus the true sample instant."""
from __future__ import annotations

import random

import pytest

from bridge.clock_offset import ClockOffset

MS = 1_000_000
S = 1_000_000_000


def _latency_ns(rng: random.Random) -> int:
    """0.2 ms floor + exponential tail (mean 1.5 ms) + 3 % bursts of 5-60 ms."""
    lat = 0.2 * MS + rng.expovariate(1 / (1.5 * MS))
    if rng.random() < 0.03:
        lat += rng.uniform(5 * MS, 60 * MS)
    return int(lat)


def _fly(rate: float, seconds: float = 120.0, imu_hz: float = 200.0, timesync_hz: float = 0.0,
         seed: int = 7, boot_at_s: float = 3.0, window_s: float = 10.0) -> tuple[list[int], ClockOffset]:
    """Errors [ns] of every IMU stamp over ``seconds`` of stack time; the autopilot clock
    runs at ``rate`` x the stack's and booted ``boot_at_s`` before the stack's zero."""
    rng = random.Random(seed)
    c = ClockOffset(window_s)
    errors: list[int] = []

    def remote(t_ns: int) -> int:
        return int((t_ns + boot_at_s * S) * rate)

    events: list[tuple[int, int, str, int]] = []          # (arrival, true time, kind, sent)
    for k in range(int(seconds * imu_hz)):
        t = int(k * S / imu_hz)
        events.append((t + _latency_ns(rng), t, "imu", 0))
    if timesync_hz:
        for k in range(int(seconds * timesync_hz)):
            t0 = int(k * S / timesync_hz) + 1
            t_remote = t0 + _latency_ns(rng)               # the request reaches the autopilot
            events.append((t_remote + _latency_ns(rng), t_remote, "timesync", t0))
    for arrival, t, kind, sent in sorted(events):
        if kind == "imu":
            c.one_way(remote(t), arrival)
            errors.append(c.to_stack(remote(t), arrival) - t)
        else:
            c.timesync(remote(t), sent, arrival)
    return errors, c


def _p99_abs(errors: list[int]) -> float:
    e = sorted(abs(x) for x in errors)
    return e[int(0.99 * (len(e) - 1))]


@pytest.mark.parametrize("rate", [0.982, 1.0, 1.015])
def test_one_way_stamps_follow_a_drifting_clock_within_5_ms_p99_over_2_minutes(rate):
    errors, c = _fly(rate)
    assert len(errors) == 24_000
    p99 = _p99_abs(errors)
    assert p99 <= 5 * MS, f"p99 {p99 / MS:.2f} ms"
    assert c.skew == pytest.approx(1 / rate - 1, abs=2e-4)          # offset slope per ns of autopilot time
    assert max(errors) <= 60 * MS                                     # never after arrival (clamped)


def test_timesync_with_skew_within_5_ms_p99():
    errors, c = _fly(0.982, timesync_hz=1.0)
    assert c.source == "timesync"
    assert _p99_abs(errors) <= 5 * MS
    assert c.skew == pytest.approx(1 / 0.982 - 1, abs=5e-4)


def test_a_reboot_clears_the_fit_and_the_new_clock_is_followed():
    c = ClockOffset(10.0)
    for k in range(2000):                                             # 10 s at 200 Hz, rate 0.982
        t = k * 5 * MS
        c.one_way(int((t + 100 * S) * 0.982), t + MS)
    assert c.resets == 0 and c.skew == pytest.approx(1 / 0.982 - 1, abs=1e-4)
    for k in range(2000, 4000):                                       # rebooted: remote from 0, rate 1
        t = k * 5 * MS
        c.one_way(t - 10 * S, t + MS)
    assert c.resets == 1
    assert c.to_stack(10 * S - 10 * S, 30 * S) == pytest.approx(10 * S + MS, abs=MS // 10)


def test_a_lockstep_clock_that_stalls_is_followed_within_5_ms_p99():
    """PX4 SITL in lockstep on a loaded machine: its clock stops for 5-250 ms every 3-8 s
    (the simulator or the firmware got no CPU), then runs on at the stack's rate, so the
    offset steps up each time (issue 17; 9 s behind in 80 s at load 24). A 10 s line alone
    stamped samples up to 470 ms early; the recent floor follows each step."""
    rng = random.Random(11)
    c = ClockOffset(10.0)
    errors, behind, next_stall = [], 0, 3 * S
    for k in range(int(120 * 200)):
        t = k * 5 * MS                                                # true stack instant of sample k
        if t >= next_stall:
            behind += int(rng.uniform(5, 250) * MS)
            next_stall = t + int(rng.uniform(3, 8) * S)
        remote = t - behind                                           # the autopilot clock lost the stalls
        arrival = t + int(0.2 * MS + rng.expovariate(1 / (0.5 * MS)))
        c.one_way(remote, arrival)
        errors.append(c.to_stack(remote, arrival) - t)
    assert behind > 1 * S
    assert _p99_abs(errors) <= 5 * MS, f"p99 {_p99_abs(errors) / MS:.2f} ms"


def test_stamps_increase_with_the_remote_time_when_the_offset_falls():
    """A burst of late arrivals, then a prompt one: the floor falls by the burst, and the
    samples after it would be mapped before those of the burst; they are not (fusion drops
    an IMU sample older than the one before it)."""
    c = ClockOffset(10.0)
    out = []
    for k in range(400):
        remote = k * 5 * MS
        lat = 30 * MS if 200 <= k < 240 else int(0.3 * MS)
        c.one_way(remote, remote + 1 * S + lat)
        out.append(c.to_stack(remote, remote + 1 * S + lat))
    assert all(b > a for a, b in zip(out, out[1:], strict=False))
    assert out[-1] == 399 * 5 * MS + 1 * S + int(0.3 * MS)


def test_a_timesync_answer_with_a_long_round_trip_is_not_used():
    """A stalled autopilot answers late: (t0 + t1) / 2 - tc1 is then off by up to half the
    round trip (PX4 SITL in lockstep: 0.4 s late). Over 10 ms (PX4's own MAX_RTT_SAMPLE) the
    answer is dropped and counted; the offset stays the one-way estimate."""
    c = ClockOffset(10.0)
    for k in range(200):
        c.one_way(k * 5 * MS, k * 5 * MS + 1 * S + int(0.3 * MS))
    c.timesync(remote_ns=1 * S, sent_ns=1 * S + 1 * S - 200 * MS, received_ns=1 * S + 1 * S + 200 * MS)
    assert c.offset_ns() == pytest.approx(1 * S + 0.3 * MS, abs=0.05 * MS)
    assert c.slow_timesync == 1 and c.source == "one_way"
