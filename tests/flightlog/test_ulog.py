"""The ULog reader against ULogs written by PX4's published format from one simulated flight, and a real PX4 log.

Quantisation: every value the writer stores is float32 (the source's floats are float32: exact),
except the attitude, stored as a float32 quaternion (Euler angles back within 1e-6 rad), and
input_rc / actuator_outputs PWM (integer: exact). Stamps are integer us.
"""

from pathlib import Path

import numpy as np
import pytest
from dataflash_writer import assert_sticks_match, flight, values_at  # noqa: F401 (flight: the shared fixture)
from ulog_writer import MANUAL_CONTROL_LEGACY, SAMPLE_LAG_US, ulog_params, ulog_topics, write_ulog

import flightlog
from flightlog import LogFormatError
from flightlog.ulog import read_ulog

SAMPLE = Path(__file__).parent / "data" / "px4_sample_log_small_cut.ulg"


@pytest.fixture(scope="module")
def ulg(flight, tmp_path_factory):
    _, rec, _ = flight
    path = tmp_path_factory.mktemp("ulog") / "flight.ulg"
    write_ulog(path, ulog_topics(rec, second_instance=True), ulog_params())
    return path


def test_round_trip(flight, ulg):
    _, src, _ = flight
    rec = flightlog.read_log(ulg)
    assert rec.meta["format"] == "ulog" and rec.meta["input"] == "input_rc"
    for name in src.names():
        if name == "armed":
            continue
        s = rec[name]
        np.testing.assert_allclose(s.values, values_at(src[name], s.t_s), rtol=0, atol=1e-6 if "rad" in name else 1e-9,
                                   err_msg=name)
    # timestamp_sample is the stamp where the topic has it (timestamp = it + 1 ms here)
    assert rec["roll_rad"].stamp_source == "vehicle_attitude.timestamp_sample"
    assert rec["stick_roll"].n == src["stick_roll"].n and rec["armed"].values[0] == 1.0
    # instance 0 of vehicle_attitude (instance 1 holds roll = pi) and of actuator_outputs
    assert np.max(np.abs(rec["roll_rad"].values)) < 1.0
    assert any("vehicle_attitude[1]" in n for n in rec.meta["notes"])
    assert rec.meta["messages"]["vehicle_attitude"]["rate_hz"] == pytest.approx(50.0)
    out = read_ulog(ulg, input="actuator_outputs")  # outputs = PWM + 10 us, default 1000/1500/2000 cal
    r = out["stick_roll"]
    np.testing.assert_allclose(r.values, values_at(src["stick_roll"], r.t_s) + 10 / 500, atol=1e-9)


@pytest.mark.parametrize("legacy", [False, True], ids=["v1.14", "legacy_xyzr"])
def test_manual_control_conventions(flight, tmp_path, legacy):
    _, src, _ = flight
    path = tmp_path / "mc.ulg"
    write_ulog(path, ulog_topics(src, legacy_manual=legacy), ulog_params(),
               formats={"manual_control_setpoint": MANUAL_CONTROL_LEGACY} if legacy else None)
    rec = read_ulog(path, input="manual_control_setpoint")
    assert_sticks_match(rec, src, atol=1e-7)
    assert rec["stick_pitch"].source == ("manual_control_setpoint.x" if legacy else "manual_control_setpoint.pitch")


def _tiny(path, rc_values=None, mc=None, params=None):
    n = 4
    t = np.arange(n, dtype=np.int64) * 20_000 + 2_000_000
    topics = {("vehicle_attitude", 0): {"timestamp": t, "timestamp_sample": t,
                                        "q": np.tile([np.cos(0.05), np.sin(0.05), 0.0, 0.0], (n, 1))}}
    if rc_values is not None:
        vals = np.full((n, 18), 1500)
        for ch, v in rc_values.items():
            vals[:, ch - 1] = v
        topics[("input_rc", 0)] = {"timestamp": t, "values": vals, "channel_count": np.full(n, 18)}
    if mc is not None:
        topics[("manual_control_setpoint", 0)] = dict(mc, timestamp=t, timestamp_sample=t)
    write_ulog(path, topics, params or {})


