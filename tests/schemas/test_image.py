"""schemas/image.py: a CameraFrame's pixels as a (height, width) array and back."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.codec import codec_for
from schemas.image import frame_to_image, image_to_frame
from schemas.messages import CameraFrame


def test_image_round_trips_through_a_frame_and_the_wire():
    img = np.random.default_rng(0).integers(0, 256, (48, 64), dtype=np.uint8)
    frame = image_to_frame(img, seq=4, stamp_ns=123, camera_id="down")
    assert (frame.width, frame.height, frame.step, frame.seq, frame.stamp_ns) == (64, 48, 64, 4, 123)
    codec = codec_for(CameraFrame)
    np.testing.assert_array_equal(frame_to_image(codec.decode(codec.encode(frame))), img)


def test_row_padding_beyond_width_is_cut_off():
    rows = np.arange(3 * 6, dtype=np.uint8).reshape(3, 6)
    frame = CameraFrame(width=4, height=3, step=6, data=rows.tobytes())
    np.testing.assert_array_equal(frame_to_image(frame), rows[:, :4])


def test_a_non_contiguous_view_is_packed():
    img = np.arange(100, dtype=np.uint8).reshape(10, 10)[::2, 1:8]
    np.testing.assert_array_equal(frame_to_image(image_to_frame(img)), img)


def test_the_view_is_read_only_and_not_a_copy():
    frame = image_to_frame(np.zeros((2, 3), np.uint8))
    with pytest.raises(ValueError):
        frame_to_image(frame)[0, 0] = 1


@pytest.mark.parametrize("bad", [np.zeros((2, 3, 3), np.uint8), np.zeros((2, 3), np.float32)])
def test_anything_but_a_2d_uint8_image_is_refused(bad):
    with pytest.raises(ValueError):
        image_to_frame(bad)
