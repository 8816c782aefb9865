"""Received MAVLink bytes -> pymavlink messages, exactly as pymavlink's parser gives them.

A chunk that holds exactly one whole MAVLink 2 frame (what one datagram or one in-process
pipe write carries) while the parser holds no partial frame goes straight to
``MAVLink.decode``, with the parser's counters kept as ``parse_char`` keeps them (MAVLink 2
framing: 0xFD, payload length, incompat flags; 10 header + payload + 2 CRC [+ 13 signature]
bytes; an unknown incompat flag is bad data). Anything else takes ``parse_buffer``.
"""
from __future__ import annotations

import sys
from typing import Any

_HEADER_V2 = 10


def parse_chunk(mav: Any, data: bytes) -> list[Any]:
    """The messages in ``data`` (BAD_DATA ones included, as robust parsing gives them)."""
    n = len(data)
    mavlink = sys.modules[type(mav).__module__]   # the parser's dialect (its MAVError, bad data)
    if (n >= _HEADER_V2 + 2 and data[0] == mavlink.PROTOCOL_MARKER_V2 and mav.robust_parsing
            and mav.callback is None and len(mav.buf) == mav.buf_index and data[2] in (0, mavlink.MAVLINK_IFLAG_SIGNED)
            and n == _HEADER_V2 + 2 + data[1] + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if data[2] else 0)):
        mav.total_bytes_received += n
        mav.have_prefix_error = False
        mav.expected_length = _HEADER_V2 + 2
        frame = bytearray(data)
        try:
            m = mav.decode(frame)
        except mavlink.MAVError as reason:
            m = mavlink.MAVLink_bad_data(frame, reason.message)
            mav.total_receive_errors += 1
        mav.total_packets_received += 1
        return [m]
    return mav.parse_buffer(data) or []
