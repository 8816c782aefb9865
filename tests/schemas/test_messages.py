"""Every message type round-trips; garbage never escapes the decoder (DESIGN.md §4)."""
from __future__ import annotations

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas import DecodeError, codec_for
from schemas.messages import ALL_MESSAGES, CameraFrame
from schemas.topics import TOPICS, key_for, match_key, topic_for
from services.runtime.bus import decode_counted
from services.runtime.stats import TopicCounter
from tests.schemas.samples import sample_messages

SAMPLES = {type(s): s for s in sample_messages()}


def test_every_registered_type_has_a_sample_and_a_topic():
    assert set(SAMPLES) == set(ALL_MESSAGES)
    for t in ALL_MESSAGES:
        assert topic_for(t).type is t


@pytest.mark.parametrize("msg", sample_messages(), ids=lambda m: type(m).__name__)
def test_message_round_trips(msg):
    codec = codec_for(type(msg))
    back = codec.decode(codec.encode(msg))
    assert back == msg
    assert codec.encode(back) == codec.encode(msg)


def test_keys_follow_the_design_layout():
    assert key_for(SAMPLES[type(sample_messages()[6])].__class__, "v1") == "cf/v1/state/estimate"
    assert topic_for("sim/camera").type is CameraFrame
    assert key_for("health/{service}", "v2", "mpc") == "cf/v2/health/mpc"
    for t in TOPICS:
        matched = match_key(t.key("v9", "svc"))
        assert matched is not None
        vehicle, topic, _ = matched
        assert vehicle == "v9" and topic is t


def test_camera_frame_with_wrong_data_length_is_refused():
    good = SAMPLES[CameraFrame]
    raw = msgspec.to_builtins(good)
    raw[-1] = b"short"
    with pytest.raises(DecodeError, match="bytes"):
        codec_for(CameraFrame).decode(msgspec.msgpack.encode(raw))


def _mutations(valid: bytes, data: st.DataObject) -> list[bytes]:
    """Random, truncated, byte-flipped and spliced variants of a valid payload."""
    out = []
    for _ in range(25):
        kind = data.draw(st.sampled_from(["random", "truncate", "flip", "splice", "other"]))
        if kind == "random":
            out.append(data.draw(st.binary(max_size=64)))
        elif kind == "truncate":
            out.append(valid[: data.draw(st.integers(0, max(len(valid) - 1, 0)))])
        elif kind == "flip":
            b = bytearray(valid)
            for _ in range(data.draw(st.integers(1, 4))):
                i = data.draw(st.integers(0, len(b) - 1))
                b[i] = data.draw(st.integers(0, 255))
            out.append(bytes(b))
        elif kind == "splice":
            i = data.draw(st.integers(0, len(valid)))
            out.append(valid[:i] + data.draw(st.binary(max_size=16)) + valid[i:])
        else:
            other = data.draw(st.sampled_from(sample_messages()))
            out.append(codec_for(type(other)).encode(other))
    return out


#: hypothesis examples per type: 40 (1 000 payloads) in the fast tier, 400 (10 000) in the slow one
FUZZ_EXAMPLES = [40, pytest.param(400, marks=pytest.mark.slow)]


@pytest.mark.parametrize("examples", FUZZ_EXAMPLES, ids=lambda n: f"{n * 25}")
@pytest.mark.parametrize("msg_type", ALL_MESSAGES, ids=lambda t: t.__name__)
def test_bad_payloads_never_raise_and_are_counted(msg_type, examples):
    """``examples`` hypothesis examples x 25 payloads per type (10 000 in the slow tier),
    through the subscriber's decode path: every payload is either a valid message or a
    counted decode error."""
    codec = codec_for(msg_type)
    valid = codec.encode(SAMPLES[msg_type])
    counter = TopicCounter("cf/test/x", "in")
    total = [0]

    @settings(max_examples=examples, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.data())
    def run(data):
        for payload in _mutations(valid, data):
            result = decode_counted(codec, counter, payload, "cf/test/x")
            assert result is None or type(result) is msg_type
            total[0] += 1

    run()
    assert total[0] == examples * 25
    assert counter.count + counter.decode_errors == examples * 25
    assert counter.decode_errors > examples * 25 // 10
