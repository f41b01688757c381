"""The log layer's own rules against hand calculations: the grid (hold, interpolation, unwrapping,
anti-alias filter, gaps and segments), the channel map and calibration, CSV logs, the tlog clock map
and the choice of the vehicle."""

from __future__ import annotations

import numpy as np
import pytest

import flightlog
from flightlog import FlightRecord, LogFormatError, Signal, to_grid
from flightlog.channels import Calibration, ChannelCal, ChannelMap, normalise, parse_channels
from flightlog.csvlog import read_csv, write_csv
from flightlog.mavlink import from_messages


def _rec(**signals):
    rec = FlightRecord(meta={"format": "test"})
    for name, (t, v) in signals.items():
        rec.add(Signal.from_samples(name, t, v, f"test.{name}"))
    return rec


def test_hold_linear_and_angle_rules():
    t = np.arange(0, 10.0001, 0.02)
    ts = np.array([0.0, 1.005, 3.0])  # stick changes between grid points
    rec = _rec(roll_rad=(t, 0.1 * t), stick_roll=(ts, [0.0, 0.5, -0.25]),
               yaw_rad=(t, (0.9 * t + np.pi) % (2 * np.pi) - np.pi))
    g = to_grid(rec, ["roll_rad", "stick_roll", "yaw_rad"])
    assert g.dt_s == 0.02 and g.t_s[0] == 0.0 and g.n == t.size
    np.testing.assert_allclose(g["roll_rad"], 0.1 * g.t_s, atol=1e-12)
    # zero-order hold: the value in effect at each grid point (the 1.005 s change shows from 1.02 s on)
    expect = np.where(g.t_s < 1.005, 0.0, np.where(g.t_s < 3.0, 0.5, -0.25))
    np.testing.assert_array_equal(g["stick_roll"], expect)
    # the wrapped yaw comes out unwrapped and continuous
    np.testing.assert_allclose(g["yaw_rad"] - g["yaw_rad"][0], 0.9 * g.t_s, atol=1e-9)
    assert g.segments == [(0, t.size)]


def test_antialias_filter_before_decimating():
    """200 Hz data with a 60 Hz vibration: without the filter 60 Hz folds onto 10 Hz at a 50 Hz grid;
    with it the 2 Hz motion comes through within 1 % and the vibration is gone."""
    t = np.arange(0, 20, 0.005)
    motion = 0.2 * np.sin(2 * np.pi * 2.0 * t)
    rec = _rec(roll_rad=(t, motion + 0.05 * np.sin(2 * np.pi * 60.0 * t)))
    g = to_grid(rec, ["roll_rad"])
    assert g.report["roll_rad"]["antialias_hz"] == pytest.approx(20.0)
    inner = slice(100, -100)  # away from the filter's edge transients
    truth = 0.2 * np.sin(2 * np.pi * 2.0 * g.t_s)
    err = g["roll_rad"][inner] - truth[inner]
    assert np.max(np.abs(err)) < 0.01 * 0.2
    raw = np.interp(g.t_s, t, motion + 0.05 * np.sin(2 * np.pi * 60.0 * t)) - truth
    assert np.max(np.abs(raw[inner])) > 0.03  # what the filter prevents: the 10 Hz alias
    # at the grid's own rate nothing is filtered
    assert to_grid(_rec(roll_rad=(t[::4], motion[::4])), ["roll_rad"]).report["roll_rad"]["antialias_hz"] is None


def test_gaps_are_bridged_reported_or_split():
    t = np.arange(0, 30.0001, 0.02)
    short = (t < 10.0) | (t > 10.2)  # 0.2 s: bridged
    long_ = (t < 19.99) | (t > 21.99)  # 2 s (19.98 to 22.00): splits the record
    keep = short & long_
    rec = _rec(roll_rad=(t[keep], np.sin(t[keep])), stick_roll=(t[t < 15], np.zeros((t < 15).sum())))
    g = to_grid(rec, ["roll_rad", "stick_roll"])
    rep = g.report["roll_rad"]
    assert rep["gaps"] == 2 and rep["longest_gap_s"] == pytest.approx(2.02, abs=1e-9)
    assert rep["splits_s"] == [(pytest.approx(19.98), pytest.approx(22.0))]
    assert len(g.segments) == 2
    (a0, a1), (b0, b1) = sorted(g.segments)
    assert g.t_s[a1 - 1] == pytest.approx(19.98) and g.t_s[b0] == pytest.approx(22.0)
    assert not g.valid[(g.t_s > 19.99) & (g.t_s < 21.99)].any()
    longest = g.longest_segment()
    assert longest.n == a1 - a0 and longest.valid.all()
    # the stick stopped at 15 s: a held signal holds, it neither ends the span nor splits the record
    assert g.t_s[-1] == pytest.approx(30.0) and g.report["stick_roll"]["gaps"] == 0
    assert "2 segments" in g.gap_summary()


