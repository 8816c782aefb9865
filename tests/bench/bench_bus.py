"""Bus benchmarks (issue 2): StateEstimate round trip between two processes, peer to
peer and through `contractflight router`, against raw Zenoh bytes on the same path;
640x480 mono8 frame throughput and one-way latency; msgspec vs stdlib json encode +
decode for every message type."""
from __future__ import annotations

import base64
import json
import os
import subprocess
import sys
import threading
import time
import timeit
from typing import Any

import msgspec
import numpy as np
import zenoh

from schemas.codec import codec_for
from schemas.messages import CameraFrame, StateEstimate
from schemas.stack import ZenohConfig
from services.runtime.bus import Bus
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.selfcheck import VEHICLE, Figures, free_port, measure_roundtrip, run_selfcheck
from services.runtime.session import open_session
from tests.schemas.samples import sample_messages

N_PING = 5000
#: interleaved rounds of (reference 2, typed) round trips, N_ROUND pings each
ROUNDS, N_ROUND = 5, 1000
#: round trips of the pinned (one CPU) part, and how long it may take [s]
N_PIN, PIN_TIMEOUT_S = 1000, 300.0


#: the typed bus's StateEstimate publisher options (services/runtime/bus.py, QoS.STATE)
STATE_QOS: dict[str, Any] = dict(reliability=zenoh.Reliability.RELIABLE, express=True,
                 priority=zenoh.Priority.INTERACTIVE_HIGH,
                 congestion_control=zenoh.CongestionControl.DROP)


#: Zenoh's low-latency unicast transport (no batching, no priorities: QoS must be off)
LOW_LATENCY = {"transport/unicast/lowlatency": "true", "transport/unicast/qos/enabled": "false"}


def raw_zenoh_roundtrip(n: int, same_harness: bool = False, low_latency: bool = False) -> np.ndarray:
    """Reference: the same two-process echo with raw bytes, no codec, no bus layer [us].

    same_harness: receive as the typed round trip does (selfcheck.measure_roundtrip: a
    callback on Zenoh's thread stamps the arrival and sets a threading.Event the main
    thread waits on) and publish with the typed bus's StateEstimate QoS on both sides;
    otherwise a FifoChannel pulled by the main thread and Zenoh's default QoS (express).
    low_latency: both sessions on Zenoh's low-latency transport (LOW_LATENCY)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
    for key, value in (LOW_LATENCY.items() if low_latency else ()):
        conf.insert_json5(key, value)
    mode = "--rawpong-qos" if same_harness else "--rawpong"
    with zenoh.open(conf) as s:
        child = subprocess.Popen([sys.executable, "-m", "tests.bench.bench_bus", mode, ep]
                                 + (["--low-latency"] if low_latency else []))
        try:
            got, arrival = threading.Event(), [0]

            def on_pong(_sample: zenoh.Sample) -> None:
                arrival[0] = time.perf_counter_ns()
                got.set()
            # same harness: a callback sets `got`; else a FIFO channel pulled here
            _pong_sub = s.declare_subscriber("bench/pong", on_pong) if same_harness else None  # held
            fifo = None if same_harness else s.declare_subscriber("bench/pong", zenoh.handlers.FifoChannel(16))
            pub = s.declare_publisher("bench/ping", **(STATE_QOS if same_harness else
                                                       {"express": True}))
            payload = codec_for(type(sample_messages()[6])).encode(sample_messages()[6])
            time.sleep(1.5)
            out = []
            for i in range(n + 200):
                got.clear()
                t0 = time.perf_counter_ns()
                pub.put(payload)
                if same_harness:
                    got.wait(1.0)
                    t1 = arrival[0]
                else:
                    assert fifo is not None
                    fifo.recv()
                    t1 = time.perf_counter_ns()
                if i >= 200:
                    out.append((t1 - t0) / 1e3)
        finally:
            child.terminate()
            child.wait(10)
    return np.array(out)


def _rawpong(ep: str, qos: bool = False, low_latency: bool = False) -> None:
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([ep]))
    for key, value in (LOW_LATENCY.items() if low_latency else ()):
        conf.insert_json5(key, value)
    import signal
    import threading

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with zenoh.open(conf) as s:
        pub = s.declare_publisher("bench/pong", **(STATE_QOS if qos else {"express": True}))
        s.declare_subscriber("bench/ping", lambda smp: pub.put(smp.payload))
        stop.wait(120)


def typed_roundtrip(n: int) -> np.ndarray:
    """The typed round trip of `contractflight selfcheck` (peer): a Bus here, the pong a
    `selfcheck --role pong` Node process echoing from its subscriber [us]."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    with open_session(ZenohConfig(listen=[ep])) as session:
        bus = Bus(session, VEHICLE)
        watcher = LivelinessWatcher(session, VEHICLE)
        pong = subprocess.Popen([sys.executable, "-m", "services.runtime.cli", "selfcheck", "--role",
                                 "pong", "--connect", ep], env=dict(os.environ, CF_LOG="WARNING"),
                                stdout=subprocess.DEVNULL)
        try:
            if not watcher.wait_for("selfcheck-pong", True, 15):
                raise RuntimeError("the pong process did not come up within 15 s")
            time.sleep(1.5)   # as raw_zenoh_roundtrip waits for its pong
            rtts, _lost = measure_roundtrip(bus, n)
        finally:
            pong.terminate()
            pong.wait(10)
            watcher.close()
    return np.array(rtts)


