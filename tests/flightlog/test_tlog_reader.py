"""flightlog.tlog.read_tlog (compiled record walk and CRC, bulk decode) against pymavlink's own tlog reader.

The log: a simulated flight of this vehicle (MAVLink 2, several message types, truncated payloads), plus
MAVLink 1 packets from another system, then damaged: single flipped bytes in 3 % of the records (header,
payload or CRC), garbage between records, and the last record cut short. The oracle is pymavlink's
``mavutil`` reader (``recv_match``): on the damaged log every message it decodes is in read_tlog's output
with equal fields, stamp and source; and read_tlog's output is exactly what pymavlink decodes from the
same log without the damaged records (so every record failing its CRC is absent, every other present).
The garbage has no 0xFD / 0xFE byte: a random magic before a random message id is read as a whole record
of an unknown message (skipped, as pymavlink does), which may swallow the real record after it.
"""

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v10 import common as mavlink1

from flightlog.tlog import read_tlog, tlog_records
from mavlink_bridge.headless import simulate


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tlog_reader")
    base = tmp / "base.tlog"
    simulate(None, None, tlog=str(base), stand="roll", duration_s=4.0)
    recs = tlog_records(base.read_bytes())
    v1 = mavlink1.MAVLink(None, srcSystem=7, srcComponent=3)
    t_end = recs[-1][0]
    for i in range(20):
        msg = (mavlink1.MAVLink_heartbeat_message(2, 3, 81, 0, 4, 3) if i % 2 else
               mavlink1.MAVLink_attitude_message(1000 * i, 0.01 * i, -0.02 * i, 0.5, 0.1, 0.2, 0.3))
        recs.insert(len(recs) * (i + 1) // 22, (t_end - 1000 * (20 - i), msg.pack(v1)))
    rng = np.random.default_rng(11)
    damaged = set(rng.choice(np.arange(1, len(recs) - 5), size=len(recs) * 3 // 100, replace=False).tolist())
    garbage_after = set(rng.choice(np.arange(len(recs) - 5), size=10, replace=False).tolist())
    bad, good = bytearray(), bytearray()
    for i, (stamp, pkt) in enumerate(recs):
        rec = stamp.to_bytes(8, "big") + pkt
        if i in damaged:
            b = bytearray(rec)
            b[8 + int(rng.integers(1, len(pkt)))] ^= int(rng.integers(1, 256))
            bad += b
        else:
            bad += rec
            if i < len(recs) - 1:
                good += rec
        if i in garbage_after:
            bad += rng.integers(0, 0xFD, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
    bad = bad[:-5]  # the last record cut
    paths = {"damaged": tmp / "damaged.tlog", "undamaged": tmp / "undamaged.tlog"}
    paths["damaged"].write_bytes(bytes(bad))
    paths["undamaged"].write_bytes(bytes(good))
    return paths, len(damaged)


def _pymavlink(path, monkeypatch):
    monkeypatch.setenv("MAVLINK20", "1")
    m = mavutil.mavlink_connection(str(path), dialect="common")
    out = {}
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        if msg.get_type() != "BAD_DATA" and not msg.get_type().startswith("UNKNOWN_"):  # ids not in common
            out.setdefault(msg.get_type(), []).append(msg)
    return out


def _rows(cols, i):
    return {k: v[i] for k, v in cols.items()}


def _equal(msg, row):
    if row["_srcSystem"] != msg.get_srcSystem() or row["_srcComponent"] != msg.get_srcComponent():
        return False
    if abs(row["_time_s"] - msg._timestamp) > 1e-6:
        return False
    for f in msg.get_fieldnames():
        a, b = np.asarray(getattr(msg, f)), np.asarray(row[f])
        if a.dtype.kind in "SU" or b.dtype.kind in "SU":
            if str(getattr(msg, f)) != str(row[f]):
                return False
        elif not np.array_equal(a.astype(b.dtype), b, equal_nan=True):
            return False
    return True


def test_matches_pymavlink_on_a_damaged_log(logs, monkeypatch):
    paths, n_damaged = logs
    stats = {}
    ours = read_tlog(paths["damaged"], stats=stats)
    assert stats["corrupt_bytes"] > 0 and stats["truncated_tail"] > 0 and n_damaged > 10
    assert {"ATTITUDE", "HEARTBEAT", "RC_CHANNELS", "HIGHRES_IMU", "LOCAL_POSITION_NED"} <= set(ours)
    assert 7 in ours["HEARTBEAT"]["_srcSystem"] and 7 in ours["ATTITUDE"]["_srcSystem"]  # the MAVLink 1 packets

    # everything pymavlink decodes from the damaged log is in ours, equal
    theirs = _pymavlink(paths["damaged"], monkeypatch)
    assert sum(map(len, theirs.values())) > 1000
    for name, msgs in theirs.items():
        cols = ours[name]
        n = len(cols["_time_s"])
        j = 0
        for msg in msgs:  # in file order: each is a later row of ours
            while j < n and not _equal(msg, _rows(cols, j)):
                j += 1
            assert j < n, f"{name} at {msg._timestamp} decoded by pymavlink is not in read_tlog's output"
            j += 1

    # ours is exactly what pymavlink decodes from the log without the damaged records
    expect = _pymavlink(paths["undamaged"], monkeypatch)
    assert set(ours) == set(expect)
    for name, msgs in expect.items():
        cols = ours[name]
        assert len(cols["_time_s"]) == len(msgs), name
        for i, msg in enumerate(msgs):
            assert _equal(msg, _rows(cols, i)), (name, i)
    assert stats["records"] - stats["unknown"] == sum(map(len, expect.values()))


def test_bytes_file_and_path_agree(logs):
    paths, _ = logs
    data = paths["damaged"].read_bytes()
    a, b = read_tlog(paths["damaged"]), read_tlog(data)
    assert list(a) == list(b)
    for name in a:
        for f in a[name]:
            assert a[name][f].dtype == b[name][f].dtype
            np.testing.assert_array_equal(a[name][f], b[name][f])
