"""Bridge benchmark: setpoint in (Zenoh, control/setpoint) -> SET_ATTITUDE_TARGET out (UDP,
received by a pymavlink autopilot peer), on the shared monotonic clock.

- LET timing error: apply_at_ns 20 ms after publishing; error = arrival of the first
  SET_ATTITUDE_TARGET carrying that setpoint - apply_at_ns (never negative by design).
- Immediate path latency: setpoints already due when published (applied at once).
- Reference (same run): the same path with no scheduling and no node: a child process
  whose Zenoh callback maps the setpoint and writes SET_ATTITUDE_TARGET at once.
The bridge runs as a `contractflight bridge` process, the peer in this one.
"""
from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from bridge.config import SetpointConfig
from bridge.link import mavutil
from bridge.setpoint_map import SetpointMapper
from schemas.codec import codec_for
from schemas.messages import AttitudeSetpoint, VehicleStatus
from schemas.stack import ZenohConfig
from schemas.topics import key_for
from services.runtime.bus import Bus
from services.runtime.liveliness import declare_alive
from services.runtime.session import open_session
from tests.bench.machine import describe
from tests.bridge.harness import PeerAutopilot, free_udp_port, wait_until
from tests.procs import free_endpoint, running

N = 300
PERIOD_S = 0.025
LEAD_NS = 20_000_000


def _roll(k: int) -> float:
    return 0.001 * (k + 1)


def _arrivals(peer: PeerAutopilot, n: int) -> dict[int, int]:
    """k -> arrival [ns] of the first SET_ATTITUDE_TARGET whose roll is _roll(k)."""
    out: dict[int, int] = {}
    for t, m in peer.messages("SET_ATTITUDE_TARGET"):
        k = round(2 * math.asin(max(-1.0, min(1.0, m.q[1]))) / 0.001) - 1
        if 0 <= k < n and k not in out:
            out[k] = t
    return out


def _drive(pub_put, n: int, lead_ns: int) -> list[tuple[int, int]]:
    """Publish n setpoints; returns (publish ns, apply_at ns) per k."""
    sent = []
    for k in range(n):
        t = time.monotonic_ns()
        at = t + lead_ns
        pub_put(AttitudeSetpoint(stamp_ns=t, roll_rad=_roll(k), pitch_rad=0.0, thrust_accel_mps2=0.0,
                                 apply_at_ns=at, frame_seq=k + 1))   # the bridge admits increasing frames
        sent.append((t, at))
        time.sleep(PERIOD_S)
    time.sleep(0.1)
    return sent


