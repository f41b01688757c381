"""Evidence gates on every physical parameter (issue 24): each gate on a record of our own, against the
same record without the condition (the oracle: the record's own truth, sysid.physical.truth).

Records: sysid_synth's K/(s(s+a)) stand runs (the true roll of the parameter file), with a HEARTBEAT that
names the vehicle and its mode, a rate loop behind the sticks, sticks logged at 2 Hz, a 0.4 s record,
idle sessions.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal
from sysid_synth import DT, closed_loop_stand, make_log, pilot_multisine, stick_to_pwm

import flightlog
from flightlog.capability import assess
from flightlog.info import describe, format_info
from flightlog.vehicle import vehicle_type
from sitl.params import load_params
from sysid import diagnose, physical
from sysid.cli import format_result
from sysid.discrepancy.data import DiscrepancyError, from_log
from sysid.identify import LogError, identify_log, public

I_XX = "body.I_xx_kg_m2"
PHYSICAL = (I_XX, I_XX + ".from_gain", I_XX + ".from_pole", "roll.K", "roll.a_per_s")
MAV_HELICOPTER, MAV_QUADROTOR = 4, 2
AUTOPILOT_GENERIC = 0
OWN_MANUAL, OWN_STABILIZE = 0x10000, 0x70000


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def truth(params):
    return physical.truth(params, "roll")


def heartbeat(log, mav_type=MAV_HELICOPTER, custom_mode=OWN_MANUAL, autopilot=AUTOPILOT_GENERIC):
    """The log with the vehicle's 1 Hz HEARTBEAT (system 1) naming its type and mode."""
    t = log["ATTITUDE"]["_time_s"]
    ts = np.arange(t[0] - 0.5, t[-1] + 1.0, 1.0)
    n = ts.size
    out = dict(log)
    out["HEARTBEAT"] = {"_time_s": ts, "type": np.full(n, mav_type), "autopilot": np.full(n, autopilot),
                        "base_mode": np.full(n, 1 | 128), "custom_mode": np.full(n, custom_mode),
                        "system_status": np.full(n, 4), "_srcSystem": np.full(n, 1), "_srcComponent": np.full(n, 1)}
    return out


@pytest.fixture(scope="module")
def open_loop(truth):
    """An open-loop roll stand run of the file's roll (40 s), the stick straight to the swashplate."""
    rng = np.random.default_rng(11)
    pwm, y, _ = closed_loop_stand([truth["K"]], [1, truth["a"], 0], 2000, rng, "roll", kp=0.15, amp=0.5)
    return make_log("roll", pwm, y, rng)


def _roll(log, params, **kw):
    return identify_log(log, axis="roll", params=params, **kw).axes["roll"].record


def _no_number_of(out: dict, names=PHYSICAL) -> None:
    """No withheld parameter keeps a number anywhere in the JSON of an axis result."""
    for name in names:
        e = out["parameters"][name]
        assert e["withheld"] and e["value"] is None and e["mean"] is None and e["std"] is None, (name, e)
    for s in out["sessions"]:
        for name in names:
            assert s["parameters"][name] is None and s["parameters_std"][name] is None
    assert out["constrained"]["coefficients"] == {"K": None, "a": None}
    assert out["constrained"]["std"] == {"K": None, "a": None}
    assert out["constrained"]["num"] is None
    assert all(out["simplified"].get(k) is None for k in ("K", "a"))


def test_open_loop_helicopter_reports_the_inertia(open_loop, params, truth):
    """The reference: the same record as a helicopter in MANUAL gives I_xx within 10 % of the file."""
    res = public(_roll(heartbeat(open_loop), params))
    est = res["parameters"][I_XX]
    assert est["value"] == pytest.approx(params[I_XX], rel=0.1)
    assert est["std"] <= 0.5 * est["value"]
    assert not any(f["blocks_physical"] for f in res["findings"])
    assert res["band_check"]["bins"] >= diagnose.BAND_BINS_MIN


def test_multirotor_log_gets_black_box_models_only(open_loop, params):
    """The vehicle gate: the same record, HEARTBEAT type QUADROTOR: no physical number anywhere, the reason
    names the vehicle, and the black-box held-out fits remain."""
    res = public(_roll(heartbeat(open_loop, mav_type=MAV_QUADROTOR), params))
    _no_number_of(res)
    assert "multirotor" in res["parameters"][I_XX]["reason"]
    assert "vehicle_not_described" in [f["code"] for f in res["findings"]]
    fits = res["validation"]["fit_percent"]
    assert fits["arx_baseline"] is not None and fits["arx_paper"] is not None
    assert res["best_model"]["name"] in ("arx_paper", "arx_baseline") and res["best_model"]["num"]
    text = format_result({"axes": {"roll": res}})
    assert f"{I_XX:44s} withheld: not identifiable from this log: the vehicle is a multirotor" in text
    assert str(round(res["validation"]["fit_percent"]["arx_baseline"], 1)) in text


