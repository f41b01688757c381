"""``heli-sitl identify`` end to end on tlogs written by the vehicle, and its user errors (no tracebacks)."""

import json

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from heli_sitl import cli
from mavlink_bridge.tlog import TlogWriter


def _run(capsys, *argv):
    rc = cli.main(["identify", *map(str, argv)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_json_table_and_plots(stand_log, capsys, tmp_path):
    path, params = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)
    rc, out, err = _run(capsys, path, "--axis", "roll", "--json", "--sessions", "2", "--plot", tmp_path / "fig")
    assert rc == 0, err
    r = json.loads(out)["axes"]["roll"]
    assert r["parameters"]["body.I_xx_kg_m2"]["mean"] == pytest.approx(params["body.I_xx_kg_m2"], rel=0.25)
    assert len(r["sessions"]) == 2
    pngs = sorted(p.name for p in (tmp_path / "fig").glob("*.png"))
    assert pngs == ["identify_roll_session01.png", "identify_roll_session02.png"]
    assert all((tmp_path / "fig" / p).stat().st_size > 10_000 for p in pngs)
    rc, out, _ = _run(capsys, path)  # auto axis, the readable table
    assert rc == 0
    assert "== roll ==" in out and "body.I_xx_kg_m2" in out and "RMS error" in out


def test_apply_models_to_another_run(stand_log, capsys, tmp_path):
    path, _ = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)
    other, _ = stand_log("cli_roll_other", "roll", {}, duration_s=30.0, seed=9)
    rc, out, _ = _run(capsys, path, "--json")
    models = tmp_path / "models.json"
    models.write_text(out)
    rc, out, err = _run(capsys, other, "--apply", models, "--json")
    assert rc == 0, err
    r = json.loads(out)["applied"]["roll"]
    assert r["rms_error"] <= 1.2 * 2.0  # the model holds on a run it was not fitted to


def _tlog_with(tmp_path, name, msgs):
    path = tmp_path / name
    mav = mavlink2.MAVLink(None, 1, 1)
    with TlogWriter(str(path)) as w:
        for i, m in enumerate(msgs):
            w.write(20_000 * i, m.pack(mav))
    return path


def test_tlog_without_the_needed_messages(capsys, tmp_path):
    hb = mavlink2.MAVLink_heartbeat_message(2, 0, 0, 0, 0, 3)
    path = _tlog_with(tmp_path, "hb.tlog", [hb] * 20)
    rc, out, err = _run(capsys, path, "--axis", "roll")
    assert rc == 2
    assert "ATTITUDE" in err and "Traceback" not in err


def test_too_short(stand_log, capsys):
    path, _ = stand_log("cli_short", "roll", {}, duration_s=1.0)
    rc, _, err = _run(capsys, path, "--axis", "roll")
    assert rc == 2 and "too short" in err and "Traceback" not in err


def test_constant_input(stand_log, capsys):
    path, _ = stand_log("cli_constant", "roll", {}, duration_s=10.0, pilot={"amp": 1e-9, "kp": 0.0})
    rc, _, err = _run(capsys, path, "--axis", "roll")
    assert rc == 2 and "constant" in err
    rc, _, err = _run(capsys, path)  # auto: no stick moves
    assert rc == 2 and "constant" in err


@pytest.mark.parametrize("argv,match", [
    (["--sessions", "0"], "sessions"),
    (["--order", "2"], "NA,NB"),
    (["--apply", "/nonexistent.json"], "cannot read models"),
])
def test_bad_arguments(stand_log, capsys, argv, match):
    path, _ = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)
    rc, _, err = _run(capsys, path, *argv)
    assert rc == 2 and match in err


def test_missing_and_garbage_files(capsys, tmp_path):
    rc, _, err = _run(capsys, tmp_path / "nope.tlog")
    assert rc == 2 and "nope.tlog" in err
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(np.random.default_rng(0).bytes(5000))
    rc, _, err = _run(capsys, junk)
    assert rc == 2 and "Traceback" not in err


