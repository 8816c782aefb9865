"""`contractflight selfcheck`: the bus between two real processes, measured.

1. round trip: this process publishes StateEstimates, a child process (``--role pong``)
   echoes each on ``state/current`` from its subscriber; we time publish -> echo.
2. frames: a child (``--role frames``) publishes 640x480 mono8 CameraFrames stamped
   with the shared monotonic clock; we count what arrives and its one-way latency.

``--via router`` runs a ``contractflight router`` child and connects both ends to it;
``--via peer`` (default) connects the child directly to this process.
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import msgspec
import numpy as np

from schemas.messages import CameraFrame, StateEstimate
from schemas.stack import ZenohConfig
from schemas.topics import topic_for
from services.runtime.bus import Bus
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.node import Node, run_node
from services.runtime.session import open_session

VEHICLE = "selfcheck"


class Figures(msgspec.Struct):
    """Results of one self-check. Latencies in microseconds, rates in messages/s."""

    via: str
    rtt_n: int
    rtt_p50_us: float
    rtt_p90_us: float
    rtt_p99_us: float
    rtt_lost: int
    frames_sent: int
    frames_received: int
    frames_rate_hz: float
    frame_p50_ms: float
    frame_p99_ms: float


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _child(args: list[str]) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "services.runtime.cli", *args]
    env = dict(os.environ, CF_LOG=os.environ.get("CF_LOG", "WARNING"))
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextmanager
def _topology(via: str):
    """Yields (our ZenohConfig, the child's --connect endpoint); runs a router if asked."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    if via == "router":
        router = _child(["router", "--listen", endpoint])
        try:
            yield ZenohConfig(connect=[endpoint]), endpoint
        finally:
            _stop(router)
    else:
        yield ZenohConfig(listen=[endpoint]), endpoint


def measure_roundtrip(bus: Bus, n: int, timeout_s: float = 1.0) -> tuple[list[float], int]:
    """n sequential pings; returns (round-trip times in us, lost count)."""
    got = threading.Event()
    arrival = [0]

    def on_echo(_msg) -> None:
        arrival[0] = time.perf_counter_ns()
        got.set()

    sub = bus.subscribe("state/current", on_echo)
    pub = bus.publisher(StateEstimate)
    msg = StateEstimate(position_ned_m=(1.0, 2.0, -1.0), velocity_ned_mps=(0.1, 0.0, 0.0),
                        covariance=[0.01] * 36)
    rtts, lost = [], 0
    for i in range(n + 50):  # the first 50 warm the path and are not counted
        got.clear()
        t0 = time.perf_counter_ns()
        pub.put(msg)
        if not got.wait(timeout_s):
            lost += i >= 50
            continue
        if i >= 50:
            rtts.append((arrival[0] - t0) / 1e3)
    sub.undeclare()
    pub.undeclare()
    return rtts, lost


def measure_frames(bus: Bus, spawn_source, n: int, rate_hz: float) -> tuple[int, list[float], float]:
    """Frames from a child source; returns (received, one-way latencies in ms, rate Hz)."""
    lat, times = [], []

    def on_frame(f: CameraFrame) -> None:
        now = time.monotonic_ns()
        lat.append((now - f.stamp_ns) / 1e6)
        times.append(now)

    sub = bus.subscribe(topic_for("camera/frame"), on_frame)
    proc = spawn_source()
    try:
        proc.wait(30 + n / max(rate_hz, 1.0))
    except subprocess.TimeoutExpired:
        _stop(proc)
    time.sleep(0.3)
    sub.undeclare()
    span = (times[-1] - times[0]) / 1e9 if len(times) > 1 else 0.0
    rate = (len(times) - 1) / span if span > 0 else 0.0
    return len(lat), lat, rate


def run_selfcheck(via: str = "peer", n_ping: int = 1000, n_frames: int = 300,
                  frame_rate_hz: float = 150.0) -> Figures:
    with _topology(via) as (ours, child_endpoint), open_session(ours) as session:
        bus = Bus(session, VEHICLE)
        watcher = LivelinessWatcher(session, VEHICLE)
        pong = _child(["selfcheck", "--role", "pong", "--connect", child_endpoint])
        try:
            if not watcher.wait_for("selfcheck-pong", True, 15):
                raise RuntimeError("the pong process did not come up within 15 s")
            time.sleep(0.3)
            rtts, lost = measure_roundtrip(bus, n_ping)
        finally:
            _stop(pong)
        recv, lat, rate = measure_frames(
            bus, lambda: _child(["selfcheck", "--role", "frames", "--connect", child_endpoint,
                                 "--n", str(n_frames), "--rate", str(frame_rate_hz)]),
            n_frames, frame_rate_hz)
        watcher.close()
    r = np.array(rtts) if rtts else np.array([np.nan])
    lt = np.array(lat) if lat else np.array([np.nan])
    return Figures(via=via, rtt_n=len(rtts), rtt_p50_us=float(np.percentile(r, 50)),
                   rtt_p90_us=float(np.percentile(r, 90)), rtt_p99_us=float(np.percentile(r, 99)),
                   rtt_lost=lost, frames_sent=n_frames, frames_received=recv,
                   frames_rate_hz=rate, frame_p50_ms=float(np.percentile(lt, 50)),
                   frame_p99_ms=float(np.percentile(lt, 99)))


# ---- the child roles ---------------------------------------------------------------------
class PongNode(Node):
    """Self-check echo: republishes every StateEstimate on state/current."""

    service = "selfcheck-pong"

    def setup(self) -> None:
        echo = self.publisher("state/current")
        # echo straight from the subscriber (put never blocks): the round trip measures
        # the bus, not the worker hand-off
        self.bus.subscribe(StateEstimate, echo.put)


def _role_pong(argv: list[str]) -> int:
    """The pong as a normal node: accepts every node option (--stack, --connect, ...)."""
    return run_node(PongNode, ["--vehicle", VEHICLE, *argv], prog="contractflight selfcheck --role pong")


def _role_frames(connect: str, n: int, rate_hz: float) -> int:
    with open_session(ZenohConfig(connect=[connect])) as session:
        bus = Bus(session, VEHICLE)
        pub = bus.publisher(topic_for("camera/frame"))
        time.sleep(1.0)  # let the subscriber's interest reach us
        img = np.random.default_rng(0).integers(0, 255, (480, 640), dtype=np.uint8).tobytes()
        period = 1.0 / rate_hz
        t_next = time.monotonic()
        for _ in range(n):
            pub.put(CameraFrame(stamp_ns=time.monotonic_ns(), width=640, height=480, step=640,
                                data=img))
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
        time.sleep(0.5)
        bus.close()
    return 0


def format_figures(f: Figures) -> str:
    return (f"bus self-check via {f.via}: StateEstimate round trip between two processes "
            f"p50 {f.rtt_p50_us:.0f} us, p90 {f.rtt_p90_us:.0f} us, p99 {f.rtt_p99_us:.0f} us "
            f"({f.rtt_n} pings, {f.rtt_lost} lost); 640x480 mono8 frames: {f.frames_received}/"
            f"{f.frames_sent} received at {f.frames_rate_hz:.0f} frames/s, one-way p50 "
            f"{f.frame_p50_ms:.2f} ms, p99 {f.frame_p99_ms:.2f} ms")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight selfcheck", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--via", choices=["peer", "router"], default="peer", help="topology")
    p.add_argument("--pings", type=int, default=1000, help="round trips to time")
    p.add_argument("--frames", type=int, default=300, help="frames to send")
    p.add_argument("--frame-rate", type=float, default=150.0, help="frame send rate [Hz]")
    p.add_argument("--role", choices=["check", "frames"], default="check",
                   help=argparse.SUPPRESS)
    p.add_argument("--connect", help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, default=300, help=argparse.SUPPRESS)
    p.add_argument("--rate", type=float, default=150.0, help=argparse.SUPPRESS)
    for i in range(len(argv) - 1):
        if argv[i:i + 2] == ["--role", "pong"]:
            return _role_pong(argv[:i] + argv[i + 2:])
    args = p.parse_args(argv)
    if args.role == "frames":
        return _role_frames(args.connect, args.n, args.rate)
    f = run_selfcheck(args.via, args.pings, args.frames, args.frame_rate)
    print(format_figures(f))
    ok = f.rtt_n > 0 and f.frames_received > 0
    return 0 if ok else 1