def test_stabilise_mode_with_stick_input_withholds_the_inertias_as_closed_loop(open_loop, params):
    """The mode gate: the vehicle says it flew STABILIZE (its onboard stabiliser between sticks and swashplate):
    with the sticks as the input the inertias are withheld, "closed loop"; MANUAL (above) reports them."""
    res = public(_roll(heartbeat(open_loop, custom_mode=OWN_STABILIZE), params))
    _no_number_of(res)
    assert "closed loop" in res["parameters"][I_XX]["reason"] and "STABILIZE" in res["parameters"][I_XX]["reason"]
    assert res["best_model"]["name"] is not None  # the black-box fits remain


def test_rate_loop_behind_the_sticks_is_recognised(params, truth):
    """A rate loop between stick and swashplate (delta = k_r (r_max stick - p)): the attitude still answers
    as K'/(s(s+a')), with a' the loop's bandwidth; eq. (30) then gives two different inertias and the
    parameters are withheld as closed loop. Oracle: the loop's own algebra, a' = a + K k_r."""
    K, a = truth["K"], truth["a"]
    A, B, C, _ = signal.tf2ss([K], [1, a, 0])
    Ad, Bd, Cd, _, _ = signal.cont2discrete((A, B, C, np.zeros((1, 1))), DT, method="zoh")
    rng = np.random.default_rng(3)
    n = 2500
    stick = pilot_multisine(n, rng, amp=0.5, f_hi=4.0)
    pwm = stick_to_pwm(stick, "roll")
    k_r, r_max = 0.004, math.radians(200.0)  # m of swashplate per rad/s; 200 deg/s at full stick
    x = np.zeros(2)
    y, prev = np.zeros(n), 0.0
    for k in range(n):
        y[k] = float((Cd @ x)[0])
        p = (y[k] - prev) / DT if k else 0.0
        prev = y[k]
        u = k_r * (r_max * (pwm[k] - 1500) / 500 - p)
        x = Ad @ x + Bd[:, 0] * u
    res = _roll(make_log("roll", pwm, y, rng), params)
    codes = [f["code"] for f in res["findings"]]
    assert "inconsistent_eq30" in codes
    assert res["constrained"]["coefficients"]["a"] is None
    out = public(res)
    _no_number_of(out)
    assert "closed loop suspected" in out["parameters"][I_XX]["reason"]
    assert a + K * k_r > 1.5 * a  # the loop's pole is not the rotor's: what the check sees


def test_sticks_logged_at_2_hz_are_flagged_and_withhold_the_physics(open_loop, params):
    """The input-rate gate: the record's sticks kept at 2 Hz (each held half a second)."""
    log = heartbeat(open_loop)
    ov = log["RC_CHANNELS_OVERRIDE"]
    log["RC_CHANNELS_OVERRIDE"] = {k: v[::25] for k, v in ov.items()}
    rec = flightlog.read_log(log, params=params)
    a = assess(rec)
    assert a["inputs"]["stick_roll"]["rate_hz"] == pytest.approx(2.0) and a["inputs"]["stick_roll"]["too_slow"]
    assert "TOO SLOW" in format_info(describe(rec))
    res = public(_roll(log, params))
    assert "input_rate_low" in [f["code"] for f in res["findings"]]
    assert "logged too slowly" in res["parameters"][I_XX]["reason"]
    assert res["parameters"][I_XX]["value"] is None


def test_a_band_that_is_not_excited_withholds_the_parameters(params, truth):
    """The band gate: a stick that moves only below 0.12 Hz, far below the corner a/(2 pi) ~ 1 Hz."""
    rng = np.random.default_rng(8)
    pwm, y, _ = closed_loop_stand([truth["K"]], [1, truth["a"], 0], 3000, rng, "roll", kp=0.15, amp=0.5, f_hi=0.12)
    res = _roll(make_log("roll", pwm, y, rng), params)
    band = [f for f in res["findings"] if f["code"] == "band_not_excited"]
    fc = truth["a"] / (2 * math.pi)
    assert band and band[0]["band_hz"] == pytest.approx([fc / 3, 3 * fc], rel=0.2)
    assert band[0]["bins"] < diagnose.BAND_BINS_MIN
    assert public(res)["parameters"][I_XX]["value"] is None


