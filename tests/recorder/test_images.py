"""A lockstep stack with the sim's downward camera (deploy/stacks/lockstep-record.toml)
recorded with ``record = true``: every camera frame is on its own channel and, for
Foxglove's Image panel, on a foxglove.RawImage channel with the same pixels."""
from __future__ import annotations

import msgspec

from schemas.stack import load_stack
from services.recorder.foxglove_form import RawImage
from services.recorder.mcap_reader import read_recording, recording_info
from services.runtime.lockstep import LockstepStack
from tests.recorder.flights import the_recording

STACK = "deploy/stacks/lockstep-record.toml"


def test_camera_frames_are_recorded_and_shown_as_raw_images(tmp_path):
    stack = LockstepStack(msgspec.structs.replace(load_stack(STACK), record=True, record_dir=str(tmp_path)), STACK)
    with stack:
        stack.run_for(1.0)
    path = the_recording(tmp_path)
    info = recording_info(path)
    assert info.channels["foxglove/v1/sim/camera/image"].schema == "foxglove.RawImage"
    frames = [r.msg for r in read_recording(path, ["cf/v1/sim/camera"])]
    images = [r.msg for r in read_recording(path, ["foxglove/v1/sim/camera/image"])]
    assert len(frames) == len(images) >= 15     # 20 Hz
    for f, img in zip(frames, images, strict=True):
        assert isinstance(img, RawImage)
        assert (img.width, img.height, img.step, img.encoding, img.data) == (f.width, f.height, f.step, "mono8",
                                                                               f.data)
        assert img.timestamp.sec * 1_000_000_000 + img.timestamp.nsec == f.stamp_ns
