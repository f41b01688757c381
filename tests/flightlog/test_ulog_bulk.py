"""The ULog reader's bulk data section (flightlog.ulog) against pyulog's own message-by-message reading.

Every case compares the whole parsed ``ULog`` (pyulog's ``__eq__``: every topic's arrays, formats, info,
parameters and their changes, logged strings, dropouts, the corruption flag) of pyulog's ``ULog`` and the
bulk subclass, with the topic filter read_ulog uses, with none, and with a narrow one. The logs: the test
writer's, the committed real PX4 sample, and both edited at the message level (the extra message types
of a data section, re-subscriptions, bad 'D' sizes, unknown ids, corrupt headers with a sync sequence
after them, flipped bytes, cuts, appended data).
"""

import struct
from pathlib import Path

import numpy as np
import pytest
from dataflash_writer import flight  # noqa: F401 (the shared fixture)
from pyulog import ULog
from ulog_writer import ulog_params, ulog_topics, write_ulog

from flightlog.ulog import TOPICS, _bulk_ulog_class

SAMPLE = Path(__file__).parent / "data" / "px4_sample_log_small_cut.ulg"
FILTERS = {"read_ulog": list(TOPICS), "all": None, "narrow": ["vehicle_attitude", "input_rc"]}
SYNC = ULog.SYNC_BYTES


@pytest.fixture(scope="module")
def ulg(flight, tmp_path_factory):  # noqa: F811
    _, rec, _ = flight
    path = tmp_path_factory.mktemp("ulog_bulk") / "flight.ulg"
    write_ulog(path, ulog_topics(rec, second_instance=True), ulog_params())
    return path


def _same(path):
    bulk = _bulk_ulog_class()
    assert bulk is not ULog
    first = None
    for name, filt in FILTERS.items():
        a, b = ULog(str(path), filt), bulk(str(path), filt)
        differ = [k for k in a.__dict__ if not getattr(a, k) == getattr(b, k)]
        assert not differ, (name, differ)
        assert [d.name for d in a.data_list] == [d.name for d in b.data_list]
        first = first or a
    return first


def _split(buf: bytes):
    """(file header, [(type, payload)] of every message)."""
    out, ofs = [], 16
    while ofs + 3 <= len(buf):
        size = int.from_bytes(buf[ofs:ofs + 2], "little")
        out.append((buf[ofs + 2], buf[ofs + 3:ofs + 3 + size]))
        ofs += 3 + size
    return buf[:16], out


def _join(head, msgs) -> bytes:
    return head + b"".join(struct.pack("<HB", len(p), k) + p for k, p in msgs)


def _first_data(msgs) -> int:
    return next(i for i, (k, _) in enumerate(msgs) if k == ord("D"))


def _msg_id(msgs, name, multi=0):
    return next(struct.unpack_from("<H", p, 1)[0] for k, p in msgs
                if k == ord("A") and p[0] == multi and p[3:].decode() == name)


def test_writer_log_and_real_sample(ulg):
    assert len(_same(ulg).data_list) >= 8
    assert len(_same(SAMPLE).data_list) >= 9


def _extras(msgs):
    """Every other message type of a data section, sprinkled through it."""
    i0 = _first_data(msgs)
    out = list(msgs[:i0])
    for j, m in enumerate(msgs[i0:]):
        out.append(m)
        if j % 97 == 5:
            out += [(ord("L"), b"6" + struct.pack("<Q", 1000 + j) + b"hello"),
                    (ord("C"), b"4" + struct.pack("<HQ", 7, 2000 + j) + b"tagged"),
                    (ord("P"), bytes([len("float MPC_X")]) + b"float MPC_X" + struct.pack("<f", j)),
                    (ord("O"), struct.pack("<H", 30 + j % 5)),
                    (ord("S"), SYNC),
                    (ord("I"), bytes([len("char[3] tag")]) + b"char[3] tag" + b"abc"),
                    (ord("M"), b"\x00" + bytes([len("char[2] mi")]) + b"char[2] mi" + b"xy"),
                    (ord("R"), struct.pack("<H", 200)),
                    (ord("X"), b"\x01\x02\x03\x04\x05")]
    return out