def test_not_excited_is_told_apart_from_closed_loop(params, truth):
    """The multirotor-yaw case: a stick at 1 % of its throw on an axis that drifts: "not excited" with the
    input RMS and band, and no closed-loop structure diagnosis."""
    rng = np.random.default_rng(9)
    pwm, y, u = closed_loop_stand([truth["K"]], [1, truth["a"], 0], 2000, rng, "roll", kp=0.0, amp=0.03)
    y = y + np.cumsum(np.radians(0.4) * rng.standard_normal(y.size))  # the attitude drifts on its own
    res = _roll(make_log("roll", pwm, y, rng), params)
    idle = [f for f in res["findings"] if f["code"] == "not_excited"]
    assert idle and idle[0]["share"] == pytest.approx(np.std(u) / 0.006, rel=0.05)
    assert idle[0]["share"] < diagnose.NOT_EXCITED_RMS and "not excited" in idle[0]["message"]
    assert "Hz" in idle[0]["message"]
    assert "closed_loop_response" not in [f["code"] for f in res["findings"]]
    assert public(res)["parameters"][I_XX]["value"] is None


def test_prediction_gate_and_no_best_model_below_zero():
    """Hand cases of the prediction gate, and held_out never naming a model of fit <= 0 as the best."""
    assert diagnose.prediction_gate({"constrained": 60.0, "arx_baseline": 64.0}, {}) == []
    assert diagnose.prediction_gate({"constrained": 58.0, "arx_baseline": 64.0}, {})[0]["code"] == "no_prediction"
    assert diagnose.prediction_gate({"constrained": -5.5, "arx_baseline": -9.0}, {})[0]["blocks_physical"]
    assert diagnose.prediction_gate({"constrained": 50.0, "arx_baseline": 40.0}, {"constrained": "unstable"})
    rng = np.random.default_rng(2)
    u = rng.standard_normal(2000)
    y = np.cumsum(rng.standard_normal(2000))  # a random walk the input does not drive
    zero = (lambda uu, yy, n: np.full(uu.size, 50.0), None)
    val = diagnose.held_out(u, y, "integrator_pole", DT, {"constrained": zero})
    assert max(v for v in val["fit_percent"].values() if v is not None) <= 0
    assert val["best_model"] is None


def test_short_record_is_unusable_for_both_analyses_and_log_info(open_loop, params):
    """A 0.4 s record: log info marks it unusable, identify and discrepancy refuse with its words."""
    log = heartbeat({k: ({f: v[:20] for f, v in m.items()} if k != "HEARTBEAT" else m)
                     for k, m in open_loop.items()})
    rec = flightlog.read_log(log, params=params)
    a = assess(rec)
    assert not a["usable"] and a["record_s"] == pytest.approx(0.38, abs=0.03)
    assert "UNUSABLE" in format_info(describe(rec))
    with pytest.raises(LogError, match="too short: 0.3"):
        identify_log(log, axis="roll", params=params)
    with pytest.raises(DiscrepancyError, match="too short"):
        from_log(log, params)


def test_sessions_skip_an_idle_session_and_say_so(params, truth):
    rng = np.random.default_rng(12)
    pwm, y, _ = closed_loop_stand([truth["K"]], [1, truth["a"], 0], 3000, rng, "roll", kp=0.15, amp=0.5)
    y = y.copy()
    pwm = pwm.copy()
    pwm[:1000] = 1500  # the first third idle (and the helicopter at rest)
    y[:1000] = 0.0
    y[1000:] -= y[1000]
    res = _roll(make_log("roll", pwm, y, rng), params, sessions=3)
    assert [s["session"] for s in res["sessions_skipped"]] == [1]
    assert len(res["sessions"]) == 2
    assert any("session 1" in w and "skipped, idle" in w for w in res["warnings"])


