"""The closed loop's actuator commands as the identification input (flightlog.actuators).

Oracles: hand calculations of ArduPilot's mixer and this project's linkage; the parameter file's
inertia for a closed-loop flight of the vehicle's own stabiliser; the sticks themselves for an
open-loop flight (the commands are the sticks' own, so the sticks stay the input)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.closed_loop import stabilised_flight
from flightlog import read_log
from flightlog.mavlink import from_messages
from flightlog.record import LogFormatError
from flightlog.tlog import read_tlog
from sitl.params import load_params
from sysid.identify import identify_log
from tests.flightlog.dataflash_writer import dataflash_params, write_dataflash

HELI = {"H_SW_TYPE": 3, "H_SW_H3_PHANG": 0, "H_SW_COL_DIR": 0, "H_CYC_MAX": 2500, "H_COL_MIN": 1460,
        "H_COL_MAX": 1787, "H_COL_ANG_MIN": -2, "H_COL_ANG_MAX": 12, "H_COL_ZERO_THRST": 0, "H_COL2YAW": 0,
        "H_TAIL_TYPE": 0, "SERVO1_FUNCTION": 33, "SERVO2_FUNCTION": 34, "SERVO3_FUNCTION": 35,
        "SERVO4_FUNCTION": 36, "SERVO8_FUNCTION": 31, "FRAME_CLASS": 6}


def _tradheli_log(path, heli=True):
    t_us = np.arange(0, 10_000_000, 10_000)                  # 10 s at 100 Hz
    n = t_us.size
    rout = 0.3 * np.sin(2 * np.pi * 1.0 * t_us * 1e-6)
    rate = {"TimeUS": t_us, "ROut": rout, "POut": np.full(n, -0.1), "AOut": np.full(n, 0.5),
            "YOut": np.full(n, 0.2)}
    for c in ("RDes", "R", "PDes", "P", "YDes", "Y", "ADes", "A"):
        rate[c] = np.zeros(n)
    rcin = {"TimeUS": t_us[::10], **{f"C{c}": np.full(t_us[::10].size, 1500.0) for c in range(1, 15)}}
    att = {"TimeUS": t_us, "Roll": np.zeros(n), "Pitch": np.zeros(n), "Yaw": np.zeros(n), "DesRoll": np.zeros(n)}
    params = dict(dataflash_params(), **(HELI if heli else {}))
    write_dataflash(path, {"RATE": rate, "RCIN": rcin, "ATT": att}, params)
    return t_us * 1e-6, rout


def test_tradheli_mixer_commands_are_the_input(tmp_path):
    t, rout = _tradheli_log(tmp_path / "heli.bin")
    rec = read_log(tmp_path / "heli.bin")
    assert rec.meta["input"] == "RATE" and rec.meta["input_kind"] == "servo_outputs"
    assert "closed loop stood between" in rec.meta["input_reason"]
    p = load_params()
    # roll: r -> 450 r us of servo travel at 2.4e-5 m/us = 0.0108 r m; the model's full stick is 6 mm
    assert np.allclose(rec["stick_roll"].values, rout * 450 * 2.4e-5 / p["sticks.cyclic_max_m"], atol=1e-6)
    assert np.allclose(rec["stick_pitch"].values, -0.1 * 450 * 2.4e-5 / p["sticks.cyclic_max_m"], atol=1e-6)
    # collective 0.5: swash at 1460 + 163.5 us -> 5.0 deg; the model's stick spans 0-12 deg
    d_o = -2 + 163.5 * 14 / 327
    lo, hi = p["sticks.collective_min_deg"], p["sticks.collective_max_deg"]
    assert np.allclose(rec["stick_collective"].values, (d_o - lo) / (hi - lo), atol=1e-6)
    # yaw 0.2 (H_COL2YAW 0): tail servo 1600 us -> 10 deg, net of the model's revo mix, over its 15 deg throw
    from sitl.params import derived
    revo = derived(p)["revo_mix_deg_per_deg"]
    assert np.allclose(rec["stick_yaw"].values, (10.0 - revo * d_o) / p["sticks.yaw_max_deg"], atol=1e-6)
    # the sticks stay available on request, and then the log is read as the pilot's
    sticks = read_log(tmp_path / "heli.bin", input="RCIN")
    assert sticks.meta["input"] == "RCIN" and sticks.meta["input_kind"] == "sticks"
    assert np.allclose(sticks["stick_roll"].values, 0.0)


def test_a_log_without_a_swashplate_keeps_its_sticks(tmp_path):
    _tradheli_log(tmp_path / "quad.bin", heli=False)
    rec = read_log(tmp_path / "quad.bin")
    assert rec.meta["input"] == "RCIN" and rec.meta["input_kind"] == "sticks"
    with pytest.raises(LogFormatError, match="RATE"):
        read_log(tmp_path / "quad.bin", input="RATE")          # no swashplate to map RATE through


def test_unmapped_swashplate_is_named(tmp_path):
    _tradheli_log(tmp_path / "h4.bin")
    import tests.flightlog.dataflash_writer as w
    t_us = np.arange(0, 1_000_000, 10_000)
    w.write_dataflash(tmp_path / "h4.bin", {"RATE": {"TimeUS": t_us, **{c: np.zeros(t_us.size) for c in (
        "RDes", "R", "ROut", "PDes", "P", "POut", "YDes", "Y", "YOut", "ADes", "A", "AOut")}}},
        dict(HELI, H_SW_TYPE=4))
    with pytest.raises(LogFormatError, match="H_SW_TYPE 4"):
        read_log(tmp_path / "h4.bin", input="RATE")


@pytest.fixture(scope="module")
def closed_loop_tlog(tmp_path_factory):
    path = tmp_path_factory.mktemp("closed") / "alt_hold_roll.tlog"
    stabilised_flight(path, "roll", duration_s=60.0, seed=3)
    return path


@pytest.mark.slow
def test_stabiliser_flight_identifies_from_its_commands(closed_loop_tlog):
    """ALT_HOLD: the sticks command the stabiliser; the commands it sent are the input, and the roll
    inertia comes back within 10 % of the parameter file. Without them the sticks are the input, and
    the inertia is withheld as a closed loop's."""
    truth = load_params()["body.I_xx_kg_m2"]
    res = identify_log(closed_loop_tlog, axis="roll")
    rec = read_log(closed_loop_tlog)
    assert rec.meta["input"] == "DEBUG_FLOAT_ARRAY" and rec.meta["input_kind"] == "servo_outputs"
    est = res.axes["roll"].value("body.I_xx_kg_m2")
    assert abs(est - truth) <= 0.10 * truth, (est, truth)
    log = read_tlog(closed_loop_tlog)
    del log["DEBUG_FLOAT_ARRAY"]
    no_cmds = from_messages(log)
    assert no_cmds.meta["input"] in ("RC_CHANNELS", "RC_CHANNELS_OVERRIDE") and no_cmds.meta["input_kind"] == "sticks"
    res2 = identify_log(no_cmds, axis="roll")
    withheld = res2.axes["roll"].parameters["body.I_xx_kg_m2"]
    assert withheld.status == "withheld" and withheld.value is None and withheld.std is None
    assert "closed loop" in withheld.reason