def _resubscribe(msgs):
    """Mid-log: vehicle_attitude's id given to a new subscription (pyulog drops the old one's data), a
    filtered topic's 'A' reusing input_rc's id, an 'A' with an unknown format."""
    att, rc = _msg_id(msgs, "vehicle_attitude"), _msg_id(msgs, "input_rc")
    i = _first_data(msgs) + (len(msgs) - _first_data(msgs)) // 2
    extra = [(ord("A"), struct.pack("<BH", 0, att) + b"vehicle_attitude"),
             (ord("A"), struct.pack("<BH", 3, rc) + b"vehicle_status"),
             (ord("A"), struct.pack("<BH", 0, 321) + b"no_such_format")]
    return msgs[:i] + extra + msgs[i:]


def _bad_data(msgs):
    """'D' messages one byte short and 10 bytes long of their format, and with an id nobody subscribed."""
    out = list(msgs)
    d = [i for i, (k, _) in enumerate(out) if k == ord("D")]
    for i in d[10::50]:
        out[i] = (ord("D"), out[i][1][:-1])
    for i in d[11::50]:
        out[i] = (ord("D"), out[i][1] + bytes(10))
    for i in d[12::50]:
        out[i] = (ord("D"), struct.pack("<H", 999) + out[i][1][2:])
    return out


def _cut_d(msgs):
    """A 'D' message too short for its id (pyulog stops there)."""
    out = list(msgs)
    out.insert(_first_data(out) + 40, (ord("D"), b"\x01"))
    return out


def _corrupt_header(msgs):
    """A type-0 message and garbage, then a sync sequence (pyulog resynchronises byte by byte, then on it)."""
    i = _first_data(msgs) + 60
    rng = np.random.default_rng(5)
    junk = rng.integers(0, 256, 301, dtype=np.uint8).tobytes()
    return msgs[:i] + [(0, b"\x00" * 4), (ord("X"), junk + SYNC + junk[:7])] + msgs[i:]


EDITS = {"extras": _extras, "resubscribe": _resubscribe, "bad_data": _bad_data, "cut_d": _cut_d,
         "corrupt_header": _corrupt_header}


@pytest.mark.parametrize("source", ["writer", "sample"])
@pytest.mark.parametrize("edit", list(EDITS))
def test_edited_logs(ulg, tmp_path, source, edit):
    head, msgs = _split((ulg if source == "writer" else SAMPLE).read_bytes())
    path = tmp_path / f"{edit}.ulg"
    path.write_bytes(_join(head, EDITS[edit](msgs)))
    log = _same(path)
    if edit == "extras":  # the stamps of P and O are the last data stamp before them
        assert log.changed_parameters and log.dropouts and log.logged_messages
    if edit in ("resubscribe", "bad_data", "corrupt_header"):
        assert log.file_corruption


@pytest.mark.parametrize("seed", range(6))
def test_flipped_bytes_and_cuts(ulg, tmp_path, seed):
    buf = bytearray(ulg.read_bytes())
    head, msgs = _split(bytes(buf))
    start = len(_join(head, msgs[:_first_data(msgs)]))
    rng = np.random.default_rng(seed)
    for i in rng.integers(start, len(buf), 3 * (seed + 1)):
        buf[i] ^= int(rng.integers(1, 256))
    path = tmp_path / "flipped.ulg"
    path.write_bytes(bytes(buf[: len(buf) - int(rng.integers(0, 5000))]))
    _same(path)


@pytest.mark.parametrize("on_boundary", [True, False])
def test_appended_data(ulg, tmp_path, on_boundary):
    """FLAG_BITS with 'data appended' and an offset: pyulog reads up to it, then from it."""
    head, msgs = _split(ulg.read_bytes())
    assert msgs[0][0] == ord("B")
    i = _first_data(msgs) + (len(msgs) - _first_data(msgs)) // 3
    offset = len(_join(head, msgs[:i])) + (0 if on_boundary else 7)
    flags = bytearray(msgs[0][1])
    flags[8] = 1  # incompat_flags[0]: data appended
    flags[16:24] = struct.pack("<Q", offset)
    path = tmp_path / "appended.ulg"
    path.write_bytes(_join(head, [(ord("B"), bytes(flags))] + msgs[1:]))
    _same(path)
