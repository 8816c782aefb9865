"""Benchmark: how late a worker's timed wait wakes (services/runtime/thread_driver.py), with
Linux's default timer slack (50 us) and with the worker's WORKER_TIMER_SLACK_NS. Each
sample: a Condition.wait until an instant WAIT_S ahead, then (woke - instant); the two
settings interleaved in ROUNDS rounds on fresh threads.

Run: .venv/bin/python -m tests.bench.bench_timer_slack
"""
from __future__ import annotations

import threading
import time

import numpy as np

from services.runtime.thread_driver import WORKER_TIMER_SLACK_NS, set_timer_slack
from tests.bench.machine import describe

WAIT_S = 0.003
N = 200
ROUNDS = 5
DEFAULT_SLACK_NS = 50_000


def lateness_us(slack_ns: int) -> list[float]:
    """N timed waits on a new thread with this timer slack: how late each woke [us]."""
    out: list[float] = []

    def run() -> None:
        set_timer_slack(slack_ns)
        cond = threading.Condition()
        for _ in range(N):
            due = time.monotonic_ns() + int(WAIT_S * 1e9)
            with cond:
                cond.wait((due - time.monotonic_ns()) / 1e9)
            out.append((time.monotonic_ns() - due) / 1e3)

    t = threading.Thread(target=run)
    t.start()
    t.join()
    return out


def main() -> None:
    head = describe()
    runs: dict[int, list[float]] = {DEFAULT_SLACK_NS: [], WORKER_TIMER_SLACK_NS: []}
    for _ in range(ROUNDS):
        for slack in runs:
            runs[slack] += lateness_us(slack)
    print(f"## Timer slack (issue 14)\n\nMachine: {head}\n")
    print(f"A timed wait of {WAIT_S * 1e3:.0f} ms (Condition.wait to an instant), {ROUNDS} interleaved "
          f"rounds of {N} per setting: how late it woke.\n")
    print("| timer slack (us) | p50 (us) | p90 (us) | p99 (us) |\n|---:|---:|---:|---:|")
    for slack, late in runs.items():
        p50, p90, p99 = np.percentile(late, [50, 90, 99])
        print(f"| {slack / 1e3:g} | {p50:.0f} | {p90:.0f} | {p99:.0f} |")


if __name__ == "__main__":
    main()
