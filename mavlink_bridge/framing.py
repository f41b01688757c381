"""Fast MAVLink 2 framing of unsigned packets.

pymavlink's generic ``_pack`` strips trailing zeros in a Python loop and builds
helper objects per packet; for the 50 Hz stream (and a 10-minute headless run
of ~300 000 packets) that is most of the vehicle's CPU time. :func:`pack_v2`
lets pymavlink's generated ``pack`` method lay out the payload (so field order
and types stay pymavlink's) and frames it itself: same bytes as
``msg.pack(mav)`` for unsigned MAVLink 2 packets (tested against it), about
three times faster. Signed links keep using pymavlink's own path.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink2

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_fastcrc = getattr(mavlink2, "mcrf4xx", None)


def _payload_only(mav, crc_extra, payload, force_mavlink1=False):
    return payload


def _crc(buf: bytes, crc_extra: int) -> int:
    if _fastcrc is not None:
        return _fastcrc(buf + bytes((crc_extra,)), 0xFFFF)
    crc = mavlink2.x25crc(buf)
    crc.accumulate(bytes((crc_extra,)))
    return crc.crc


def pack_v2(msg, mav) -> bytes:
    """Frame ``msg`` as an unsigned MAVLink 2 packet with ``mav``'s ids and sequence number.

    Does not advance ``mav.seq`` (as pymavlink's ``pack``); the caller does.
    """
    msg._pack = _payload_only           # instance attribute: pymavlink's pack() returns the payload
    try:
        payload = msg.pack(mav)
    finally:
        del msg._pack
    body = payload.rstrip(b"\0") or payload[:1]
    cls = type(msg)            # not msg.id: a field of that name (STATUSTEXT.id) shadows it
    msg_id = cls.id
    head = _HEADER.pack(253, len(body), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF,
                        msg_id >> 16)
    frame = head + body
    return frame + _CRC.pack(_crc(frame[1:], cls.crc_extra))