def test_simulate_then_identify_end_to_end(capsys, tmp_path):
    """A stand tlog made by ``heli-sitl simulate`` from an inputs CSV (open loop, no pilot), then
    ``heli-sitl identify`` on it: the two console commands only share the tlog file."""
    from scenarios.maneuvers import design_multisine, multisine
    from sitl.params import load_params
    from sitl.sticks import sticks_to_pwm
    from sitl.trim import trim_hover

    p = load_params().with_values({"effects.flybar.model": "quasi_steady", "body.I_xx_kg_m2": 0.137 * 0.7})
    ptoml = tmp_path / "p.toml"
    p.to_toml(ptoml)
    base = trim_hover(p, stand="roll").sticks
    T = 120.0
    t = np.arange(int(T / 0.02)) * 0.02
    ms = multisine(t, 0.5, design_multisine(T, np.random.default_rng(7), 0.1, 2.5, n_trials=2))
    rows = ["time_s,ch1,ch2,ch3,ch4"]
    for k in range(t.size):
        pw = sticks_to_pwm(dict(base, roll=base["roll"] + ms[k]), p)
        rows.append(f"{t[k]:.2f}," + ",".join(str(int(round(pw[c]))) for c in (1, 2, 3, 4)))
    csv = tmp_path / "in.csv"
    csv.write_text("\n".join(rows) + "\n")
    tlog = tmp_path / "sim.tlog"
    rc = cli.main(["simulate", "--stand", "roll", "--params", str(ptoml), "--inputs", str(csv), "--tlog", str(tlog),
                   "--duration", str(T)])
    capsys.readouterr()
    assert rc == 0
    rc, out, err = _run(capsys, tlog, "--params", ptoml, "--json")
    assert rc == 0, err
    r = json.loads(out)["axes"]["roll"]
    assert r["parameters"]["body.I_xx_kg_m2"]["mean"] == pytest.approx(p["body.I_xx_kg_m2"], rel=0.10)
    assert r["rms_error"] <= 1.2 * 2.0


def test_prefilter_options(stand_log, capsys):
    """Orders and cut-offs are configurable; the paper's are the default; the constrained fit (raw
    signals) does not depend on them, the ARX step does."""
    path, _ = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)
    rc, out, _ = _run(capsys, path, "--json")
    default = json.loads(out)["axes"]["roll"]
    rc, out, err = _run(capsys, path, "--json", "--filter-output", "2@3", "--filter-input", "none")
    assert rc == 0, err
    custom = json.loads(out)["axes"]["roll"]
    assert custom["discrete"]["den"] != default["discrete"]["den"]
    assert custom["constrained"]["coefficients"] == default["constrained"]["coefficients"]
    rc, _, err = _run(capsys, path, "--filter-output", "2-3")
    assert rc == 2 and "ORDER@HZ" in err


def test_table_prints_undetermined_std(stand_log):
    """A parameter stopped at its bound has an infinite std (null in JSON): the table says so."""
    from sysid.cli import format_result
    from sysid.identify import identify_log

    path, params = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)
    out = identify_log(path, axis="roll", params=params).to_dict()
    out["axes"]["roll"]["parameters"]["body.I_xx_kg_m2"]["std"] = None
    out["axes"]["roll"]["constrained"]["std"]["a"] = None
    text = format_result(out)
    assert "undetermined" in text


def test_rc_channels_input_gives_the_same_result_as_the_overrides(stand_log):
    """Without RC_CHANNELS_OVERRIDE the vehicle's RC_CHANNELS (PWM in use) is the input; placed at
    the start of the interval it reports, it is the same input on the same grid."""
    from flightlog.tlog import read_tlog
    from sysid.identify import identify_log

    path, params = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)
    log = read_tlog(path)
    a = identify_log(log, axis="roll", params=params).axes["roll"].record
    del log["RC_CHANNELS_OVERRIDE"]
    b = identify_log(log, axis="roll", params=params).axes["roll"].record
    assert b["data"]["input"]["stream"] == "RC_CHANNELS.chan1_raw"
    assert b["parameters"]["body.I_xx_kg_m2"]["mean"] == pytest.approx(a["parameters"]["body.I_xx_kg_m2"]["mean"],
                                                                         rel=1e-9)


def test_heave_sensors_option_and_logs_without_an_imu(stand_log, capsys):
    """A heave log without the IMU falls back to the height (and says why); asking for the acceleration
    then fails with a clear message; SCALED_IMU (mG) serves as well as HIGHRES_IMU (m/s^2)."""
    from flightlog.tlog import read_tlog
    from sysid.identify import LogError, identify_log

    path, params = stand_log("cli_heave", "heave", {}, duration_s=30.0, seed=2)
    rc, out, err = _run(capsys, path, "--axis", "heave")
    assert rc == 0 and "sensors: height and vertical acceleration" in out and "height only (the paper" in out
    rc, out, err = _run(capsys, path, "--axis", "heave", "--heave-sensors", "height", "--json")
    assert rc == 0 and json.loads(out)["axes"]["heave"]["heave_sensors"] == "height"
    log = read_tlog(path)
    full = identify_log(log, axis="heave", params=params).axes["heave"].record
    imu = log.pop("HIGHRES_IMU")
    res = identify_log(log, axis="heave", params=params).axes["heave"].record
    assert res["heave_sensors"] == "height" and "HIGHRES_IMU" in res["data"]["accel_missing"]
    with pytest.raises(LogError, match="HIGHRES_IMU or SCALED_IMU"):
        identify_log(log, axis="heave", params=params, heave_sensors="height+accel")
    # the same acceleration as SCALED_IMU (integer mG, vehicle boot time): the same compliance pair
    log["SCALED_IMU"] = {"time_boot_ms": np.round(np.asarray(imu["time_usec"]) / 1000),
                         "zacc": np.round(np.asarray(imu["zacc"]) / 9.80665e-3),
                         "_time_s": imu["_time_s"]}
    res = identify_log(log, axis="heave", params=params, heave_sensors="height+accel").axes["heave"].record
    assert res["data"]["accel"]["stream"] == "SCALED_IMU.zacc"
    for name in ("effects.collective_compliance.K5_per_s", "effects.collective_compliance.K6_per_s2"):
        assert res["parameters"][name]["mean"] == pytest.approx(full["parameters"][name]["mean"], rel=0.02)


