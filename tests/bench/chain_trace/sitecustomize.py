"""The chain tracer of tests/bench/bench_chain.py, loaded by every process of the stack that
bench puts this directory on PYTHONPATH for (Python imports ``sitecustomize`` at start-up).
Inert unless CF_CHAIN_TRACE_DIR is set. It wraps, in the runtime of that process, the typed
publisher's put and subscription's sample callback (on the chain's topics) and the worker's
callback call, and every garbage collection, records monotonic ns before and after each,
and writes them at exit to
CF_CHAIN_TRACE_DIR/<command>-<pid>.tsv (a row: what, name, stamp_ns, t0_ns, t1_ns, extra; for a collection: gc, its
generation, its CPU ns, t0_ns, t1_ns, objects collected).
A diagnostic for the bench only: nothing of it is part of the runtime."""
from __future__ import annotations

import atexit
import gc
import os
import sys
import time

CHAIN_TOPICS = ("vo/estimate", "state/estimate", "control/setpoint")


def _extra_ns(msg: object) -> int:
    """The estimate's release delay (deadline) or the setpoint's apply_at, else 0."""
    if hasattr(msg, "deadline_s"):
        return int(round(msg.deadline_s * 1e9))
    return int(getattr(msg, "apply_at_ns", 0))


def _install(rows: list[tuple]) -> None:
    from services.runtime import bus, thread_driver

    clock = time.monotonic_ns
    put, on_sample, call = bus.Publisher.put, bus.Subscription._on_sample, thread_driver.ThreadDriver._call

    def traced_put(self, msg):
        if not self.key.endswith(CHAIN_TOPICS):
            return put(self, msg)
        t0 = clock()
        put(self, msg)
        rows.append(("put", self.key, msg.stamp_ns, t0, clock(), _extra_ns(msg)))

    def traced_sample(self, sample):
        if not self.key.endswith(CHAIN_TOPICS):
            return on_sample(self, sample)
        t0 = clock()
        on_sample(self, sample)
        rows.append(("rx", self.key, 0, t0, clock(), 0))

    def traced_call(self, fn, arg):
        t0 = clock()
        call(self, fn, arg)
        rows.append(("call", getattr(fn, "__name__", "?"), getattr(arg, "stamp_ns", 0), t0, clock(), 0))

    def on_gc(phase: str, info: dict) -> None:   # a collection: its generation and how long
        if phase == "start":
            gc_start[:] = [clock(), time.thread_time_ns()]
        else:   # the stamp column holds the collection's CPU time
            cpu = time.thread_time_ns() - gc_start[1]
            rows.append(("gc", f"gen{info['generation']}", cpu, gc_start[0], clock(), info["collected"]))

    gc_start = [0, 0]
    gc.callbacks.append(on_gc)
    bus.Publisher.put = traced_put  # type: ignore[method-assign]
    bus.Subscription._on_sample = traced_sample  # type: ignore[method-assign]
    thread_driver.ThreadDriver._call = traced_call  # type: ignore[method-assign]


def _dump(rows: list[tuple], directory: str) -> None:
    command = sys.argv[1] if len(sys.argv) > 1 else "python"
    with open(os.path.join(directory, f"{command}-{os.getpid()}.tsv"), "w") as f:
        f.writelines("\t".join(map(str, r)) + "\n" for r in rows)


if os.environ.get("CF_CHAIN_TRACE_DIR"):
    _rows: list[tuple] = []
    try:
        _install(_rows)
        atexit.register(_dump, _rows, os.environ["CF_CHAIN_TRACE_DIR"])
    except ImportError:   # not a process of this project
        pass