def interleaved(rounds: int, n: int) -> list[tuple[float, float]]:
    """(reference 2 p50, typed p50) [us] of each round, measured back to back so that the
    machine's load drifts between rounds, not between the two sides of a ratio."""
    return [(pct(raw_zenoh_roundtrip(n, same_harness=True), 50), pct(typed_roundtrip(n), 50))
            for _ in range(rounds)]


def hop_costs(n: int = 20000, repeat: int = 7) -> dict[str, float]:
    """One hop in one process, one session (Zenoh calls a local subscriber inside put), best
    of `repeat` x n [us]: raw bytes put -> callback, typed put -> sink, and the codec alone."""
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    msg = sample_messages()[6]
    codec = codec_for(type(msg))
    payload = codec.encode(msg)
    with zenoh.open(conf) as s:
        raw_sub = s.declare_subscriber("hop/raw", lambda _smp: None)
        raw_pub = s.declare_publisher("hop/raw", **STATE_QOS)
        bus = Bus(s, "hop")
        bus.subscribe(StateEstimate, lambda _m: None)
        typed_pub = bus.publisher(StateEstimate)
        time.sleep(0.2)
        out = {"raw put -> callback": min(timeit.repeat(lambda: raw_pub.put(payload), number=n, repeat=repeat)),
               "typed put -> sink": min(timeit.repeat(lambda: typed_pub.put(msg), number=n, repeat=repeat)),
               "encode": min(timeit.repeat(lambda: codec.encode(msg), number=n, repeat=repeat)),
               "decode": min(timeit.repeat(lambda: codec.decode(payload), number=n, repeat=repeat))}
        bus.close()
        raw_sub.undeclare()
    return {k: v / n * 1e6 for k, v in out.items()}


def _json_pair(msg):
    """stdlib json encode + decode of the same content (bytes as base64) [reference]."""
    def plain(o):
        if isinstance(o, msgspec.Struct):
            return {f: plain(getattr(o, f)) for f in o.__struct_fields__}
        if isinstance(o, (bytes, bytearray)):
            return base64.b64encode(o).decode()
        if isinstance(o, (list, tuple)):
            return [plain(v) for v in o]
        return o

    def run():
        return json.loads(json.dumps(plain(msg)))

    return run


def _msgspec_pair(msg):
    """The bus's codec: encode + decode of one message."""
    codec = codec_for(type(msg))

    def run():
        return codec.decode(codec.encode(msg))

    return run


def codec_table() -> list[str]:
    rows = ["| message | msgspec enc+dec (us) | json enc+dec (us) | speed-up | target |",
            "|---|---:|---:|---:|---|"]
    msgs = sample_messages() + [CameraFrame(width=640, height=480, step=640, data=bytes(640 * 480))]
    for msg in msgs:
        ours, ref = _msgspec_pair(msg), _json_pair(msg)
        n = 200 if isinstance(msg, CameraFrame) and msg.width == 640 else 5000
        t_ours = min(timeit.repeat(ours, number=n, repeat=5)) / n * 1e6
        t_ref = min(timeit.repeat(ref, number=n, repeat=5)) / n * 1e6
        name = type(msg).__name__ + (" 640x480" if isinstance(msg, CameraFrame) and msg.width == 640 else "")
        ratio = t_ref / t_ours
        verdict = "ok" if ratio >= 5 else "MISSED"
        rows.append(f"| {name} | {t_ours:.2f} | {t_ref:.2f} | {ratio:.1f}x | >= 5x {verdict} |")
    return rows


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q))