@pytest.mark.parametrize("meta,kind,described", [
    ({"mav_type": 4}, "helicopter", True),
    ({"mav_type": 2}, "multirotor", False),
    ({"mav_type": 1}, "fixed_wing", False),
    ({"log_params": {"FRAME_CLASS": 6.0, "H_SW_TYPE": 3.0}}, "helicopter", True),
    ({"log_params": {"FRAME_CLASS": 1.0}}, "multirotor", False),
    ({"log_params": {"FRAME_CLASS": 11.0}}, "helicopter", False),  # dual rotor: not the single-rotor model
    ({"log_params": {"Q_ENABLE": 1.0, "FRAME_CLASS": 1.0}}, "vtol", False),
    ({"log_params": {"Q_ENABLE": 0.0}}, "fixed_wing", False),
    ({"log_params": {"H_COL_MAX": 1750.0}}, "helicopter", True),
    ({"log_params": {"MAV_TYPE": 22.0, "SYS_AUTOSTART": 13014.0}}, "vtol", False),
    ({"log_params": {"SYS_AUTOSTART": 4001.0}}, "multirotor", False),
    ({"log_params": {"SYS_AUTOSTART": 16001.0}}, "helicopter", True),
    ({}, "unknown", True),
])
def test_vehicle_type_from_what_the_log_says(meta, kind, described):
    v = vehicle_type(meta)
    assert (v["type"], v["described"]) == (kind, described)
    if kind == "unknown":
        assert v["assumed"] and "treated as a helicopter" in v["text"]


def test_log_info_and_the_analyses_give_one_answer(open_loop, params):
    """Short, idle (2 Hz sticks), multirotor-typed and closed-loop logs: log info's assessment is the one
    identify acts on (and returns), and discrepancy runs exactly when log info says it does."""
    slow = heartbeat(open_loop)
    slow["RC_CHANNELS_OVERRIDE"] = {k: v[::25] for k, v in slow["RC_CHANNELS_OVERRIDE"].items()}
    logs = {"short": heartbeat({k: {f: v[:20] for f, v in m.items()} for k, m in open_loop.items()}),
            "idle_2hz": slow, "multirotor": heartbeat(open_loop, mav_type=MAV_QUADROTOR),
            "closed_loop": heartbeat(open_loop, custom_mode=OWN_STABILIZE), "manual": heartbeat(open_loop)}
    for name, log in logs.items():
        info = json.loads(json.dumps(describe(flightlog.read_log(log, params=params)), default=float))["assessment"]
        try:
            out = identify_log(log, axis="roll", params=params)
        except LogError as exc:
            assert not info["identify"]["runs"] and str(exc) == info["identify"]["reason"], name
        else:
            assert info["identify"]["runs"], name
            assert json.loads(json.dumps(out.to_dict()["assessment"])) == info, name
            withheld = not out.axes["roll"].parameters[I_XX].estimated
            assert withheld == info["identify"]["physical"].startswith("withheld"), name
            assert withheld == (out.axes["roll"].value(I_XX) is None), name
            for b in info["physical_blocks"]:
                assert b["reason"] in out.axes["roll"].parameters[I_XX].reason, name
        try:
            from_log(log, params)
            ran = True
        except DiscrepancyError:
            ran = False
        assert ran == info["discrepancy"]["runs"], name


def test_sparse_terms_only_on_measured_channels():
    """An attitude-only flight: the library's columns on x, y and heave accelerations are not fitted."""
    from types import SimpleNamespace

    from sysid.discrepancy.options import FORCING
    from sysid.discrepancy.terms import measured_columns

    cols = [(f, (v, "1")) for f in FORCING for v in ("u", "w")]
    att_only = SimpleNamespace(active=np.array([False, False, False, True, True, True]))  # x, y, heave off
    kept = {cols[j][0][0] for j in measured_columns(att_only, cols)}
    assert kept == {"roll", "pitch", "yaw"}
    full = SimpleNamespace(active=None)
    assert measured_columns(full, cols).size == len(cols)


@pytest.fixture(scope="module")
def stabilised(tmp_path_factory, params):
    """This project's vehicle flown headless in STABILIZE (its onboard stabiliser between the sticks and the
    swashplate), a 40 s roll-stick multisine (experiments.closed_loop); the truth is the parameter file."""
    from experiments.closed_loop import stabilised_flight

    path = tmp_path_factory.mktemp("stabilised") / "stabilize.tlog"
    stabilised_flight(path, axis="roll", mode="STABILIZE", duration_s=40.0, params=params)
    return path


