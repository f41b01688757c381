"""The DataFlash reader against logs written by the format's own rules from one simulated flight.

Quantisation of what the writer stores (and so the tolerances): ATT Roll/Pitch/Yaw as int16 /
uint16 centidegrees (0.005 deg = 8.7e-5 rad); RATE in float32 deg/s; IMU float32 (the source is
float32: exact); POS Lat/Lng as int32 1e-7 deg (1.1 cm), altitudes float32; RCIN/RCOU integer us
(the source's PWM is integer: exact); TimeUS integer us.
"""

import numpy as np
import pytest
from dataflash_writer import (  # noqa: F401 (flight: the shared fixture)
    ATT_FLOAT,
    HOME,
    assert_sticks_match,
    dataflash_messages,
    dataflash_params,
    flight,
    values_at,
    write_dataflash,
)

import flightlog
from flightlog import ChannelMap, LogFormatError
from flightlog.dataflash import read_dataflash

CENTIDEG_RAD = np.radians(0.005) + 1e-12


@pytest.fixture(scope="module")
def logs(flight, tmp_path_factory):
    _, rec, _ = flight
    d = tmp_path_factory.mktemp("df")
    msgs = dataflash_messages(rec, imu_instances=3)
    out = {"bin": d / "flight.bin", "log": d / "flight.log"}
    write_dataflash(out["bin"], msgs, dataflash_params())
    write_dataflash(out["log"], msgs, dataflash_params(), text=True)
    return out


def test_binary_round_trip_within_quantisation(flight, logs):
    _, src, _ = flight
    rec = flightlog.read_log(logs["bin"])
    assert rec.meta["format"] == "dataflash" and rec.meta["input"] == "RCIN"
    tol = {"roll_rad": CENTIDEG_RAD, "pitch_rad": CENTIDEG_RAD, "yaw_rad": CENTIDEG_RAD}
    for name in ("roll_rad", "pitch_rad", "p_B_rad_s", "q_B_rad_s", "r_B_rad_s", "accel_x_B_m_s2",
                 "accel_z_B_m_s2", "gyro_y_B_rad_s", "z_I_m", "stick_roll", "stick_pitch", "stick_collective",
                 "stick_yaw"):
        s = rec[name]
        want = values_at(src[name], s.t_s)
        np.testing.assert_allclose(s.values, want, rtol=1e-6, atol=tol.get(name, 1e-7), err_msg=name)
    yaw = rec["yaw_rad"]
    err = np.angle(np.exp(1j * (yaw.values - values_at(src["yaw_rad"], yaw.t_s))))
    assert np.max(np.abs(err)) <= CENTIDEG_RAD and yaw.values.min() >= -np.pi and yaw.values.max() < np.pi
    # ATT at 50 Hz, POS at 10 Hz (every 5th source sample), RCIN every frame
    assert rec["roll_rad"].rate_hz() == pytest.approx(50.0) and rec["x_I_m"].rate_hz() == pytest.approx(10.0)
    assert rec["stick_roll"].n == src["stick_roll"].n
    # POS: north / east about the first fix, within the 1e-7 deg (1.1 cm) of the int32 fields
    for name in ("x_I_m", "y_I_m"):
        s = rec[name]
        want = values_at(src[name], s.t_s) - values_at(src[name], s.t_s[:1])
        np.testing.assert_allclose(s.values, want, atol=0.012, err_msg=name)
    assert rec["roll_rad"].source == "ATT.Roll" and rec["p_B_rad_s"].source == "RATE.R"
    assert rec["x_I_m"].source == "POS.Lat" and rec["armed"].values[0] == 1.0
    assert rec.meta["messages"]["IMU"]["count"] == 3 * rec["accel_x_B_m_s2"].n


def test_text_form_agrees_with_binary(logs):
    b, t = read_dataflash(logs["bin"]), read_dataflash(logs["log"])
    assert t.meta["form"] == "text" and b.meta["form"] == "binary"
    assert b.names() == t.names()
    for name in b.names():
        np.testing.assert_array_equal(b[name].t_s, t[name].t_s, err_msg=name)
        np.testing.assert_allclose(b[name].values, t[name].values, rtol=1e-6, atol=1e-9, err_msg=name)
    assert b.meta["calibration"] == t.meta["calibration"]


def _one_shot_log(path, pwm_ch1, pwm_ch3, params, text=False, formats=None, att_deg=(12.34, -5.0, 350.0)):
    n = len(pwm_ch1)
    t = np.arange(n, dtype=np.int64) * 20_000 + 1_000_000
    rc = {"TimeUS": t, **{f"C{c}": np.full(n, 1500) for c in range(1, 15)}, "C1": pwm_ch1, "C3": pwm_ch3}
    msgs = {"RCIN": rc, "ATT": {"TimeUS": t, "Roll": np.full(n, att_deg[0]), "Pitch": np.full(n, att_deg[1]),
                                "Yaw": np.full(n, att_deg[2])},
            "RATE": {"TimeUS": t, "R": np.full(n, 90.0), "P": np.full(n, -45.0), "Y": np.full(n, 1.0)}}
    write_dataflash(path, msgs, params, text=text, formats=formats)


