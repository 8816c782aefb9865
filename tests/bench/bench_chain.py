"""Benchmark: where the downstream latency goes (issue 14). One flight of bench_e2e's stack
(15 s of the hourglass, the machine as it is) with the chain tracer (chain_trace/: every
process of the stack records, on the shared monotonic clock, its typed puts and samples
received on vo/estimate, state/estimate and control/setpoint and each worker callback).
Per frame k, matched by its stamp t_s,k from the estimator's release to the bridge's
on_setpoint: each hop (put began -> the receiver's Zenoh callback began; the put's own time
is in it, and shown alone), each node's queue and wake-up (callback began -> the worker
began serving it) and compute (served -> its own put began). Hops are split by whether the
receiving worker was inside a callback in between (it then holds the GIL the Zenoh thread
needs). Then the garbage collections of the chain's processes in the flown window.

Run: .venv/bin/python -m tests.bench.bench_chain
"""
from __future__ import annotations

import bisect
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from tests.bench.bench_e2e import FLY_S
from tests.bench.machine import describe
from tests.faults.flight import fault_stack

TRACER = Path(__file__).resolve().parent / "chain_trace"
CHAIN = (("vo", "vo/estimate", "fusion", "on_vo"), ("fusion", "state/estimate", "mpc", "on_estimate"),
         ("mpc", "control/setpoint", "bridge", "on_setpoint"))


def fly_traced(trace_dir: Path) -> tuple[float, float, tuple[float, float, float]]:
    """One flight with the tracer in every process; (t_start, t_end) of the flown window [s]."""
    env = {"CF_CHAIN_TRACE_DIR": str(trace_dir),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(TRACER), os.environ.get("PYTHONPATH", "")]))}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        with tempfile.TemporaryDirectory(prefix="cf-chain-") as tmp, fault_stack(Path(tmp)) as fs:
            load = os.getloadavg()
            t_start = fs.fly(hover_s=0.5)
            time.sleep(FLY_S)
            return t_start, time.monotonic(), load
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def read(trace_dir: Path) -> dict[str, list[list[str]]]:
    """The rows of each service (the file named after its command)."""
    return {f.name.split("-")[0]: [line.rstrip("\n").split("\t") for line in f.open()]
            for f in trace_dir.glob("*.tsv")}


def puts(rows: list[list[str]], topic: str) -> dict[int, tuple[int, int, int]]:
    """stamp_ns -> (t0, t1, extra) of this service's puts on topic."""
    return {int(r[2]): (int(r[3]), int(r[4]), int(r[5])) for r in rows if r[0] == "put" and r[1].endswith(topic)}


def calls(rows: list[list[str]]) -> list[tuple[int, int, str, int]]:
    """(t0, t1, callback name, stamp) of every worker callback, by start."""
    return sorted((int(r[3]), int(r[4]), r[1], int(r[2])) for r in rows if r[0] == "call")


def busy_ns(cs: list[tuple[int, int, str, int]], starts: list[int], a: int, b: int) -> int:
    """How long, of [a, b], the worker was inside a callback."""
    j, total = bisect.bisect_right(starts, b) - 1, 0
    while j >= 0 and cs[j][1] > a:
        total += max(0, min(cs[j][1], b) - max(cs[j][0], a))
        j -= 1
    return total


def rx_before(rx: list[int], a: int, b: int) -> int | None:
    """The last sample callback that began in [a, b]."""
    j = bisect.bisect_right(rx, b) - 1
    return rx[j] if j >= 0 and rx[j] >= a else None


class Receiver:
    """One node of the chain as traced: its callbacks, sample callbacks on its input topic,
    the callback that serves it by frame stamp, and its puts on its output topic."""

    def __init__(self, rows: list[list[str]], in_topic: str, cb: str, out_topic: str) -> None:
        self.calls = calls(rows)
        self.starts = [c[0] for c in self.calls]
        self.rx = sorted(int(r[3]) for r in rows if r[0] == "rx" and r[1].endswith(in_topic))
        self.served = {c[3]: c for c in self.calls if c[2] == cb}
        self.puts = puts(rows, out_topic) if out_topic else {}


def hop_rows(name: str, rcv: Receiver, cb: str, st: int, put_ns: int) -> dict[str, int] | None:
    """The hop into one node (from the sender's put at put_ns) and its wake-up for frame st
    (None when not traced)."""
    served = rcv.served.get(st)
    got = rx_before(rcv.rx, put_ns, served[0]) if served else None
    if served is None or got is None:
        return None
    busy = "busy" if busy_ns(rcv.calls, rcv.starts, put_ns, got) > 0 else "idle"
    return {f"hop -> {name}": got - put_ns, f"hop -> {name}, its worker {busy} meanwhile": got - put_ns,
            f"{name}: sample -> {cb} served": served[0] - got}


