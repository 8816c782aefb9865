"""In-process bus benchmark: the cost of one message on the lockstep transport, as a ratio
to a plain Python function call measured side by side in the same run.

Run: ``.venv/bin/python -m tests.bench.bench_local_bus``. Rows (per message):
- reference: ``sink(msg)``, a plain call of a one-line Python function;
- LocalBus put -> sink: ``Publisher.put`` to one subscriber whose sink is that function;
- put -> node callback: the whole lockstep path of a subscribed Node callback: put, the
  executor's input queue, the executor's FIFO drain, the callback;
- put -> 3 node callbacks: one message to three subscribed nodes.
Each row: the best of ROUNDS interleaved rounds of N messages (the least disturbed).
"""
from __future__ import annotations

import gc
import time
from collections.abc import Callable

from schemas.messages import ImuSample
from schemas.stack import StackConfig
from services.runtime.lockstep import LockstepStack
from services.runtime.node import Node

ROUNDS, N = 15, 20_000


def _imu() -> ImuSample:
    return ImuSample(accel_mps2=(0.0, 0.0, -9.81), gyro_radps=(0.0, 0.0, 0.0))


class Sink(Node):
    service = "sink"

    def setup(self) -> None:
        self.n = 0
        self.subscribe(ImuSample, self.on_imu, maxlen=N)

    def on_imu(self, msg: ImuSample) -> None:
        self.n += 1


def _stack(n_nodes: int) -> LockstepStack:
    stack = LockstepStack(StackConfig(vehicle="bench"))
    for i in range(n_nodes):
        stack.add(f"sink{i}", type(f"Sink{i}", (Sink,), {"service": f"sink{i}"})(stack.stack, None, clock=stack.clock))
    stack.start()
    return stack


def _round_plain(msgs: list) -> float:
    count = [0]

    def sink(msg) -> None:
        count[0] += 1

    t0 = time.perf_counter()
    for m in msgs:
        sink(m)
    return (time.perf_counter() - t0) / len(msgs)


def _round_put_sink(msgs: list) -> float:
    stack = LockstepStack(StackConfig(vehicle="bench"))
    count = [0]

    def sink(msg) -> None:
        count[0] += 1

    stack.bus.subscribe(ImuSample, sink)
    pub = stack.bus.publisher(ImuSample)
    t0 = time.perf_counter()
    for m in msgs:
        pub.put(m)
    dt = time.perf_counter() - t0
    assert count[0] == len(msgs)
    return dt / len(msgs)


def _round_nodes(n_nodes: int) -> Callable[[list], float]:
    def run(msgs: list) -> float:
        stack = _stack(n_nodes)
        pub = stack.bus.publisher(ImuSample)
        t0 = time.perf_counter()
        for m in msgs:
            pub.put(m)
        stack.run_until(0)
        dt = time.perf_counter() - t0
        assert all(isinstance(node, Sink) and node.n == len(msgs) for node in stack.nodes.values())
        stack.close()
        return dt / len(msgs)
    return run


def measure() -> dict[str, float]:
    rows = {"reference: plain function call": _round_plain, "LocalBus put -> sink": _round_put_sink,
            "put -> node callback (executor)": _round_nodes(1), "put -> 3 node callbacks": _round_nodes(3)}
    best = {name: float("inf") for name in rows}
    for _ in range(ROUNDS):
        for name, fn in rows.items():
            msgs = [_imu() for _ in range(N)]
            gc.collect()
            gc.disable()
            try:
                best[name] = min(best[name], fn(msgs))
            finally:
                gc.enable()
    return best


def main() -> None:
    best = measure()
    ref = best["reference: plain function call"]
    print("## In-process bus (lockstep transport)\n")
    print(f"Cost per message, best of {ROUNDS} interleaved rounds of {N:,} ImuSample messages; "
          "ratio to a plain Python call of a one-line function measured in the same run.\n")
    print("| path | ns per message | ratio to a plain call |")
    print("|---|---|---|")
    for name, t in best.items():
        print(f"| {name} | {t * 1e9:.0f} | {t / ref:.1f}x |")


if __name__ == "__main__":
    main()