def test_unusable_imu_streams_are_named_not_fitted(stand_log):
    """An IMU the joint fit cannot use is not used, and the reason says why: stamps off the tracker's
    grid (a fractional delay biases the 12 Hz mode), too slow, constant, or with gaps; asking for
    the acceleration then fails with that reason. Several sessions keep undetermined parameters
    undetermined (the spread of values a flat fit stopped at is not an uncertainty)."""
    from flightlog.tlog import read_tlog
    from sysid.identify import LogError, identify_log

    path, params = stand_log("cli_heave", "heave", {}, duration_s=30.0, seed=2)

    def variant(edit):
        log = read_tlog(path)
        imu = log["HIGHRES_IMU"]
        edit(imu)
        return log

    def shifted(imu):
        imu["time_usec"] = np.asarray(imu["time_usec"]) + 5000

    def slow(imu):
        for k in list(imu):
            imu[k] = np.asarray(imu[k])[::2]

    def dead(imu):
        imu["zacc"] = np.full(len(imu["zacc"]), -9.81)

    for edit, words in ((shifted, "off the tracker's grid"), (slow, "Hz; the fit needs it"),
                        (dead, "constant")):
        log = variant(edit)
        res = identify_log(log, axis="heave", params=params).axes["heave"].record
        assert res["heave_sensors"] == "height", edit.__name__
        assert words in res["data"]["accel_missing"] and words in res["data"]["accel"]["unused"], edit.__name__
        with pytest.raises(LogError, match="height\\+accel, but"):
            identify_log(log, axis="heave", params=params, heave_sensors="height+accel")
    res = identify_log(path, axis="heave", params=params, heave_sensors="height", sessions=2).axes["heave"].record
    k5 = res["parameters"]["effects.collective_compliance.K5_per_s"]
    assert k5["withheld"] and k5["std"] is None and k5["std_source"] == "undetermined"
    assert "infinite std" in k5["reason"]
    assert res["compliance_test"]["sessions_resolved"] == 0
    assert any("0 of 2 sessions" in w for w in res["warnings"])


def test_imu_with_holes_is_used_where_it_is_complete(stand_log):
    """3-4 % of the IMU missing no longer rejects it: isolated drops are bridged, a 1.2 s hole cuts the
    joint fit to the longest complete stretch, and the report says which; the compliance K6 still
    comes out within 3 sigma of the truth flown."""
    from flightlog.tlog import read_tlog
    from sysid.identify import identify_log

    path, params = stand_log("cli_heave", "heave", {}, duration_s=30.0, seed=2)
    truth_k6 = params["effects.collective_compliance.K6_per_s2"]

    def variant(keep_fn):
        log = read_tlog(path)
        imu = log["HIGHRES_IMU"]
        keep = keep_fn(len(imu["zacc"]))
        for k in list(imu):
            imu[k] = np.asarray(imu[k])[keep]
        return log

    def hole(n):
        keep = np.ones(n, bool)
        keep[100:160] = False  # 1.2 s missing of 30 s: 4 % of the grid
        return keep

    def scattered(n):
        keep = np.ones(n, bool)
        keep[np.arange(7, n - 1, 33)] = False  # 3 % dropped, one sample at a time
        return keep

    res = identify_log(variant(hole), axis="heave", params=params).axes["heave"].record
    assert res["heave_sensors"] == "height+accel"
    used = res["data"]["accel"]["used"]
    assert "longest stretch" in used and "cut" in used
    assert res["data"]["grid"]["t0_s"] >= 3.2 - 1e-9  # the stretch after the hole
    k6 = res["parameters"]["effects.collective_compliance.K6_per_s2"]
    assert abs(k6["mean"] - truth_k6) < 3 * k6["std"], k6

    res = identify_log(variant(scattered), axis="heave", params=params).axes["heave"].record
    assert res["heave_sensors"] == "height+accel"
    assert "whole record" in res["data"]["accel"]["used"] and "interpolated" in res["data"]["accel"]["used"]
    k6 = res["parameters"]["effects.collective_compliance.K6_per_s2"]
    assert abs(k6["mean"] - truth_k6) < 3 * k6["std"], k6
