"""sysid.identify: the pipeline on read-tlog dicts (synthetic, known truth) and its data handling."""

import json
import math

import numpy as np
import pytest
from sysid_synth import closed_loop_stand, make_log

from sitl.params import load_params
from sysid import identify, physical
from sysid.identify import LogError, extract_axis, identify_log

PARAMS = load_params()


def _roll_log(seed=0, n=2000, factor=1.0):
    p = PARAMS.with_values({"body.I_xx_kg_m2": PARAMS["body.I_xx_kg_m2"] * factor})
    tr = physical.truth(p, "roll")
    rng = np.random.default_rng(seed)
    pwm, y, u = closed_loop_stand([tr["K"]], [1, tr["a"], 0], n, rng, "roll", kp=0.1, amp=0.7, f_hi=2.5)
    return make_log("roll", pwm, y, rng), p, u, y


@pytest.mark.parametrize("factor", [0.7, 1.3])
def test_synthetic_roll_truth_moved(factor):
    log, p, _, _ = _roll_log(seed=4, factor=factor)
    res = identify_log(log, axis="roll", params=p).axes["roll"]
    est = res.parameters["body.I_xx_kg_m2"]
    assert est.estimated and est.std_source == "covariance"
    assert est.value == pytest.approx(p["body.I_xx_kg_m2"], rel=0.10)
    assert abs(est.value - p["body.I_xx_kg_m2"]) < 3 * est.std
    assert res.rms_error <= 1.2 * 2.0
    assert res.delay_samples == 0


def test_extract_puts_input_and_output_on_one_grid():
    log, p, u, y = _roll_log(n=500)
    rec = extract_axis(log, "roll", params=p)
    assert rec.u.size == rec.y.size == 500
    np.testing.assert_allclose(np.diff(rec.t_s), 0.02, atol=1e-9)
    np.testing.assert_allclose(rec.u, u, atol=1e-15)  # the stick mapping, PWM -> delta_phi (m)
    assert rec.report["output"]["gaps"] == 0 and rec.report["output"]["duplicates"] == 0


def test_duplicates_out_of_order_and_gaps_are_handled_and_reported():
    log, p, u, y = _roll_log(n=600)
    att = log["ATTITUDE"]
    n = att["roll"].size
    order = np.arange(n)
    order[100], order[101] = 101, 100  # two swapped records
    keep = np.ones(n, bool)
    keep[300:310] = False  # a 0.2 s gap
    idx = np.concatenate([order[keep], [200, 200]])  # and duplicates of one record
    log["ATTITUDE"] = {k: v[idx] for k, v in att.items()}
    rec = extract_axis(log, "roll", params=p)
    rep = rec.report["output"]
    assert rep["out_of_order"] >= 1
    assert rep["duplicates"] == 2
    assert rep["gaps"] == 1 and rep["longest_gap_s"] == pytest.approx(0.22, abs=1e-6)
    np.testing.assert_allclose(np.diff(rec.t_s), 0.02, atol=1e-9)
    assert rec.y.size == 600
    # away from the gap the output is the measured one
    t_true = att["time_boot_ms"] / 1000.0
    np.testing.assert_allclose(rec.y[:100], np.interp(rec.t_s[:100], t_true, att["roll"]), atol=1e-12)


def test_yaw_output_is_unwrapped_and_heave_is_height_up():
    rng = np.random.default_rng(0)
    tr = physical.truth(PARAMS, "yaw")
    pwm, y, _ = closed_loop_stand([tr["K"]], [1, tr["a"], 0], 800, rng, "yaw", kp=0.0, amp=0.9)
    y = y + np.linspace(0, 4 * np.pi, y.size)  # the stand spins twice
    log = make_log("yaw", pwm, y, rng)
    log["ATTITUDE"]["yaw"] = (log["ATTITUDE"]["yaw"] + np.pi) % (2 * np.pi) - np.pi
    rec = extract_axis(log, "yaw", params=PARAMS)
    assert np.max(np.abs(np.diff(rec.y))) < 1.0
    assert np.ptp(rec.y) > 2 * np.pi  # it really did wrap
    log2 = make_log("heave", np.full(100, 1400), np.linspace(0, 0.1, 100), np.random.default_rng(1))
    rec = extract_axis(log2, "heave", params=PARAMS)
    assert np.mean(rec.y[-10:]) - np.mean(rec.y[:10]) == pytest.approx(0.1, abs=0.02)