def test_own_stabilise_flight_withholds_the_inertias_from_the_sticks(stabilised, params):
    """Ground truth of the closed-loop gate: the sticks of a STABILIZE flight give no inertia, the reason
    "closed loop" naming the mode, whether the sticks are asked for or the servo outputs are not in the
    log; the black-box models remain. The swashplate's commands of the same flight give I_xx within 10 %."""
    from flightlog.tlog import read_tlog

    window = (6.0, 1e9)  # after the climb and the settling
    res = public(_roll(str(stabilised), params, input="RC_CHANNELS_OVERRIDE", window_s=window))
    _no_number_of(res)
    reason = res["parameters"][I_XX]["reason"]
    assert "closed loop" in reason and "STABILIZE" in reason
    assert res["best_model"]["name"] is not None
    log = read_tlog(stabilised)
    for msg in ("DEBUG_FLOAT_ARRAY", "SERVO_OUTPUT_RAW"):  # the servo outputs removed
        log.pop(msg, None)
    res = public(_roll(log, params, window_s=window))
    assert res["parameters"][I_XX]["value"] is None and "closed loop" in res["parameters"][I_XX]["reason"]
    out = identify_log(str(stabilised), axis="roll", params=params, window_s=window)
    assert out.assessment["input"]["kind"] == "servo_outputs"
    assert not out.assessment["closed_loop"]["suspected"]  # the input is what reached the swashplate
    assert out.axes["roll"].value(I_XX) == pytest.approx(params[I_XX], rel=0.1)


def test_dataflash_frame_class_decides_the_physics(stand_log, tmp_path, params):
    """A DataFlash log of the roll stand flight (tests/flightlog/dataflash_writer.py): FRAME_CLASS 6 (heli)
    reports I_xx; the same log with FRAME_CLASS 1 (a quad: RCOU are motor outputs) keeps no physical number,
    and its black-box fits remain."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1] / "flightlog"))
    from dataflash_writer import dataflash_messages, dataflash_params, write_dataflash

    path, p = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)  # shared with test_honest
    msgs = dataflash_messages(flightlog.read_log(path, params=p))
    out = {}
    for fc in (6, 1):
        f = tmp_path / f"frame{fc}.bin"
        write_dataflash(f, msgs, dict(dataflash_params(), FRAME_CLASS=float(fc)))
        out[fc] = identify_log(str(f), axis="roll", params=p).to_dict()
    assert out[6]["assessment"]["vehicle"]["type"] == "helicopter"
    assert out[6]["axes"]["roll"]["parameters"][I_XX]["value"] == pytest.approx(p[I_XX], rel=0.1)
    quad = out[1]
    vehicle = quad["assessment"]["vehicle"]
    assert vehicle["type"] == "multirotor" and "FRAME_CLASS 1" in vehicle["text"]
    _no_number_of(quad["axes"]["roll"])
    assert quad["axes"]["roll"]["validation"]["fit_percent"]["arx_baseline"] is not None
    assert "withheld" in quad["assessment"]["identify"]["physical"]


def test_px4_sample_ulog_is_a_vtol_under_its_rate_controller():
    """The committed PX4 sample log (tests/flightlog/data/SOURCE.md): MAV_TYPE 22, a VTOL; its modes are
    PX4's, with the rate controller's topics in the log."""
    from pathlib import Path

    rec = flightlog.read_log(Path(__file__).parents[1] / "flightlog" / "data" / "px4_sample_log_small_cut.ulg")
    a = assess(rec)
    assert a["vehicle"]["type"] == "vtol" and not a["vehicle"]["described"]
    assert rec.meta["px4_rate_controller"] and all(m["closed_loop"] for m in rec.meta["modes"])
    assert not a["usable"]  # about 2 s of data: too short as well
    text = format_info(describe(rec))
    assert "vehicle: a VTOL" in text and "UNUSABLE" in text and "identify: refuses" in text


def test_rate_advice_names_the_setting_of_the_logs_format():
    """A DataFlash log's attitude rate is LOG_BITMASK's, not the telemetry stream's (issue 24, item 2)."""
    msg = {fmt: diagnose.rate_check(10.0, 10.0, "ATT.Roll", fmt)[0]["message"] for fmt in ("dataflash", "tlog", "ulog")}
    assert "LOG_BITMASK" in msg["dataflash"] and "SR0_EXTRA1" not in msg["dataflash"]
    assert "SR0_EXTRA1" in msg["tlog"] and "LOG_BITMASK" not in msg["tlog"]
    assert "SDLOG_PROFILE" in msg["ulog"]
    need = diagnose.SAMPLES_PER_POLE_PERIOD * 10.0 / (2 * math.pi)  # 15.9 Hz for a 10 rad/s pole
    assert diagnose.rate_check(need * 1.01, 10.0, "ATT.Roll", "dataflash") == []