@pytest.mark.parametrize("text", [False, True], ids=["bin", "log"])
def test_units_and_calibration_by_hand(tmp_path, text):
    """RC1 MIN 1100 / TRIM 1520 / MAX 1900, REVERSED 1: each side of trim scales on its own, then mirrored."""
    pwm = [1100, 1310, 1520, 1710, 1900, 2050]
    params = {"RC1_MIN": 1100, "RC1_TRIM": 1520, "RC1_MAX": 1900, "RC1_REVERSED": 1,
              "RC3_MIN": 1100, "RC3_TRIM": 1100, "RC3_MAX": 1900, "RC3_REVERSED": 0}
    path = tmp_path / ("cal.log" if text else "cal.bin")
    _one_shot_log(path, pwm, [1100, 1300, 1500, 1700, 1900, 1000], params, text=text)
    rec = read_dataflash(path)
    # (1310 - 1520) / (1520 - 1100) = -0.5 -> reversed +0.5; (1710 - 1520) / (1900 - 1520) = 0.5 -> -0.5; 2050 clamps
    np.testing.assert_allclose(rec["stick_roll"].values, [1.0, 0.5, 0.0, -0.5, -1.0, -1.0], atol=1e-12)
    # collective (1300 - 1100) / 800 = 0.25; below MIN clamps to 0
    np.testing.assert_allclose(rec["stick_collective"].values, [0.0, 0.25, 0.5, 0.75, 1.0, 0.0], atol=1e-12)
    cal = rec.meta["calibration"]["roll"]
    assert (cal["min_us"], cal["trim_us"], cal["max_us"], cal["reversed"]) == (1100, 1520, 1900, True)
    # 12.34 deg = 0.2153736 rad; 350 deg -> -10 deg = -0.1745329 rad; 90 deg/s = 1.5707963 rad/s
    np.testing.assert_allclose(rec["roll_rad"].values, 0.2153736, atol=1e-7)
    np.testing.assert_allclose(rec["yaw_rad"].values, -0.1745329, atol=1e-7)
    np.testing.assert_allclose(rec["p_B_rad_s"].values, 1.5707963, atol=1e-7)
    np.testing.assert_allclose(rec["q_B_rad_s"].values, -0.7853982, atol=1e-7)
    assert rec["stick_roll"].t_s[0] == 1.0  # TimeUS 1 000 000 -> 1 s


def test_float_att_format(tmp_path):
    """ATT logged as float degrees (ArduPilot 4.5+) reads the same way, without the centidegree step."""
    path = tmp_path / "att_float.bin"
    _one_shot_log(path, [1500] * 3, [1500] * 3, {}, formats={"ATT": ATT_FLOAT}, att_deg=(12.345678, 0.0, 0.0))
    np.testing.assert_allclose(read_dataflash(path)["roll_rad"].values, np.radians(np.float32(12.345678)),
                               rtol=1e-7)


def test_rcmap_and_explicit_channels(flight, tmp_path):
    _, src, _ = flight
    chans = (2, 3, 1, 4)  # roll on 2, pitch on 3, collective on 1
    path = tmp_path / "rcmap.bin"
    write_dataflash(path, dataflash_messages(src, channels=chans), dataflash_params(channels=chans))
    rec = read_dataflash(path)
    assert rec.meta["channels"]["roll"] == 2 and "RCMAP" in rec.meta["channels"]["origin"]
    assert_sticks_match(rec, src, atol=1e-12)
    # an explicit map wins over RCMAP: channel 1 (the collective's PWM) read as roll, centred on 1500
    rec2 = read_dataflash(path, channels=ChannelMap(1, 2, 3, 4, origin="--channels"))
    coll_pwm = 1000 + 1000 * values_at(src["stick_collective"], rec2["stick_roll"].t_s)
    np.testing.assert_allclose(rec2["stick_roll"].values, (coll_pwm - 1500) / 500, atol=1e-9)
    # without RCMAP the model's [sticks] channels (1..4) apply
    path3 = tmp_path / "normap.bin"
    write_dataflash(path3, dataflash_messages(src), dataflash_params(rcmap=False))
    assert read_dataflash(path3).meta["channels"]["origin"] == "default"


