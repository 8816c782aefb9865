"""The firmware-in-the-loop sockets with the real-time loop, on loopback, with the firmware's
side played by a test client speaking its protocol byte for byte (the firmware itself runs in
tests/autopilot/test_fil_*.py): ArduPilot's UDP servo packets get JSON states back from
their sender's address; PX4's TCP connection gets sensor frames, one per actuator answer;
``contractflight sim --backend ardupilot-json --no-bus`` serves the same."""
from __future__ import annotations

import json
import socket
import threading
import time

from pymavlink.dialects.v20 import common as mav

from services.sim.ardupilot_json import ServoPacket, encode_servo_packet
from services.sim.ardupilot_lockstep import JsonLockstep
from services.sim.firmware_links import HilTcpServer, JsonUdpServer, serve
from services.sim.px4_lockstep import HilLockstep
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import VehicleConfig
from tests.procs import running
from tests.sim.mavlink_harness import free_udp_port


def external_sim() -> Simulator:
    return Simulator(VehicleConfig(), SimOptions(motors="external", camera_enabled=False))


def json_exchange(sock: socket.socket, port: int, count: int, pwm: int = 1000) -> dict:
    sock.sendto(encode_servo_packet(ServoPacket(400, count, (pwm,) * 16)), ("127.0.0.1", port))
    data, _ = sock.recvfrom(65535)
    assert data.startswith(b"\n{") and data.endswith(b"}\n")
    return json.loads(data)


def test_json_server_answers_each_servo_packet_to_its_sender() -> None:
    sim, stop, frames = external_sim(), threading.Event(), []
    server = JsonUdpServer(0)
    t = threading.Thread(target=serve, args=(server, JsonLockstep(sim), stop, lambda: frames.append(sim.now_ns)))
    t.start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fw:
            fw.settimeout(10.0)
            states = [json_exchange(fw, server.local_address[1], k) for k in range(101)]
    finally:
        stop.set()
        t.join(5.0)
        server.close()
    assert [round(s["timestamp"] * 1e9) for s in states] == [k * 2_500_000 for k in range(101)]
    assert frames == [k * 2_500_000 for k in range(101)] and server.errors == 0


def test_hil_server_sends_a_frame_per_actuator_answer_and_restarts_on_reconnection() -> None:
    sim, stop = external_sim(), threading.Event()
    core = HilLockstep(sim)
    server = HilTcpServer(0)
    t = threading.Thread(target=serve, args=(server, core, stop, lambda: None))
    t.start()
    try:
        for _connection in range(2):
            with socket.create_connection(server.local_address, timeout=10.0) as fw:
                parser, sender = mav.MAVLink(None), mav.MAVLink(None)
                times: list[int] = []
                while len(times) < 50:
                    for m in parser.parse_buffer(fw.recv(65535)) or []:
                        if m.get_type() == "HIL_SENSOR":
                            times.append(m.time_usec)
                            if len(times) > 5:   # PX4 answers from its sixth frame on
                                fw.sendall(mav.MAVLink_hil_actuator_controls_message(
                                    m.time_usec, [0.0] * 16, 0, 1).pack(sender))
            assert times == [4000 * (k + 1) for k in range(50)]
            deadline = time.monotonic() + 5.0
            while core.connected and time.monotonic() < deadline:
                time.sleep(0.01)
    finally:
        stop.set()
        t.join(5.0)
        server.close()
    assert server.connections == 2 and core.lockstepped and server.errors == 0


def test_sim_command_serves_the_json_backend() -> None:
    port = free_udp_port()
    with running("sim", "--backend", "ardupilot-json", "--no-bus", "--no-camera", "--json-port", str(port)) as proc:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fw:
            fw.settimeout(1.0)
            first = None
            for _ in range(30):   # until the process listens
                try:
                    first = json_exchange(fw, port, 0)
                    break
                except (TimeoutError, ConnectionRefusedError):
                    continue
            assert first is not None, "no JSON state from the sim"
            fw.settimeout(10.0)
            last = [json_exchange(fw, port, k, pwm=2000) for k in range(1, 401)][-1]
        assert proc.poll() is None
    assert first["position"] == [0, 0, 0] and last["timestamp"] == 1.0
    assert last["position"][2] < -0.5 and last["imu"]["accel_body"][2] < -9.81   # full throttle climbs


def test_sim_node_publishes_truth_stamped_on_the_stack_clock_as_the_firmware_steps_it() -> None:
    """With the bus, the firmware's frames step the world: truth at truth_rate_hz of sim time,
    stamped with the stack (monotonic) time at which it was computed."""
    from schemas.codec import codec_for
    from schemas.messages import GroundTruth
    from schemas.stack import ZenohConfig
    from schemas.topics import key_for
    from services.runtime.session import open_session
    from tests.procs import free_endpoint

    port, endpoint, got = free_udp_port(), free_endpoint(), []
    with running("sim", "--backend", "ardupilot-json", "--no-camera", "--json-port", str(port),
                 "--listen", endpoint, "--vehicle", "fj"):
        with open_session(ZenohConfig(connect=[endpoint])) as s:
            dec = codec_for(GroundTruth)
            sub = s.declare_subscriber(key_for(GroundTruth, "fj"), lambda smp: got.append(
                (time.monotonic_ns(), dec.decode(smp.payload.to_bytes()))))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fw:
                fw.settimeout(1.0)
                k, end = 0, time.monotonic() + 30.0
                while not got and time.monotonic() < end:   # until the node listens and truth arrives
                    try:
                        json_exchange(fw, port, k)
                        k += 1
                    except (TimeoutError, ConnectionRefusedError):
                        continue
                    time.sleep(0.005)
                assert got, "no truth from the sim"
                fw.settimeout(10.0)
                time.sleep(0.2)               # the sim publishes a frame's truth just after its reply
                t2 = time.monotonic_ns()      # truth computed from here on is of the steps below
                for j in range(k, k + 400):   # 1 s of sim time at 400 Hz
                    json_exchange(fw, port, j)
            # delivery is asynchronous: wait for what the steps published (not a fixed sleep: a
            # busy machine may take longer), then a little for any extra one
            end = time.monotonic() + 10.0
            while sum(t.stamp_ns >= t2 for _, t in got) < 50 and time.monotonic() < end:
                time.sleep(0.01)
            time.sleep(0.2)
            sub.undeclare()
    got = [(arrival, t) for arrival, t in got if t.stamp_ns >= t2]
    assert len(got) == 50                                     # 50 Hz of the 1 s the firmware stepped
    assert [t.seq for _, t in got] == list(range(got[0][1].seq, got[0][1].seq + 50))
    stamps = [t.stamp_ns for _, t in got]
    assert stamps == sorted(stamps)
    assert all(0 <= arrival - t.stamp_ns < 1_000_000_000 for arrival, t in got)