def test_flight_modes_from_each_format_and_which_are_closed_loop():
    """ArduPilot's MODE records and HEARTBEAT custom_mode (ArduCopter numbers), this vehicle's PX4 encoding
    under MAV_AUTOPILOT_GENERIC; the record's seconds in each (flightlog.vehicle.modes_over)."""
    from flightlog.vehicle import dataflash_meta, mavlink_meta, modes_over

    mode = {"TimeUS": np.array([1e6, 11e6, 21e6]), "ModeNum": np.array([1, 1, 0])}  # ACRO, ACRO, STABILIZE
    m = dataflash_meta({"MODE": mode}, {"H_FLYBAR_MODE": 1.0})
    assert [(x["name"], x["closed_loop"]) for x in m["modes"]] == [("ACRO", False), ("STABILIZE", True)]
    m = dataflash_meta({"MODE": mode}, {})  # ACRO without the flybar passthrough: a rate loop
    assert [x["closed_loop"] for x in m["modes"]] == [True, True]
    span = modes_over(dataflash_meta({"MODE": mode}, {"H_FLYBAR_MODE": 1.0}), 0.0, 31.0)
    assert span["seconds"] == pytest.approx({"ACRO": 21.0, "STABILIZE": 10.0})
    assert span["closed_loop_s"] == pytest.approx(10.0) and span["closed"] == ["STABILIZE"]
    t = np.arange(5.0)
    hb = {"_time_s": t, "type": np.full(5, 4), "autopilot": np.full(5, 3), "base_mode": np.full(5, 129),
          "custom_mode": np.array([0, 0, 5, 5, 5]), "_srcSystem": np.ones(5, int)}
    m = mavlink_meta({"HEARTBEAT": hb}, 1)
    assert m["mav_type"] == 4 and [x["name"] for x in m["modes"]] == ["STABILIZE", "LOITER"]
    own = dict(hb, autopilot=np.zeros(5, int), custom_mode=np.array([OWN_MANUAL] * 2 + [OWN_STABILIZE] * 3))
    m = mavlink_meta({"HEARTBEAT": own}, 1)
    assert [(x["name"], x["closed_loop"]) for x in m["modes"]] == [("MANUAL", False), ("STABILIZE", True)]
    assert mavlink_meta({"HEARTBEAT": dict(own, custom_mode=np.zeros(5, int))}, 1)["modes"][0]["closed_loop"] is None


def test_a_log_that_does_not_name_its_vehicle_is_treated_as_a_helicopter_and_says_so(open_loop, params):
    out = identify_log(open_loop, axis="roll", params=params).to_dict()
    assert out["assessment"]["vehicle"]["assumed"]
    assert "treated as a helicopter" in out["assessment"]["identify"]["physical"]
    assert out["axes"]["roll"]["parameters"][I_XX]["value"] == pytest.approx(params[I_XX], rel=0.1)
    assert format_result(out).splitlines()[0].startswith("vehicle: not said by the log")


def test_eq30_consistency_by_hand():
    """chi-square of eq. (30)'s joint estimate: at the threshold nothing, above it a blocking finding whose words
    depend on the input (behind sticks: a closed loop; servo outputs: the mapping or the rotor)."""
    assert diagnose.consistency_gate("roll", diagnose.EQ30_CHI2_MAX) == []
    assert diagnose.consistency_gate("roll", None) == []
    f = diagnose.consistency_gate("roll", 40.0)[0]
    assert f["blocks_physical"] and f["message"].startswith("closed loop suspected")
    g = diagnose.consistency_gate("roll", 40.0, "servo_outputs")[0]
    assert "closed loop" not in g["message"] and "mapping" in g["message"]
    # the joint estimate's chi-square of K, a that eq. (30) explains exactly is 0; a K off by 20 % at 2 % std is not
    m_delta, m_rate, inertia = 170.0, 0.94, 0.137
    K, a = m_delta / inertia, m_rate / inertia
    cov = np.diag([(0.02 * K) ** 2, (0.02 * a) ** 2])
    assert physical.inertia_from_integrator_pole(K, a, cov, m_delta, m_rate)["chi2"] == pytest.approx(0.0, abs=1e-9)
    off = physical.inertia_from_integrator_pole(1.2 * K, a, cov, m_delta, m_rate)["chi2"]
    assert off > diagnose.EQ30_CHI2_MAX