def test_open_loop_flight_keeps_the_sticks(tmp_path):
    """MANUAL: the commands in use are the sticks' own, so the sticks stay the input."""
    from mavlink_bridge.headless import simulate

    def sticks(tel):
        return {1: 1500 + 100 * np.sin(2 * np.pi * 0.7 * tel.time_s), 2: 1500, 3: 1300, 4: 1500}

    simulate(None, tlog=tmp_path / "manual.tlog", duration_s=4.0, input_provider=sticks)
    rec = read_log(tmp_path / "manual.tlog")
    assert rec.meta["input"] in ("RC_CHANNELS", "RC_CHANNELS_OVERRIDE") and rec.meta["input_kind"] == "sticks"
    assert rec.meta["servo_outputs"] is True and "open loop" in rec.meta["input_reason"]
    forced = read_log(tmp_path / "manual.tlog", input="DEBUG_FLOAT_ARRAY")
    assert forced.meta["input"] == "DEBUG_FLOAT_ARRAY"
    # the same input either way: the commands' stick equivalents equal the sticks, one frame earlier
    s, f = rec["stick_roll"], forced["stick_roll"]
    i = np.searchsorted(s.t_s, f.t_s[50:150])
    assert np.allclose(f.values[50:150], s.values[i], atol=2e-3)