def frame_rows(nodes: dict[str, Receiver], st: int, v0: int, v1: int, release: int) -> dict[str, int]:
    """Every stage of frame st [ns] (as far as it was traced)."""
    row, prev_put = {"estimator: release instant -> its put began": v0 - release, "vo put": v1 - v0}, v0
    for _, _, name, cb in CHAIN:
        got = hop_rows(name, nodes[name], cb, st, prev_put)
        if got is None:
            break
        row.update(got)
        if name == "bridge":
            row["release -> bridge on_setpoint served"] = nodes[name].served[st][0] - release
            break
        p = nodes[name].puts.get(st)
        if p is None:
            break
        row[f"{name}: {cb} served -> its put began"] = p[0] - nodes[name].served[st][0]
        row[f"{name} put"], prev_put = p[1] - p[0], p[0]
        if name == "mpc":
            row["release -> setpoint put returned"] = p[1] - release
    return row


def stages(tr: dict[str, list[list[str]]], window: tuple[float, float]) -> dict[str, list[float]]:
    """Per frame released in the window: each stage's duration [ms] (see the module doc)."""
    outs = {"fusion": "state/estimate", "mpc": "control/setpoint", "bridge": ""}
    nodes = {name: Receiver(tr[name], topic, cb, outs[name]) for _, topic, name, cb in CHAIN}
    out: dict[str, list[float]] = {}
    for st, (v0, v1, deadline) in sorted(puts(tr["vo"], "vo/estimate").items()):
        if window[0] <= (st + deadline) * 1e-9 <= window[1]:
            for k, v in frame_rows(nodes, st, v0, v1, st + deadline).items():
                out.setdefault(k, []).append(v / 1e6)
    return out


def gc_rows(tr: dict[str, list[list[str]]], window: tuple[float, float]) -> list[str]:
    """Per service of the chain: the collections in the window by generation (count, CPU max)."""
    out = []
    for service in ("vo", "fusion", "mpc", "bridge"):
        cells = []
        for gen in ("gen0", "gen1", "gen2"):
            cpu = [int(r[2]) / 1e6 for r in tr.get(service, [])
                   if r[0] == "gc" and r[1] == gen and window[0] <= int(r[3]) * 1e-9 <= window[1]]
            cells.append(f"{len(cpu)} / {max(cpu):.2f}" if cpu else "0 /")
        out.append(f"| {service} | " + " | ".join(cells) + " |")
    return out


def stage_order(name: str) -> tuple[int, int, str]:
    """The chain's order: the estimator, then each node (hop, wake-up, compute, put), totals last."""
    if name.startswith("release ->"):
        return (9, 0, name)
    for i, (_, _, node, _) in enumerate(CHAIN, 1):
        parts = (f"hop -> {node}, its worker busy", f"hop -> {node}, its worker idle", f"hop -> {node}",
                 f"{node}: sample", f"{node}: ", f"{node} put")
        rank = next((j for j, part in enumerate(parts) if name.startswith(part)), None)
        if rank is not None:
            return (i, (1, 2, 0, 3, 4, 5)[rank], name)
    return (0, 0, name)


def main() -> None:
    head = describe()
    with tempfile.TemporaryDirectory(prefix="cf-chain-trace-") as d:
        t_start, t_end, load = fly_traced(Path(d))
        traces = read(Path(d))
        table, collections = stages(traces, (t_start, t_end)), gc_rows(traces, (t_start, t_end))
    lines = ["## End to end: where the time goes", "", f"Machine: {head}", "",
             f"One traced flight of the End to end stack ({FLY_S:.0f} s of the hourglass; load average "
             f"{'/'.join(f'{v:.2f}' for v in load)} at its start). Per frame, from the estimator's "
             "release instant t_s,k + delta_k: hop = a put began -> the receiver's Zenoh callback "
             "began; sample -> served = the node's inbox and worker wake-up; served -> put = its compute "
             "before publishing. The tracer's own cost is in the figures (a few us per record).", "",
             "| stage | frames | p50 (ms) | p90 (ms) | p99 (ms) | max (ms) |", "|---|---:|---:|---:|---:|---:|"]
    for name in sorted(table, key=stage_order):
        v = table[name]
        p50, p90, p99 = np.percentile(v, [50, 90, 99])
        lines.append(f"| {name} | {len(v)} | {p50:.3f} | {p90:.3f} | {p99:.3f} | {max(v):.3f} |")
    lines += ["", "Garbage collections of the chain's processes in the flown window (count / the longest's "
              "CPU time, ms):", "", "| service | gen 0 | gen 1 | gen 2 |", "|---|---|---|---|", *collections]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