def bridge_run(lead_ns: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(arrival - apply_at [us], arrival - publish [us], late count) through a
    `contractflight bridge` process (deploy/bridge.toml)."""
    port, ep = free_udp_port(), free_endpoint()
    status: list[VehicleStatus] = []
    with open_session(ZenohConfig(listen=[ep], shm=False)) as session, PeerAutopilot(port) as peer:
        bus = Bus(session, "bench", shm=False)
        bus.subscribe(VehicleStatus, status.append)
        pub = bus.publisher(AttitudeSetpoint)
        with running("bridge", "--config", "deploy/bridge.toml", "--url", f"udpin:127.0.0.1:{port}",
                     "--connect", ep, "--vehicle", "bench"):
            wait_until(lambda: status and status[-1].autopilot == "px4", 20)
            token = declare_alive(session, "bench", "mpc")  # flying: armed in OFFBOARD with a live producer,
            peer.fly()                                      # else the bridge streams idle only
            wait_until(lambda: status[-1].armed and status[-1].offboard, 20)
            time.sleep(0.5)
            sent = _drive(pub.put, N, lead_ns)
            token.undeclare()
            got = _arrivals(peer, N)
            late = max((st.late_setpoints for st in status), default=0)
        bus.close()
    err = np.array([(got[k] - at) / 1e3 for k, (_, at) in enumerate(sent) if k in got])
    lat = np.array([(got[k] - t) / 1e3 for k, (t, _) in enumerate(sent) if k in got])
    return err, lat, late


def reference_run() -> np.ndarray:
    """Zenoh callback -> map -> SET_ATTITUDE_TARGET at once, in a child process (no node,
    no LET): publish to arrival [us]."""
    port, ep = free_udp_port(), free_endpoint()
    with open_session(ZenohConfig(listen=[ep], shm=False)) as session, PeerAutopilot(port) as peer:
        bus = Bus(session, "bench", shm=False)
        pub = bus.publisher(AttitudeSetpoint)
        child = subprocess.Popen([sys.executable, "-m", "tests.bench.bench_bridge", "--reference", ep, str(port)])
        try:
            wait_until(lambda: peer.messages("HEARTBEAT"), 20)
            time.sleep(0.5)
            sent = _drive(pub.put, N, 0)
            got = _arrivals(peer, N)
        finally:
            child.terminate()
            child.wait(10)
        bus.close()
    return np.array([(got[k] - t) / 1e3 for k, (t, _) in enumerate(sent) if k in got])


def _reference_child(ep: str, port: int) -> None:
    mapper = SetpointMapper(SetpointConfig())
    codec = codec_for(AttitudeSetpoint)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    out = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    lock = threading.Lock()

    def on_sample(sample) -> None:
        sp = codec.decode(sample.payload.to_bytes())
        ms = mapper.map(sp.roll_rad, sp.pitch_rad, sp.thrust_accel_mps2, sp.yaw_rad)
        with lock:
            out.mav.set_attitude_target_send(0, 1, 1, ms.type_mask, list(ms.q_wxyz), 0, 0, 0, ms.thrust)

    with open_session(ZenohConfig(connect=[ep], shm=False)) as s:
        sub = s.declare_subscriber(key_for(AttitudeSetpoint, "bench"), on_sample)
        while not stop.is_set():
            m = out.recv_match(blocking=True, timeout=0.2)      # learn the peer's address
            if m is not None and m.get_type() == "HEARTBEAT":
                with lock:
                    out.mav.heartbeat_send(18, 8, 0, 0, 4)
        sub.undeclare()
    out.close()


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if len(a) else float("nan")


def main() -> None:
    ref = reference_run()
    let_err, let_lat, _ = bridge_run(LEAD_NS)
    _, now_lat, late = bridge_run(-1_000_000)
    ok = pct(let_err, 99) <= 2000 and let_err.min() >= 0
    out = ["## Bridge", "", f"Machine: {describe()}", "",
           f"Setpoint published on cf/<v>/control/setpoint -> SET_ATTITUDE_TARGET received by a pymavlink "
           f"autopilot peer on UDP (127.0.0.1), {N} setpoints at {1 / PERIOD_S:.0f} Hz, times on the shared "
           "monotonic clock. Reference: the same path with no scheduling and no node (a child process whose Zenoh "
           "callback maps and writes at once). The bridge is a `contractflight bridge` process.", "",
           "| path | p50 (us) | p99 (us) | max (us) | p50 vs reference | target |",
           "|---|---:|---:|---:|---:|---|",
           f"| reference: zenoh callback -> map -> send, publish to arrival | {pct(ref, 50):.0f} | "
           f"{pct(ref, 99):.0f} | {ref.max():.0f} | 1.00 | |",
           f"| bridge, already-due setpoint (applied at once), publish to arrival | {pct(now_lat, 50):.0f} | "
           f"{pct(now_lat, 99):.0f} | {now_lat.max():.0f} | {pct(now_lat, 50) / pct(ref, 50):.2f} | |",
           f"| bridge LET timing error, arrival - apply_at (apply_at = publish + 20 ms) | {pct(let_err, 50):.0f} | "
           f"{pct(let_err, 99):.0f} | {let_err.max():.0f} | {pct(let_err, 50) / pct(ref, 50):.2f} | "
           f"p99 <= 2000, never < 0 (min {let_err.min():.0f}){' ok' if ok else ' MISSED'} |",
           "", f"Received {len(let_err)}/{N} LET setpoints and {len(now_lat)}/{N} immediate ones "
           f"({late} counted late, as they must be)."]
    print("\n".join(out))


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--reference":
        _reference_child(sys.argv[2], int(sys.argv[3]))
    else:
        main()