def test_sessions_give_mean_and_std_and_per_session_rms():
    log, p, _, _ = _roll_log(seed=5, n=3000)
    res = identify_log(log, axis="roll", params=p, sessions=3).axes["roll"]
    vals = [s.values["body.I_xx_kg_m2"] for s in res.sessions]
    est = res.parameters["body.I_xx_kg_m2"]
    assert est.std_source == "sessions"
    assert est.value == pytest.approx(np.mean(vals)) and est.std == pytest.approx(np.std(vals, ddof=1))
    assert [s.index for s in res.sessions] == [1, 2, 3] and all(s.rms_error > 0 for s in res.sessions)
    assert res.sessions[0].t_s[0] < res.sessions[0].t_s[1] < res.sessions[1].t_s[0] < res.sessions[2].t_s[0]
    assert res.rms_error == pytest.approx(math.sqrt(np.mean([s.rms_error ** 2 for s in res.sessions])))


def test_json_has_the_issues_fields():
    log, p, _, y_true = _roll_log(n=1500)
    out = identify_log(log, axis="roll", params=p).to_dict()
    text = json.dumps(out)  # serialisable
    r = json.loads(text)["axes"]["roll"]
    for key in ("discrete", "continuous", "simplified", "constrained", "parameters", "rms_error", "fit_percent"):
        assert key in r
    assert set(r["discrete"]) >= {"num", "den", "dt_s"}
    assert set(r["continuous"]) >= {"num", "den"}  # this record has a continuous model
    assert all(set(v) >= {"mean", "std"} for v in r["parameters"].values())
    assert "body.I_xx_kg_m2" in r["parameters"]
    # the fit of the true response to these measurements (the noise floor) is what a right model reaches
    meas = np.asarray(log["ATTITUDE"]["roll"], float)
    floor = 100 * (1 - np.linalg.norm(meas - y_true) / np.linalg.norm(meas - meas.mean()))
    assert r["fit_percent"] == pytest.approx(floor, abs=3.0)


def test_fit_percent_definition():
    from sysid.arx import fit_percent

    y = np.sin(np.linspace(0, 10, 400))
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0)
    assert fit_percent(y, y + 0.1 * np.std(y)) == pytest.approx(90.0, abs=1e-9)


def test_auto_detects_the_moved_axis():
    log, p, _, _ = _roll_log(n=1000)
    assert identify.detect_axes(log, p) == ["roll"]


@pytest.mark.parametrize("case,match", [
    ("no_output", "ATTITUDE.roll"),
    ("no_input", "RC_CHANNELS"),
    ("short", "too short"),
    ("constant", "constant"),
    ("empty", "empty"),
])
def test_bad_logs_get_clear_errors(case, match):
    log, p, _, _ = _roll_log(n=800)
    if case == "no_output":
        del log["ATTITUDE"]
    if case == "no_input":
        del log["RC_CHANNELS_OVERRIDE"]
    if case == "short":
        log = {k: {f: v[:40] for f, v in m.items()} for k, m in log.items()}
    if case == "constant":
        log["RC_CHANNELS_OVERRIDE"]["chan1_raw"] = np.full(800, 1500)
    if case == "empty":
        log = {}
    with pytest.raises(LogError, match=match):
        identify_log(log, axis="auto" if case in ("constant", "empty") else "roll", params=p)
    if case == "constant":
        with pytest.raises(LogError, match="constant"):
            identify_log(log, axis="roll", params=p)
