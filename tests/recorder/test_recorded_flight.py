"""A 30 s SITL flight recorded with ``record = true`` (lockstep stack), read back with the
``mcap`` package's own reader: every key the stack published is a channel with every
message, each message decodes to its type and back to the same bytes, each channel's
schema is the JSON Schema of its Struct, log times never go back on a channel."""
from __future__ import annotations

import json

import msgspec
from mcap.reader import make_reader

from schemas.stack import load_stack
from services.recorder import foxglove_form, json_form
from services.recorder.mcap_reader import decode_message, read_recording, recording_info


def test_every_published_key_is_a_channel_with_every_message(recorded_flight):
    info = recording_info(recorded_flight.path)
    assert not info.truncated and info.profile == "contractflight"
    recorded = {t: c.count for t, c in info.channels.items() if t.startswith("cf/")}
    assert recorded == recorded_flight.published
    for key in ("cf/v1/control/setpoint", "cf/v1/fcu/status", "cf/v1/sim/truth", "cf/v1/control/status",
                "cf/v1/state/estimate", "cf/v1/vo/contract", "cf/v1/health/mpc", "cf/v1/cmd/bridge/reply"):
        assert recorded[key] > 0, key
    assert recorded["cf/v1/control/setpoint"] >= 20 * 20   # 20 s on the reference at 20 Hz
    views = {t for t in info.channels if t.startswith("foxglove/")}
    assert {"foxglove/v1/tf", "foxglove/v1/tf_static", "foxglove/v1/truth/pose",
            "foxglove/v1/state/estimate/pose", "foxglove/v1/reference/pose", "foxglove/v1/mode"} <= views


def test_the_reference_view_is_the_mpc_reference_where_the_vehicle_flies(recorded_flight):
    """The reference pose of each frame flown on it is within a few cm of the true position
    at that frame (the flight tracks its reference to 1.4 cm rms)."""
    truth = {r.msg.stamp_ns: r.msg.position_ned_m for r in read_recording(recorded_flight.path, ["cf/v1/sim/truth"])}
    refs = list(read_recording(recorded_flight.path, ["foxglove/v1/reference/pose"]))
    assert len(refs) > 400
    for r in refs:
        p = r.msg.pose.position
        t = truth[r.publish_time_ns]
        assert abs(p.x - t[0]) < 0.1 and abs(p.y - t[1]) < 0.1 and abs(p.z - t[2]) < 0.1


def test_every_message_decodes_with_its_schema_and_times_are_monotonic_per_channel(recorded_flight):
    last: dict[int, int] = {}
    n = 0
    with open(recorded_flight.path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "jsonschema" and channel.message_encoding == "json"
            msg = decode_message(schema.name, message.data)
            if schema.name.startswith(json_form.SCHEMA_PREFIX):
                assert type(msg).__name__ == channel.metadata["type"] == schema.name.split(".", 1)[1]
                assert schema.data == json_form.json_schema(type(msg))
                assert json_form.encode(msg) == message.data
            else:
                assert schema.data == foxglove_form.json_schema(type(msg))
                assert msgspec.json.encode(msg) == message.data
            assert message.log_time >= last.get(channel.id, 0), channel.topic
            last[channel.id] = message.log_time
            n += 1
    assert n == summary.statistics.message_count > 20_000


def test_the_schema_is_the_structs_json_schema_with_field_names():
    schema = json.loads(json_form.json_schema(json_form.TYPES["AttitudeSetpoint"]))
    assert schema["type"] == "object"
    assert {"roll_rad", "pitch_rad", "thrust_accel_mps2", "apply_at_ns", "mode_id"} <= set(schema["properties"])
    assert "roll_rad" in schema["required"]


def test_the_stack_file_field_parses(tmp_path):
    (tmp_path / "s.toml").write_text('vehicle = "v3"\nrecord = true\nrecord_dir = "flights"\n')
    stack = load_stack(tmp_path / "s.toml")
    assert stack.record and stack.record_dir == "flights"
