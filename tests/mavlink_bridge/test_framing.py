"""Fast framing against pymavlink's own packer (the oracle): identical bytes for every message."""

import random

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.framing import pack_v2

M = mavlink2


def _lengths(cls):
    """Array length of each field, in ``fieldnames`` order (pymavlink keeps them in wire order)."""
    by_ordered = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [by_ordered[n] for n in cls.fieldnames]


def _value(rng, ftype, length):
    def one():
        if ftype.startswith(("float", "double")):
            return rng.choice([0.0, 1.5, -2.25, 1e6])
        bits = int("".join(ch for ch in ftype if ch.isdigit()) or 8)
        return rng.randrange(2 ** bits) if ftype.startswith("u") else rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))
    if ftype == "char":
        return bytes(rng.randrange(1, 128) for _ in range(rng.randrange(0, (length or 1) + 1)))
    return [one() for _ in range(length)] if length else one()


@pytest.mark.parametrize("seed", range(3))
def test_same_bytes_as_pymavlink_for_all_common_messages(seed):
    rng = random.Random(seed)
    mav = M.MAVLink(None, 1, 1)
    for cls in M.mavlink_map.values():
        args = [_value(rng, t, n) for t, n in zip(cls.fieldtypes, _lengths(cls), strict=True)]
        msg = cls(*args)
        mav.seq = rng.randrange(256)
        assert pack_v2(msg, mav) == msg.pack(mav), cls.msgname