def test_instances_xkf1_and_rcou(flight, tmp_path):
    _, src, _ = flight
    path = tmp_path / "inst.bin"
    write_dataflash(path, dataflash_messages(src, xkf1=True, imu_instances=3), dataflash_params())
    rec = read_dataflash(path)
    s = rec["accel_z_B_m_s2"]  # instances 1 and 2 carry +100 and +200
    np.testing.assert_array_equal(s.values, values_at(src["accel_z_B_m_s2"], s.t_s))
    x = rec["x_I_m"]  # XKF1 preferred over POS, core 0 (core 1 carries +50 m)
    assert x.source == "XKF1.PN"
    np.testing.assert_array_equal(x.values, values_at(src["x_I_m"], x.t_s).astype(np.float32))
    assert any("IMU.I == 0" in n for n in rec.meta["notes"])
    out = read_dataflash(path, input="RCOU")  # RCOU carries the PWM + 10 us
    assert out.meta["input"] == "RCOU"
    r = out["stick_roll"]
    np.testing.assert_allclose(r.values, values_at(src["stick_roll"], r.t_s) + 10 / 500, atol=1e-9)


def test_height_from_ctun_without_position(flight, tmp_path):
    """No XKF1/NKF1 and no POS: the height alone from CTUN.Alt (down = -Alt), named in the notes; with POS,
    POS wins and CTUN is not used."""
    _, src, _ = flight
    path = tmp_path / "ctun.bin"
    write_dataflash(path, dataflash_messages(src, pos=False, ctun=True), dataflash_params())
    rec = read_dataflash(path)
    z = rec["z_I_m"]
    assert z.source == "CTUN.Alt" and "x_I_m" not in rec
    np.testing.assert_array_equal(z.values, values_at(src["z_I_m"], z.t_s).astype(np.float32))
    assert any("CTUN.Alt" in n for n in rec.meta["notes"])
    both = tmp_path / "both.bin"
    write_dataflash(both, dataflash_messages(src, ctun=True), dataflash_params())
    assert read_dataflash(both)["z_I_m"].source == "POS.RelHomeAlt"


def test_input_choice_errors(tmp_path):
    path = tmp_path / "noout.bin"
    _one_shot_log(path, [1500] * 3, [1500] * 3, {})
    with pytest.raises(LogFormatError, match="RCOU: not in the log"):
        read_dataflash(path, input="RCOU")
    with pytest.raises(LogFormatError, match="one of RCIN, RCOU"):
        read_dataflash(path, input="SERVO")


def _damage(good: bytes, how: str) -> bytes:
    rng = np.random.default_rng(7)
    if how == "empty":
        return b""
    if how == "garbage":
        return rng.integers(0, 256, 20_000, dtype=np.uint8).tobytes()
    if how == "wrong_magic":
        return b"ULog\x01\x12\x35\x01" + good[8:]
    if how == "preamble_only":
        return good[:300]
    if how == "bad_fmt_length":  # ATT's FMT claims one byte more than its format needs
        i = good.index(b"ATT\x00QccccCCCCB")
        return good[:i - 1] + bytes((good[i - 1] + 1,)) + good[i:]
    if how == "truncated":
        return good[: len(good) // 2 + 7]
    if how == "garbage_inside":
        mid = len(good) // 2
        return good[:mid] + rng.integers(0, 256, 600, dtype=np.uint8).tobytes() + good[mid:]
    raise AssertionError(how)


@pytest.mark.parametrize("how,match", [("empty", "empty"), ("garbage", "not a DataFlash log"),
                                       ("wrong_magic", "not a DataFlash log"),
                                       ("preamble_only", "no DataFlash records"),
                                       ("bad_fmt_length", "ATT: its FMT says")])
def test_damaged_files_name_the_problem(logs, tmp_path, how, match):
    path = tmp_path / f"{how}.bin"
    path.write_bytes(_damage(logs["bin"].read_bytes(), how))
    with pytest.raises(LogFormatError, match=match) as exc:
        read_dataflash(path)
    assert str(path) in str(exc.value) or how == "empty"


@pytest.mark.parametrize("how", ["truncated", "garbage_inside"])
def test_damaged_but_readable(logs, flight, tmp_path, how):
    """A log cut mid-record or with garbage inside reads what is whole, and says what it skipped."""
    _, src, _ = flight
    path = tmp_path / f"{how}.bin"
    path.write_bytes(_damage(logs["bin"].read_bytes(), how))
    rec = read_dataflash(path)
    s = rec["roll_rad"]
    assert 0.4 * src["roll_rad"].n < s.n <= src["roll_rad"].n
    np.testing.assert_allclose(s.values, values_at(src["roll_rad"], s.t_s), atol=CENTIDEG_RAD)
    if how == "garbage_inside":
        assert any("DFReader reported" in n for n in rec.meta["notes"])


def test_missing_and_directory(tmp_path):
    with pytest.raises(LogFormatError, match="no such file"):
        read_dataflash(tmp_path / "nope.bin")
    with pytest.raises(LogFormatError, match="is a directory"):
        read_dataflash(tmp_path)


def test_home_about_first_fix(logs):
    rec = read_dataflash(logs["bin"])
    assert f"({HOME[0]:.7f}" in " ".join(rec.meta["notes"]) or "first fix" in " ".join(rec.meta["notes"])
    assert rec["x_I_m"].values[0] == 0.0 and rec["y_I_m"].values[0] == 0.0
