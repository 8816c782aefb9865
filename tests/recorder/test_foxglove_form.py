"""The Foxglove views (services/recorder/foxglove_form.py) are foxglove-sdk's well-known
types field by field: each view a recording writes builds the SDK's own object of the same
name from exactly its fields (the SDK refuses an unknown field), and the views of a truth
sample, an estimate and a frame are the vehicle's pose and frame, and the image."""
from __future__ import annotations

import foxglove.messages as fm
import msgspec
import pytest

from schemas.messages import CameraFrame, Contract, GroundTruth, StateEstimate
from services.recorder import foxglove_form as ff


def _sdk(value):
    """foxglove-sdk's object for one of our Structs (recursively)."""
    if isinstance(value, ff.Time):
        return fm.Timestamp(sec=value.sec, nsec=value.nsec)
    if isinstance(value, ff.Duration):
        return fm.Duration(sec=value.sec, nsec=value.nsec)
    if isinstance(value, list):
        return [_sdk(v) for v in value]
    if isinstance(value, msgspec.Struct):
        cls = getattr(fm, type(value).__name__)
        return cls(**{f: _sdk(getattr(value, f)) for f in value.__struct_fields__})
    return value


TRUTH = GroundTruth(stamp_ns=1_500_000_007, position_ned_m=(1.0, 2.0, -1.0), velocity_ned_mps=(0.0, 0.0, 0.0),
                    q_wxyz=(0.9, 0.1, 0.2, 0.3))
FRAME = CameraFrame(stamp_ns=5, width=4, height=2, step=4, data=bytes(range(8)))


@pytest.mark.parametrize("suffix,msg", [("sim/truth", TRUTH), ("sim/camera", FRAME),
                                         ("vo/contract", Contract(mode_id=7, from_frame_seq=3, delta_s=0.0046,
                                                                  epsilon_m=0.012)),
                                         ("state/estimate", StateEstimate(position_ned_m=(1.0, 0.0, 0.0),
                                                                          velocity_ned_mps=(0.0, 0.0, 0.0),
                                                                          covariance=[0.0] * 36))])
def test_every_view_is_the_sdk_type_of_its_name(suffix, msg):
    views = ff.derived(suffix, msg) + [("tf_static", ff.static_frames(0)),
                                        ("reference/pose", ff.reference_pose(7, (1.0, 2.0, 3.0)))]
    assert len(views) >= 3
    for _, view in views:
        obj = _sdk(view)
        assert type(obj).__name__ == type(view).__name__
        assert obj.get_schema().name == ff.schema_name(type(view))
        assert len(obj.encode()) > 0


def test_truth_is_the_body_frame_and_pose_in_ned_and_the_frame_is_the_image():
    (tf_key, tf), (pose_key, pose) = ff.derived("sim/truth", TRUTH)
    assert (tf_key, tf.parent_frame_id, tf.child_frame_id) == ("tf", "ned", "base_link")
    assert (tf.timestamp.sec, tf.timestamp.nsec) == (1, 500_000_007)
    assert (tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z) == TRUTH.q_wxyz
    assert (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) == TRUTH.position_ned_m
    [(img_key, img)] = ff.derived("sim/camera", FRAME)
    assert img_key == "sim/camera/image" and (img.encoding, img.step, img.data) == ("mono8", 4, FRAME.data)
    assert ff.derived("sim/camera", FRAME, images=False) == []
    [(mode_key, scene)] = ff.derived("vo/contract", Contract(mode_id=7, from_frame_seq=3, delta_s=0.0046,
                                                             epsilon_m=0.012))
    assert mode_key == "mode" and scene.entities[0].frame_id == "base_link"
    assert scene.entities[0].texts[0].text == "mode 7: delta 4.6 ms, eps 1.2 cm"