def test_grid_errors_name_the_problem():
    rec = _rec(roll_rad=(np.arange(0, 5, 0.02), np.zeros(250)))
    with pytest.raises(LogFormatError, match="no stick_roll"):
        to_grid(rec, ["roll_rad", "stick_roll"])
    with pytest.raises(LogFormatError, match="outside the data"):
        to_grid(rec, ["roll_rad"], window_s=(10, 20))
    with pytest.raises(LogFormatError, match="positive"):
        to_grid(rec, ["roll_rad"], dt_s=float("nan"))


def test_normalisation_with_a_log_calibration_by_hand():
    cal = ChannelCal(min_us=1100, trim_us=1520, max_us=1900, reversed=True)
    pwm = np.array([1100, 1310, 1520, 1710, 1900, 2100])
    # centred: each side scaled on its own, then mirrored
    expect = -np.array([-1.0, -210 / 420, 0.0, 190 / 380, 1.0, 1.0])
    np.testing.assert_allclose(normalise("roll", pwm, cal), expect)
    # collective: min -> 0, max -> 1, reversed mirrors 0 <-> 1
    np.testing.assert_allclose(normalise("collective", pwm, cal), 1 - np.array([0, 210, 420, 610, 800, 800]) / 800)
    # the defaults are the vehicle's convention, the same as sitl.sticks.pwm_to_sticks
    from sitl.params import load_params
    from sitl.sticks import pwm_to_sticks

    p = load_params()
    for us in (1000, 1234, 1500, 1777, 2000):
        ref = pwm_to_sticks({1: us, 3: us}, p)
        assert normalise("roll", us, ChannelCal()) == pytest.approx(ref["roll"])
        assert normalise("collective", us, ChannelCal()) == pytest.approx(ref["collective"])


def test_calibration_from_ardupilot_and_px4_parameters():
    ap = Calibration.from_log_params({"RC1_MIN": 1100, "RC1_MAX": 1900, "RC1_TRIM": 1520, "RC1_REVERSED": 1,
                                      "RC2_MIN": 1900, "RC2_MAX": 1100})
    assert (ap.of(1).min_us, ap.of(1).trim_us, ap.of(1).max_us, ap.of(1).reversed) == (1100, 1520, 1900, True)
    assert ap.of(2).min_us == 1000 and "not ordered" in ap.of(2).source  # nonsense is not applied
    assert ap.of(5).source.startswith("default")
    px4 = Calibration.from_log_params({"RC3_MIN": 990, "RC3_MAX": 2010, "RC3_TRIM": 990, "RC3_REV": -1})
    assert px4.of(3).reversed is True and px4.of(3).trim_us == 1500  # trim at the end stop: mid-way used


def test_channel_presets_and_errors():
    assert parse_channels("taer").as_tuple() == (2, 3, 1, 4)
    assert parse_channels("2,1,3,4") == ChannelMap(2, 1, 3, 4, origin="--channels")
    assert parse_channels(None) is None
    for bad, words in (("1,2,3", "R,P,C,Y"), ("1,1,3,4", "different"), ("0,2,3,4", "1..18"), ("mode3", "preset")):
        with pytest.raises(LogFormatError, match=words):
            parse_channels(bad)


def test_csv_round_trip_keeps_native_stamps(tmp_path):
    t1, t2 = np.arange(0, 2, 0.02), np.arange(0, 2, 0.1)
    rec = _rec(roll_rad=(t1, np.sin(t1)), stick_roll=(t2, np.cos(t2)))
    write_csv(rec, tmp_path / "a.csv")
    back = flightlog.read_log(tmp_path / "a.csv")
    assert back.meta["format"] == "csv"
    for name in ("roll_rad", "stick_roll"):
        np.testing.assert_array_equal(back[name].t_s, rec[name].t_s)
        np.testing.assert_array_equal(back[name].values, rec[name].values)


