"""Every message on the contractflight bus, its key expression, and the file formats.

`schemas` is the stack's `msg/` folder (DESIGN.md §3-§5): messages are defined once
here and every service imports them from here. Nothing in this package imports zenoh.
"""
from schemas.codec import Codec, DecodeError, codec_for
from schemas.messages import (
    AttitudeSample,
    AttitudeSetpoint,
    CameraFrame,
    CameraInfo,
    ClockTick,
    Command,
    CommandReply,
    Contract,
    ControllerStatus,
    GroundTruth,
    Health,
    ImuSample,
    Message,
    RangeSample,
    StateEstimate,
    TopicStats,
    VehicleStatus,
    VoEstimate,
)
from schemas.topics import TOPICS, QoS, Topic, key_for, topic_for

__all__ = [
    "AttitudeSample", "AttitudeSetpoint", "CameraFrame", "CameraInfo", "ClockTick",
    "Command", "CommandReply", "Contract", "ControllerStatus", "GroundTruth", "Health",
    "ImuSample", "Message", "RangeSample", "StateEstimate", "TopicStats", "VehicleStatus",
    "VoEstimate", "QoS", "Topic", "TOPICS", "topic_for", "key_for", "Codec", "codec_for",
    "DecodeError",
]
