"""The sim survives every MAVLink message the dialect can express: valid-CRC random messages
of every id (fuzz_messages.py, 3 of each, shuffled) to both personalities' ports (PX4: its
UDP offboard port; ArduPilot: its TCP port), the sim a real process on the bus. Its physics
keeps stepping (truth stamps go on advancing, the process lives), and a handler that failed
is raised as the health flag mavlink_handler_errors (the flag is up exactly when the sim's
log says a handler failed)."""
from __future__ import annotations

import re
import socket
import threading
import time

import pytest

from schemas.messages import GroundTruth, Health
from schemas.stack import ZenohConfig
from services.runtime.bus import Bus
from services.runtime.session import open_session
from tests.bridge.harness import wait_until
from tests.faults.fuzz_messages import every_id, mav
from tests.procs import free_endpoint, free_port, spawn, stop

pytestmark = pytest.mark.slow
VEHICLE = "fuzz"


def _sender(personality: str, port: int):
    """(send(frame), close()) to the sim's port: one UDP socket (the sim locks to it), or a TCP
    connection whose replies are drained."""
    if personality == "px4":
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        return (lambda f: u.sendto(f, ("127.0.0.1", port))), u.close
    t = socket.create_connection(("127.0.0.1", port), timeout=5)
    stop_evt = threading.Event()

    def drain() -> None:
        t.settimeout(0.2)
        while not stop_evt.is_set():
            try:
                if not t.recv(65536):
                    return
            except TimeoutError:
                continue
            except OSError:
                return
    threading.Thread(target=drain, daemon=True).start()

    def close() -> None:
        stop_evt.set()
        t.close()
    return t.sendall, close


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_fuzz_of_every_message_id_the_physics_goes_on_and_failures_are_flagged(tmp_path, report, personality):
    ep, port = free_endpoint(), free_port()
    args = ["sim", "--personality", personality, "--no-camera", "--connect", ep, "--vehicle", VEHICLE, "--seed", "1"]
    if personality == "px4":
        args += ["--offboard-port", str(free_port()), "--gcs-port", str(free_port()),
                 "--udp-local-ports", "0", str(port)]
    else:
        args += ["--tcp-port", str(port)]
    log_path = tmp_path / "sim.log"
    with open_session(ZenohConfig(listen=[ep])) as session:
        bus = Bus(session, VEHICLE)
        truth: list[tuple[float, int]] = []
        health: list[Health] = []
        bus.subscribe(GroundTruth, lambda m: truth.append((time.monotonic(), m.stamp_ns)))
        bus.subscribe("health/{service}", health.append, service="sim")
        proc = spawn(*args, stdout=log_path.open("w"))
        try:
            assert wait_until(lambda: len(truth) > 10 and health, 60), log_path.read_text()[-2000:]
            frames, ids = every_id(seed=7 if personality == "px4" else 8, rounds=3)
            send, close = _sender(personality, port)
            t0 = time.monotonic()
            for i, f in enumerate(frames):
                send(f)
                if i % 20 == 19:
                    time.sleep(0.005)
            close()
            t_sent = time.monotonic()
            assert wait_until(lambda: truth[-1][0] > t_sent + 1.5 and len(health) > 2, 10)
            assert proc.poll() is None, "the sim died"
            stamps_after = [s for t, s in truth if t > t_sent]
            stepped_s = (stamps_after[-1] - stamps_after[0]) / 1e9
            assert stepped_s > 0.5, stepped_s
            time.sleep(1.2)   # a Health after the last message
            text = log_path.read_text()
            failed = re.findall(r"(\w+) handler failed|command (\d+) failed", text)
            flagged = "mavlink_handler_errors" in health[-1].flags
            report(f"fuzz every id ({personality})", ids=len(ids), frames=len(frames),
                   send_s=round(t_sent - t0, 2), stepped_after_s=round(stepped_s, 2),
                   handler_failures=sorted({a or b for a, b in failed}), flag=flagged)
            assert ids == set(mav.mavlink_map), "every id of the dialect"
            assert flagged == bool(failed), (failed, health[-1].flags)
        finally:
            rc, _ = stop(proc)
        assert rc == 0, log_path.read_text()[-2000:]
