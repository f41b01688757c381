"""tlog writer and struct-of-arrays reader: round trips, pymavlink compatibility, damage."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flightlog.tlog import TlogError, read_tlog
from mavlink_bridge.tlog import TlogWriter

M = mavlink2


def _write_sample(target, n=200):
    mav = M.MAVLink(None, 1, 1)
    mav_gcs = M.MAVLink(None, 255, 190)
    mav_gcs.signing.secret_key = bytes(range(32))
    mav_gcs.signing.sign_outgoing = True
    w = TlogWriter(target)
    for i in range(n):
        t = i * 20_000
        for msg, m in ((M.MAVLink_attitude_message(i * 20, 0.01 * i, -0.02 * i, 3.0, 0.1, 0.2, 0.3), mav),
                       (M.MAVLink_attitude_quaternion_message(i * 20, 1, 0, 0, 0, 0, 0, 0, [0.5, 0.25, 0, 0]), mav),
                       (M.MAVLink_rc_channels_override_message(1, 1, 1000 + i, *([65535] * 7), *([0] * 10)),
                        mav_gcs)):
            w.write(t, msg.pack(m))
            m.seq = (m.seq + 1) & 0xFF
        if i % 50 == 0:
            w.write(t, M.MAVLink_statustext_message(4, f"event {i}".encode(), 0, 0).pack(mav))
    # a MAVLink 1 packet too
    mav1 = M.MAVLink(None, 3, 1)
    w.write(n * 20_000, M.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav1, force_mavlink1=True))
    w.close()


def test_round_trip_struct_of_arrays(tmp_path):
    path = tmp_path / "a.tlog"
    _write_sample(path)
    stats = {}
    log = read_tlog(path, stats=stats)
    assert stats == {"records": 604 + 1, "unknown": 0, "corrupt_bytes": 0, "truncated_tail": 0}
    att = log["ATTITUDE"]
    np.testing.assert_array_equal(att["time_boot_ms"], np.arange(200) * 20)
    np.testing.assert_allclose(att["roll"], np.float32(0.01 * np.arange(200)), rtol=0, atol=0)
    assert att["roll"].dtype == np.float32 and att["time_boot_ms"].dtype == np.uint32
    np.testing.assert_allclose(att["_time_s"], np.arange(200) * 0.02)
    assert set(att["_srcSystem"]) == {1} and set(att["_srcComponent"]) == {1}
    q = log["ATTITUDE_QUATERNION"]["repr_offset_q"]
    assert q.shape == (200, 4) and q[0].tolist() == [0.5, 0.25, 0.0, 0.0]
    ovr = log["RC_CHANNELS_OVERRIDE"]
    np.testing.assert_array_equal(ovr["chan1_raw"], 1000 + np.arange(200))
    assert set(ovr["_srcSystem"]) == {255} and set(ovr["chan9_raw"]) == {0}
    assert log["STATUSTEXT"]["text"].tolist() == ["event 0", "event 50", "event 100", "event 150"]
    assert log["HEARTBEAT"]["_srcSystem"].tolist() == [3]


def test_file_object_and_bytes_and_mavutil_agree(tmp_path):
    buf = io.BytesIO()
    _write_sample(buf, n=50)
    data = buf.getvalue()
    a = read_tlog(io.BytesIO(data))
    b = read_tlog(data)
    path = tmp_path / "b.tlog"
    path.write_bytes(data)
    m = mavutil.mavlink_connection(str(path), dialect="common")
    rolls, stamps = [], []
    for _ in range(10_000):
        msg = m.recv_match(type="ATTITUDE")
        if msg is None:
            break
        rolls.append(msg.roll)
        stamps.append(msg._timestamp)
    np.testing.assert_array_equal(a["ATTITUDE"]["roll"], np.float32(rolls))
    np.testing.assert_allclose(a["ATTITUDE"]["_time_s"], stamps)
    np.testing.assert_array_equal(a["ATTITUDE"]["roll"], b["ATTITUDE"]["roll"])


def test_truncated_tail_and_corrupt_middle(tmp_path):
    buf = io.BytesIO()
    _write_sample(buf, n=100)
    data = bytearray(buf.getvalue())
    full = read_tlog(bytes(data))
    # cut in the middle of the last record: everything before it survives
    stats = {}
    cut = read_tlog(bytes(data[:-5]), stats=stats)
    assert stats["truncated_tail"] > 0 and "HEARTBEAT" not in cut
    assert len(cut["ATTITUDE"]["roll"]) == 100
    # damage one byte of an ATTITUDE payload in the middle: that record is skipped, the rest kept
    first = 8 + 10  # stamp + v2 header of the first record
    data[first + 3] ^= 0xFF
    stats = {}
    dmg = read_tlog(bytes(data), stats=stats)
    assert stats["corrupt_bytes"] > 0
    assert len(dmg["ATTITUDE"]["roll"]) == 99
    assert len(dmg["ATTITUDE_QUATERNION"]["q1"]) == len(full["ATTITUDE_QUATERNION"]["q1"])


def test_unknown_ids_skipped_and_missing_file(tmp_path):
    unknown = bytearray(struct.pack(">Q", 5)) + bytes([0xFD, 2, 0, 0, 0, 1, 1, 0x39, 0x30, 0x00, 1, 2, 0, 0])
    good = struct.pack(">Q", 6) + M.MAVLink_heartbeat_message(4, 0, 0, 0, 3, 3).pack(M.MAVLink(None, 1, 1))
    stats = {}
    log = read_tlog(bytes(unknown) + good, stats=stats)
    assert stats["unknown"] == 1 and list(log) == ["HEARTBEAT"]
    with pytest.raises(TlogError):
        read_tlog(tmp_path / "nope.tlog")


def test_writer_flushes_within_its_interval(tmp_path):
    path = tmp_path / "f.tlog"
    w = TlogWriter(path, flush_interval_s=0.0)
    w.write(1, M.MAVLink_heartbeat_message(4, 0, 0, 0, 3, 3).pack(M.MAVLink(None, 1, 1)))
    assert path.stat().st_size == w.bytes > 0      # on disk before close
    w.close()