def pinned_figures(cpu: int = 0) -> tuple[np.ndarray, Figures] | None:
    """The raw and typed round trips measured by a fresh process pinned to one CPU before it
    starts (so Zenoh's own threads, and the children it spawns, are pinned too); None when
    it takes longer than PIN_TIMEOUT_S (a loaded machine: every wake-up waits for CPU 0)."""
    try:
        r = subprocess.run([sys.executable, "-m", "tests.bench.bench_bus", "--pinned-part"], capture_output=True,
                           preexec_fn=lambda: os.sched_setaffinity(0, {cpu}), timeout=PIN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return None
    if r.returncode != 0:
        raise RuntimeError(r.stderr.decode()[-2000:])
    data = msgspec.json.decode(r.stdout.splitlines()[-1])
    return np.array(data["raw"]), msgspec.convert(data["typed"], Figures)


def _pinned_part() -> None:
    raw = raw_zenoh_roundtrip(N_PIN)
    typed = run_selfcheck("peer", N_PIN, 300, 150.0)
    print(msgspec.json.encode({"raw": raw.tolist(), "typed": typed}).decode())


def main() -> None:
    raw = raw_zenoh_roundtrip(N_PING)
    raw_fair = raw_zenoh_roundtrip(N_PING, same_harness=True)
    raw_ll = raw_zenoh_roundtrip(N_PING, low_latency=True)
    peer = run_selfcheck("peer", N_PING, 1000, 150.0)
    router = run_selfcheck("router", N_PING, 1000, 150.0)
    flood = run_selfcheck("peer", 200, 1000, 1000.0)
    pinned = pinned_figures()
    out = ["## Bus (issue 2)", "",
           f"StateEstimate round trip between two processes ({N_PING} sequential pings after warm-up; "
           "the echo is published from the subscriber callback). Reference: raw Zenoh bytes on the "
           "same two-process path (no codec, no typed bus).", "",
           "| path | p50 (us) | p90 (us) | p99 (us) | lost | p50 vs raw zenoh | target |",
           "|---|---:|---:|---:|---:|---:|---|",
           f"| raw zenoh bytes, peer (reference) | {pct(raw, 50):.0f} | {pct(raw, 90):.0f} | "
           f"{pct(raw, 99):.0f} | 0 | 1.00 | |"]
    out.append(f"| raw zenoh bytes, peer, the typed round trip's harness and QoS (reference 2) | "
               f"{pct(raw_fair, 50):.0f} | {pct(raw_fair, 90):.0f} | {pct(raw_fair, 99):.0f} | 0 | "
               f"{pct(raw_fair, 50) / pct(raw, 50):.2f} | |")
    out.append(f"| raw zenoh bytes, peer, low-latency transport (unicast lowlatency, QoS off) | "
               f"{pct(raw_ll, 50):.0f} | {pct(raw_ll, 90):.0f} | {pct(raw_ll, 99):.0f} | 0 | "
               f"{pct(raw_ll, 50) / pct(raw, 50):.2f} | |")
    typed = peer
    out.append(f"| typed bus, peer, vs reference 2 | {typed.rtt_p50_us:.0f} | {typed.rtt_p90_us:.0f} | "
               f"{typed.rtt_p99_us:.0f} | {typed.rtt_lost} | {typed.rtt_p50_us / pct(raw_fair, 50):.2f} (vs 2) | "
               f"<= 1.05x{' ok' if typed.rtt_p50_us <= 1.05 * pct(raw_fair, 50) else ' MISSED'} |")
    rows: list[tuple[str, Figures | None, np.ndarray]] = [("typed bus, peer", peer, raw),
                                                          ("typed bus, router", router, raw)]
    if pinned is not None:
        rows += [("raw zenoh bytes, peer, both processes on CPU 0 (reference)", None, pinned[0]),
                 ("typed bus, peer, both processes on CPU 0", pinned[1], pinned[0])]
    else:
        out.append(f"| both processes on CPU 0 ({N_PIN} round trips each) | timed out after "
                   f"{PIN_TIMEOUT_S:.0f} s (load) | | | | | |")
    for label, f, ref in rows:
        if f is None:
            out.append(f"| {label} | {pct(ref, 50):.0f} | {pct(ref, 90):.0f} | {pct(ref, 99):.0f} | 0 | 1.00 | |")
            continue
        met = " ok" if f.rtt_p50_us <= 150 and f.rtt_p99_us <= 400 else " MISSED"
        target = f"p50 <= 150, p99 <= 400{met}" if "router" not in label else ""
        out.append(f"| {label} | {f.rtt_p50_us:.0f} | {f.rtt_p90_us:.0f} | {f.rtt_p99_us:.0f} | "
                   f"{f.rtt_lost} | {f.rtt_p50_us / pct(ref, 50):.2f} | {target} |")
    pairs = interleaved(ROUNDS, N_ROUND)
    ratios = [t / r for r, t in pairs]
    out += ["", f"Typed against reference 2, interleaved: {ROUNDS} rounds of {N_ROUND} round trips "
            "each side, back to back (the load drifts between rounds, not inside a ratio):", "",
            "| round | reference 2 p50 (us) | typed p50 (us) | typed / reference 2 |",
            "|---|---:|---:|---:|"]
    out += [f"| {i} | {r:.0f} | {t:.0f} | {t / r:.2f} |" for i, (r, t) in enumerate(pairs, 1)]
    med = float(np.median(ratios))
    out.append(f"| median of the rounds | | | {med:.2f} (<= 1.05x{' ok' if med <= 1.05 else ' MISSED'}) |")
    hop = hop_costs()
    typed_extra = hop["typed put -> sink"] - hop["raw put -> callback"]
    out += ["", "Where the typed cost is, one hop in one process (a local subscriber; best of 7 x "
            "20000, us): " + ", ".join(f"{k} {v:.2f}" for k, v in hop.items())
            + f". The typed bus adds {typed_extra:.2f} us per hop, {2 * typed_extra:.1f} us per "
            f"round trip: {2 * typed_extra / pct(raw_fair, 50) * 100:.1f} % of "
            f"reference 2's p50 ({pct(raw_fair, 50):.0f} us)."]
    out += ["", "Across CPUs the round trip is dominated by waking a thread on the other, idle core of "
            "this VM (raw Zenoh bytes pay it too, and it shrinks when the machine is busy); with "
            "the two processes on one core (CPU affinity, as `cpus` in a stack file sets for a "
            "service) that cost goes. Pin the latency-critical chain (bridge, mpc, fusion) "
            "together on a companion computer."]
    out += ["", "640x480 mono8 CameraFrames from a child process (best effort; shared memory for "
            "payloads >= 64 KiB when available), one-way latency on the shared monotonic clock:", "",
            "| path | sent | received | rate (frames/s) | one-way p50 (ms) | p99 (ms) | target |",
            "|---|---:|---:|---:|---:|---:|---|"]
    for label, f in (("peer, paced 150 Hz", peer), ("router, paced 150 Hz", router),
                     ("peer, paced 1000 Hz (flood)", flood)):
        met = "" if "flood" in label else (" ok" if f.frames_rate_hz >= 100 and f.frame_p99_ms <= 5 else " MISSED")
        out.append(f"| {label} | {f.frames_sent} | {f.frames_received} | {f.frames_rate_hz:.0f} | "
                   f"{f.frame_p50_ms:.2f} | {f.frame_p99_ms:.2f} | "
                   f"{'' if 'flood' in label else '>= 100/s, p99 <= 5 ms'}{met} |")
    out += ["", "msgspec MessagePack vs stdlib json (encode + decode, best of 5):", ""]
    out += codec_table()
    print("\n".join(out))


if __name__ == "__main__":
    if len(sys.argv) in (3, 4) and sys.argv[1] in ("--rawpong", "--rawpong-qos"):
        _rawpong(sys.argv[2], qos=sys.argv[1] == "--rawpong-qos",
                 low_latency=sys.argv[3:] == ["--low-latency"])
    elif sys.argv[1:] == ["--pinned-part"]:
        _pinned_part()
    else:
        main()