def test_tradheli_servo_outputs_in_a_tlog_are_demixed():
    """SERVO_OUTPUT_RAW of an ArduPilot TradHeli (its H_SW_* parameters in PARAM_VALUE): the servos are
    demixed through its swashplate; the hand values are those of ArduPilot's H3-120 mix."""
    n = 200
    t = np.arange(n) * 0.02
    boot_ms = (t * 1e3).astype(np.int64)
    src = np.ones(n, np.int64)
    # roll right r = 0.2, collective at 1600 us of swash height: servo 1 (left front, -60 deg) up by
    # 0.45 * cos(30 deg) * 0.2 * 1000 us = 77.9 us, servo 2 down by as much, servo 3 (rear) level
    d = 1000 * 0.45 * np.cos(np.radians(30)) * 0.2
    sor = {"time_usec": (t * 1e6).astype(np.int64), "servo1_raw": np.full(n, 1600 + d),
           "servo2_raw": np.full(n, 1600 - d), "servo3_raw": np.full(n, 1600.0), "servo4_raw": np.full(n, 1500.0),
           "_time_s": t, "_srcSystem": src, "_srcComponent": src}
    rc = {"time_boot_ms": boot_ms, **{f"chan{c}_raw": np.full(n, 1500) for c in range(1, 19)}, "chancount": src * 8,
          "rssi": src * 255, "_time_s": t, "_srcSystem": src, "_srcComponent": src}
    att = {"time_boot_ms": boot_ms, **{f: np.zeros(n) for f in ("roll", "pitch", "yaw", "rollspeed", "pitchspeed",
                                                              "yawspeed")}, "_time_s": t, "_srcSystem": src,
           "_srcComponent": src}
    names = list(HELI)
    pv = {"param_id": np.array(names), "param_value": np.array([float(HELI[k]) for k in names]),
          "_time_s": np.zeros(len(names)), "_srcSystem": np.ones(len(names), np.int64),
          "_srcComponent": np.ones(len(names), np.int64)}
    rec = from_messages({"SERVO_OUTPUT_RAW": sor, "RC_CHANNELS": rc, "ATTITUDE": att, "PARAM_VALUE": pv})
    assert rec.meta["input"] == "SERVO_OUTPUT_RAW" and rec.meta["input_kind"] == "servo_outputs"
    p = load_params()
    assert np.allclose(rec["stick_roll"].values, 0.2 * 450 * 2.4e-5 / p["sticks.cyclic_max_m"], atol=1e-9)
    assert np.allclose(rec["stick_pitch"].values, 0.0, atol=1e-9)
    # 1600 us of swash height at -2 deg + (1600 - 1460) * 14 / 327 deg
    d_o = -2 + 140 * 14 / 327
    lo, hi = p["sticks.collective_min_deg"], p["sticks.collective_max_deg"]
    assert np.allclose(rec["stick_collective"].values, (d_o - lo) / (hi - lo), atol=1e-9)


@pytest.mark.slow
def test_stabiliser_pitch_flight_by_the_gray_box_fit(tmp_path):
    """ALT_HOLD with a pitch-stick multisine: from the stabiliser's commands, the gray-box fit of the full model
    (multiple shooting, the helicopter's translation included) gives I_yy within 10 % with the file's value inside
    its 95 % interval. (The simplified K/(s(s+a)) reads it 10-14 % low on such flights: docs/logs.md.)"""
    from sysid.graybox import GrayBoxFit

    path = tmp_path / "alt_hold_pitch.tlog"
    stabilised_flight(path, "pitch", duration_s=60.0, seed=0)
    truth = load_params()
    rec = read_log(path)
    assert rec.meta["input"] == "DEBUG_FLOAT_ARRAY"
    g = GrayBoxFit(names=("body.I_yy_kg_m2",), params=truth, window_s=(7.0, 66.0)).fit(rec)
    est, (lo, hi) = g.values_["body.I_yy_kg_m2"], g.ci95_["body.I_yy_kg_m2"]
    assert abs(est / truth["body.I_yy_kg_m2"] - 1) < 0.10, est
    assert lo < truth["body.I_yy_kg_m2"] < hi, (lo, hi)