def test_calibration_and_conventions_by_hand(tmp_path):
    path = tmp_path / "cal.ulg"
    params = {"RC1_MIN": 1100.0, "RC1_TRIM": 1520.0, "RC1_MAX": 1900.0, "RC1_REV": -1.0,
              "RC3_MIN": 1100.0, "RC3_TRIM": 1100.0, "RC3_MAX": 1900.0, "RC3_REV": 1.0}
    _tiny(path, rc_values={1: [1100, 1310, 1710, 1900], 3: [1100, 1300, 1700, 2000]}, params=params,
          mc={"roll": [0.5] * 4, "pitch": [0.5] * 4, "yaw": [-0.25] * 4, "throttle": [-1.0, 0.0, 0.5, 1.0]})
    rec = read_ulog(path)
    # reversed: (1310 - 1520) / 420 = -0.5 -> +0.5, (1710 - 1520) / 380 = 0.5 -> -0.5
    np.testing.assert_allclose(rec["stick_roll"].values, [1.0, 0.5, -0.5, -1.0], atol=1e-12)
    np.testing.assert_allclose(rec["stick_collective"].values, [0.0, 0.25, 0.75, 1.0], atol=1e-12)
    assert rec.meta["calibration"]["roll"]["reversed"] is True
    # q = (cos 0.05, sin 0.05, 0, 0): roll 0.1 rad
    np.testing.assert_allclose(rec["roll_rad"].values, 0.1, atol=1e-7)
    mc = read_ulog(path, input="manual_control_setpoint")
    # PX4 pitch +0.5 = stick forward (nose down) -> record -0.5; throttle -1..1 -> collective 0..1
    np.testing.assert_allclose(mc["stick_pitch"].values, -0.5)
    np.testing.assert_allclose(mc["stick_collective"].values, [0.0, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(mc["stick_yaw"].values, -0.25)


def test_rc_map(flight, tmp_path):
    _, src, _ = flight
    chans = (4, 3, 2, 1)
    path = tmp_path / "map.ulg"
    write_ulog(path, ulog_topics(src, channels=chans), ulog_params(channels=chans))
    rec = read_ulog(path)
    assert rec.meta["channels"]["roll"] == 4 and "RC_MAP" in rec.meta["channels"]["origin"]
    assert_sticks_match(rec, src, atol=1e-12)
    # RC_MAP_* = 0 (unassigned): the default map
    p = ulog_params(channels=chans)
    p.update(RC_MAP_ROLL=0)
    write_ulog(path, ulog_topics(src, channels=chans), p)
    assert read_ulog(path).meta["channels"]["origin"] == "default"


def test_input_errors(tmp_path):
    path = tmp_path / "noinput.ulg"
    _tiny(path)
    rec = read_ulog(path)
    assert rec.meta["input"] is None and "input_rc: not in the log" in rec.meta["input_tried"]
    with pytest.raises(LogFormatError, match="input_rc: not in the log"):
        read_ulog(path, input="input_rc")
    with pytest.raises(LogFormatError, match="one of input_rc"):
        read_ulog(path, input="RCIN")


@pytest.mark.parametrize("how,match", [("empty", "empty"), ("garbage", "not a ULog"), ("dataflash", "not a ULog"),
                                       ("header_cut", "header cut short|cannot be read"),
                                       ("incompat_flag", "Unknown incompatible flag"),
                                       ("definitions_only", "none of the topics")])
def test_damaged_files_name_the_problem(ulg, tmp_path, how, match):
    good = ulg.read_bytes()
    bad = {"empty": b"", "garbage": np.random.default_rng(3).integers(0, 256, 5000, dtype=np.uint8).tobytes(),
           "dataflash": b"\xa3\x95\x80" + good[3:], "header_cut": good[:12],
           "incompat_flag": good[:16 + 3 + 8] + b"\x02" + good[16 + 3 + 9:],
           "definitions_only": good[:_definitions_end(good)]}[how]
    path = tmp_path / f"{how}.ulg"
    path.write_bytes(bad)
    with pytest.raises(LogFormatError, match=match):
        read_ulog(path)


def _definitions_end(buf: bytes) -> int:
    """Offset of the first 'A' message (walking the message headers from the end of the file header)."""
    ofs = 16
    while ofs + 3 <= len(buf):
        size, kind = int.from_bytes(buf[ofs:ofs + 2], "little"), buf[ofs + 2]
        if kind == ord("A"):
            return ofs
        ofs += 3 + size
    return len(buf)


def test_truncated_mid_data_reads_what_is_whole(flight, ulg, tmp_path):
    _, src, _ = flight
    good = ulg.read_bytes()
    path = tmp_path / "cut.ulg"
    path.write_bytes(good[: len(good) // 2 + 5])
    rec = read_ulog(path)
    s = rec["roll_rad"]
    assert 0.3 * src["roll_rad"].n < s.n < src["roll_rad"].n
    np.testing.assert_allclose(s.values, values_at(src["roll_rad"], s.t_s), atol=1e-6)


def test_real_px4_sample():
    """pyulog's own sample_log_small.ulg (a real PX4 log, cut to 280 kB): older PX4 topic layouts."""
    assert SAMPLE.stat().st_size < 300_000
    rec = flightlog.read_log(SAMPLE)
    assert rec.meta["format"] == "ulog"
    for name in ("roll_rad", "p_B_rad_s", "accel_z_B_m_s2", "gyro_x_B_rad_s", "z_I_m"):
        assert rec[name].n > 100, name
    # at rest on the bench: about -1 g on z, small angles
    assert -10.5 < np.median(rec["accel_z_B_m_s2"].values) < -9.0
    assert np.max(np.abs(rec["roll_rad"].values)) < 0.2
    assert rec["p_B_rad_s"].rate_hz() > 150 and rec["roll_rad"].stamp_source == "vehicle_attitude.timestamp"
    mc = read_ulog(SAMPLE, input="manual_control_setpoint")
    assert mc["stick_pitch"].source == "manual_control_setpoint.x"
    assert any("actuator_outputs[1]" in n for n in rec.meta["notes"])


def test_sample_lag_is_not_used_as_stamp(flight, ulg):
    _, src, _ = flight
    rec = read_ulog(ulg)
    assert rec["roll_rad"].t_s[0] == pytest.approx(src["roll_rad"].t_s[0], abs=1e-6)
    assert SAMPLE_LAG_US == 1000
