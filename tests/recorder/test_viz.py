"""`contractflight viz` as a process on Zenoh: a plain WebSocket client speaking Foxglove's
protocol (subprotocol foxglove.sdk.v1) sees the live keys advertised with their JSON
Schemas and the Foxglove views with theirs, subscribes, and gets the very messages the
bus carried (JSON that decodes to the Struct that was published)."""
from __future__ import annotations

import asyncio
import json
import struct
import threading

import websockets
from websockets.typing import Subprotocol

from schemas.messages import AttitudeSetpoint, GroundTruth
from services.recorder import foxglove_form, json_form
from tests.bus_probe import BusProbe, wait_running
from tests.procs import free_port, spawn, stop


def _setpoint(k: int) -> AttitudeSetpoint:
    return AttitudeSetpoint(stamp_ns=k * 50_000_000, roll_rad=0.01 * k, pitch_rad=-0.02, thrust_accel_mps2=0.1,
                            apply_at_ns=k * 50_000_000 + 38_000_000, frame_seq=k, mode_id=2)


async def _client(port: int, want: set[str]) -> tuple[dict[str, dict], list[bytes]]:
    """Channels advertised (by topic) once ``want`` all are, and 3 messages of the setpoint channel."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol("foxglove.sdk.v1")]) as ws:
        channels: dict[str, dict] = {}
        while not want <= set(channels):
            frame = await asyncio.wait_for(ws.recv(), 30.0)
            if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                channels.update({c["topic"]: c for c in json.loads(frame)["channels"]})
        sp = channels["cf/vz/control/setpoint"]["id"]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": sp}]}))
        got: list[bytes] = []
        while len(got) < 3:
            frame = await asyncio.wait_for(ws.recv(), 30.0)
            if isinstance(frame, bytes) and frame[0] == 0x01:
                sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                assert sub_id == 7
                got.append(frame[13:])
        return channels, got


def test_a_websocket_client_sees_the_live_channels_with_their_schemas_and_messages():
    port = free_port()
    sent: list[AttitudeSetpoint] = []
    with BusProbe("vz") as probe:
        health = probe.health("viz")
        sp_pub, truth_pub = probe.publisher(AttitudeSetpoint), probe.publisher(GroundTruth)
        proc = spawn("viz", "--port", str(port), "--vehicle", "vz", "--connect", probe.endpoint)
        done = threading.Event()

        def publish() -> None:
            k = 0
            while not done.wait(0.05):
                m = _setpoint(k)
                sp_pub.put(m)
                sent.append(m)
                truth_pub.put(GroundTruth(stamp_ns=m.stamp_ns, position_ned_m=(0.1 * k, 0.0, -1.0),
                                          velocity_ned_mps=(0.0, 0.0, 0.0), q_wxyz=(1.0, 0.0, 0.0, 0.0)))
                k += 1

        feeder = threading.Thread(target=publish, daemon=True)
        try:
            wait_running(health, proc)
            feeder.start()
            want = {"cf/vz/control/setpoint", "cf/vz/sim/truth", "foxglove/vz/tf", "foxglove/vz/truth/pose",
                    "foxglove/vz/tf_static"}
            channels, payloads = asyncio.run(asyncio.wait_for(_client(port, want), 60.0))
        finally:
            done.set()
            feeder.join(5)
            rc, _ = stop(proc)
    assert rc == 0
    sp = channels["cf/vz/control/setpoint"]
    assert (sp["encoding"], sp["schemaName"], sp["schemaEncoding"]) == ("json", "contractflight.AttitudeSetpoint",
                                                                        "jsonschema")
    assert json.loads(sp["schema"]) == json.loads(json_form.json_schema(AttitudeSetpoint))
    tf = channels["foxglove/vz/tf"]
    assert tf["schemaName"] == "foxglove.FrameTransform"
    assert json.loads(tf["schema"]) == json.loads(foxglove_form.json_schema(foxglove_form.FrameTransform))
    for data in payloads:
        msg = json_form.decode(AttitudeSetpoint, data)
        assert msg in sent