@pytest.mark.parametrize("text,words", [
    ("t,roll_rad\n0,1\n", "first column must be time_s"),
    ("time_s,rol_rad\n0,1\n", "unknown column"),
    ("time_s,roll_rad\n0,1\n0.02,x\n", "line 3, column roll_rad"),
    ("", "empty"),
])
def test_bad_csv_gets_a_named_reason(tmp_path, text, words):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(LogFormatError, match=words):
        read_csv(f) if text else flightlog.read_log(f)


def _tlog_dict(n=500, sysid=1, epoch=0.0, rate=1.0, jitter_s=0.0, seed=0):
    """A minimal tlog dict: vehicle ATTITUDE + HEARTBEAT from ``sysid``, overrides from a GCS (255)."""
    rng = np.random.default_rng(seed)
    boot = np.arange(n) * 0.02
    stamp = epoch + rate * boot + np.abs(rng.normal(0, jitter_s, n)) if jitter_s else epoch + rate * boot
    src = np.full(n, sysid, np.uint8)
    att = {"time_boot_ms": np.round(boot * 1e3).astype(np.uint32), "roll": 0.1 * np.sin(boot),
           "pitch": np.zeros(n), "yaw": np.zeros(n), "_time_s": stamp, "_srcSystem": src}
    hb = {"type": np.array([4]), "autopilot": np.array([0]), "base_mode": np.array([128]),
          "_time_s": stamp[:1], "_srcSystem": src[:1]}
    ovr = {f"chan{c}_raw": np.full(n, 1500) for c in range(1, 19)}
    ovr["chan1_raw"] = np.where(boot % 2 < 1, 1600, 1400)
    ovr.update(target_system=np.full(n, sysid), _time_s=stamp, _srcSystem=np.full(n, 255, np.uint8))
    return {"ATTITUDE": att, "HEARTBEAT": hb, "RC_CHANNELS_OVERRIDE": ovr}


def test_epoch_stamps_and_a_fast_vehicle_clock_map_onto_boot_time():
    """A ground station stamps in epoch us with latency jitter; a vehicle run at 4x has a clock rate of 1/4
    (wall s per vehicle s); one whose speed wanders is followed piece by piece."""
    base = _tlog_dict()
    for epoch, rate, jit in ((1.7e9, 1.0, 0.002), (1.7e9, 0.25, 0.0)):
        rec = from_messages(_tlog_dict(epoch=epoch, rate=rate, jitter_s=jit))
        assert rec.meta["clock_map"]["mean_rate"] == pytest.approx(rate, rel=1e-3)
        # the overrides land on the vehicle clock within the jitter
        ref = from_messages(base)["stick_roll"].t_s
        np.testing.assert_allclose(rec["stick_roll"].t_s, ref, atol=4 * jit + 1e-6)
    # a simulator under load: 3x, then 2x, then 3x again (wall clock against vehicle clock)
    d = _tlog_dict()
    boot = d["ATTITUDE"]["time_boot_ms"] / 1e3
    wall = np.where(boot < 3, boot / 3, np.where(boot < 6, 1 + (boot - 3) / 2, 2.5 + (boot - 6) / 3))
    for m in d.values():
        m["_time_s"] = 1.7e9 + np.interp(m["_time_s"], boot, wall)
    rec = from_messages(d)
    got = rec["stick_roll"].t_s
    # the map's points are the medians of 0.5 s bins: exact where the rate is steady, and across a change of
    # rate off by at most the change over half a bin (here (1/2 - 1/3) x 0.25 s of wall time, 0.05 s of boot)
    steady = (np.abs(ref - 3.0) > 0.5) & (np.abs(ref - 6.0) > 0.5)
    np.testing.assert_allclose(got[steady], ref[steady], atol=1e-6)
    np.testing.assert_allclose(got, ref, atol=0.055)


def test_the_vehicle_is_chosen_or_asked_for():
    a, b = _tlog_dict(sysid=1), _tlog_dict(sysid=2, seed=1)
    both = {k: {f: np.concatenate([a[k][f], b[k][f]]) for f in a[k]} for k in a}
    with pytest.raises(LogFormatError, match=r"2 vehicles \(system ids 1, 2\).*--sysid"):
        from_messages(both)
    for sid, ref in ((1, a), (2, b)):
        rec = from_messages(both, sysid=sid)
        np.testing.assert_array_equal(rec["roll_rad"].values, from_messages(ref)["roll_rad"].values)
        assert rec["stick_roll"].n == 500  # only the overrides addressed to this vehicle
    with pytest.raises(LogFormatError, match="no vehicle with that system id"):
        from_messages(both, sysid=7)
