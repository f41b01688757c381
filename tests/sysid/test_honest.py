"""identify on data it did not make (issue 9, "Honest on foreign data"): findings named in plain words,
physical parameters withheld with their reason, held-out fit against a plain ARX baseline, and
standard deviations that cover the truth.

Oracles: the flown parameter set (sysid.physical.truth), the synthetic transfer functions of
sysid_synth (scipy, independent of sysid), and hand calculations on the schema ranges.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from sysid_synth import closed_loop_stand, make_log

from sitl.params import load_params
from sysid import diagnose, physical, structure
from sysid.cli import format_result
from sysid.identify import LogError, apply_models, identify_log, public

I_XX = "body.I_xx_kg_m2"
R_MAX_RAD = math.radians(30.0)  # the set point logged as a stick: 30 deg = full throw


def _read(path):
    from flightlog.tlog import read_tlog

    return read_tlog(path)


# ---------------------------------------------------------------------------
# the rule for reporting a physical parameter (hand calculations on sitl.params.SCHEMA)
# ---------------------------------------------------------------------------

def test_a_parameter_is_a_value_only_inside_its_range_and_with_a_std_below_its_magnitude():
    assert diagnose.schema_range(I_XX) == (1e-5, 100)
    assert diagnose.schema_range(I_XX + ".from_gain") == (1e-5, 100)  # derived estimates: the same range
    assert diagnose.verdict(I_XX, 0.137, 0.01, []) is None
    assert "outside the parameter file's range 1e-05..100" in diagnose.verdict(I_XX, -184.53, 321.0, [])
    assert "its std is 100 % of its value" in diagnose.verdict(I_XX, 0.1, 0.1, [])
    assert "its std is 51 % of its value" in diagnose.verdict(I_XX, 0.1, 0.051, [])  # the 50 % gate
    assert diagnose.verdict(I_XX, 0.1, 0.05, []) is None
    assert "undetermined" in diagnose.verdict("effects.collective_compliance.K6_per_s2", 5760.0, math.inf, [])
    # not a file parameter: a structure coefficient must be positive
    assert "outside the positive values" in diagnose.verdict("roll.a_per_s", -0.5, 0.16, [])
    assert diagnose.verdict("roll.eq30_chi2", 0.3, 0.0, []) is None
    assert "closed loop" in diagnose.verdict(I_XX, 0.137, 0.01, ["closed loop"])
    out = public(diagnose.apply_verdicts({I_XX: {"mean": -184.53, "std": 321.0, "std_source": "covariance"}}, []))
    assert out[I_XX]["value"] is None and out[I_XX]["mean"] is None and "outside" in out[I_XX]["reason"]
    assert out[I_XX]["std"] is None and out[I_XX]["withheld"] is True  # no number of a withheld parameter
    assert "_mean" not in out[I_XX] and "_std" not in out[I_XX] and "184" not in str(out)


# ---------------------------------------------------------------------------
# closed loop: the virtual pilot's attitude loop, the set point logged as the input
# ---------------------------------------------------------------------------

def _fly_setpoint(path, params, duration_s=20.0, seed=0, amp_rad=math.radians(15.0), lead_s=4.0):
    """Roll stand held by the virtual pilot's attitude loop (scenarios.pilot.StandPilot, flying on the
    tracker readings), which tracks a multisine set point. Returns (set point per logged override, lead)."""
    from experiments.stands import GCS_COMPID, GCS_SYSID, _Link
    from mavlink_bridge.vehicle import Vehicle
    from scenarios import pilot as pl
    from scenarios.maneuvers import design_multisine, multisine
    from sitl.sticks import sticks_to_pwm

    veh = Vehicle(params, stand="roll", seed=seed, tlog=str(path))
    link, gcs = _Link(), mavlink2.MAVLink(None, GCS_SYSID, GCS_COMPID)
    sent = []

    def send(msg, r=0.0):
        if msg.get_type() == "RC_CHANNELS_OVERRIDE":
            sent.append(r)
        veh.receive(link, msg.pack(gcs))

    def pwm_msg(sticks):
        pwm = sticks_to_pwm(sticks, params)
        return mavlink2.MAVLink_rc_channels_override_message(1, 1, *[int(round(pwm.get(c, 1500))) for c in range(1, 9)])

    pilot = pl.StandPilot(pl.design_axis(pl.stand_model(params, "roll"), "roll",
                                         weights=pl.Weights.from_params(params)))
    design = design_multisine(duration_s, np.random.default_rng(seed), f_min_hz=0.1, f_max_hz=1.0, n_trials=2)
    send(pwm_msg({"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0}))
    send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    for k in range(int(round((lead_s + duration_s) / 0.02))):
        tel = veh.telemetry()
        t = tel.time_s
        if not pilot.active and t >= 0.6:
            pilot.start()
        r = float(multisine(t - lead_s, amp_rad, design)) if t >= lead_s else 0.0
        eul = np.array(tel.measurement.euler_rad, float)
        eul[0] -= r  # the pilot holds (reading - set point) at zero: it tracks the set point
        send(pwm_msg(pilot.step(t, tel.measurement.pos_I_m, eul)), r)
        veh.advance_to(int(round((k + 1) * 0.02 * 1e6)))
    veh.tlog.close()
    return np.array(sent), lead_s


@pytest.fixture(scope="module")
def setpoint_flight(tmp_path_factory):
    params = load_params()
    path = tmp_path_factory.mktemp("honest") / "roll_setpoint.tlog"
    sent, lead = _fly_setpoint(path, params)
    log = _read(path)
    ov = dict(log["RC_CHANNELS_OVERRIDE"])
    assert len(ov["chan1_raw"]) == sent.size
    ov["chan1_raw"] = np.round(1500 + 500 * sent / R_MAX_RAD).astype(int)
    # the set point logged as the input: the override carries it, and the vehicle's RC_CHANNELS (what the
    # swashplate got) is not in that log
    setpoint = {k: v for k, v in log.items() if k != "RC_CHANNELS"}
    setpoint["RC_CHANNELS_OVERRIDE"] = ov
    return {"stick": log, "setpoint": setpoint, "window": (lead, 1e9), "params": params}


def test_closed_loop_setpoint_input_is_named_and_reports_no_inertia(setpoint_flight):
    """The issue's test: sticks that command an attitude controller. The set point as the input gives a
    2nd-order response without the integrator; identify says so and reports no inertia."""
    f = setpoint_flight
    res = identify_log(f["setpoint"], axis="roll", params=f["params"], window_s=f["window"],
                       input="RC_CHANNELS_OVERRIDE").axes["roll"].record  # the set point, not the swashplate's commands
    codes = [x["code"] for x in res["findings"]]
    assert "closed_loop_response" in codes
    assert any("closed-loop attitude response (2nd order, wn" in w and "not the swashplate" in w
               for w in res["warnings"])
    st = res["structure_test"]
    assert st["likelihood_ratio"] > st["threshold"]
    out = public(res)
    for name in (I_XX, I_XX + ".from_gain", I_XX + ".from_pole", "roll.K", "roll.a_per_s"):
        assert out["parameters"][name]["value"] is None and out["parameters"][name]["mean"] is None
        assert "closed-loop attitude response" in out["parameters"][name]["reason"]
    text = format_result({"axes": {"roll": out}})
    assert "constrained fit K/(s*(s+a)): not a result" in text
    assert f"{I_XX:44s} withheld" in text
    # the best black-box model is still given, and it is not worse than the plain ARX on the held-out part
    best = out["best_model"]
    fits = out["validation"]["fit_percent"]
    assert best["num"] and best["den"]
    assert best["held_out_fit_percent"] >= fits["arx_baseline"]


def test_closed_loop_stick_record_frequency_check_does_not_apply(setpoint_flight):
    """The same flight with the pilot's stick as the input (it flew on the tracker readings): the
    feedback test names closed-loop data, the frequency check says it does not apply (it printed
    "disagree by 65-77 dB" before), and the output-error inertia is still within 3 std of the truth."""
    f = setpoint_flight
    res = identify_log(f["stick"], axis="roll", params=f["params"], window_s=f["window"]).axes["roll"].record
    assert res["feedback_test"]["closed_loop"]
    assert [x["code"] for x in res["findings"]] == ["closed_loop_feedback"]
    fc = res["frequency_check"]
    assert fc["applies"] is False and "biased by the feedback" in fc["reason"]
    assert not any("disagree by" in w for w in res["warnings"])
    est = res["parameters"][I_XX]
    assert est["value"] is not None
    assert abs(est["value"] - f["params"][I_XX]) < 3 * est["std"]
    text = format_result({"axes": {"roll": public(res)}})
    assert "frequency check: does not apply: closed-loop data" in text


# ---------------------------------------------------------------------------
# the project's own stand: held-out fit, no false alarms
# ---------------------------------------------------------------------------

def test_stand_record_held_out_fit_beats_the_plain_arx_and_raises_no_finding(stand_log):
    path, params = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)  # shared with test_qa_regressions
    res = identify_log(_read(path), axis="roll", params=params).axes["roll"].record
    assert res["findings"] == [] and res["warnings"] == []
    assert not res["feedback_test"]["closed_loop"]
    assert res["frequency_check"]["applies"] is True
    val = res["validation"]
    assert "last 30 %" in val["split"] and val["baseline"]["form"].startswith("ARX(2,2)")
    fits = val["fit_percent"]
    assert fits["constrained"] > fits["arx_baseline"] + 20
    assert res["best_model"]["name"] == "constrained"
    assert val["held_out_s"][0] == pytest.approx(val["fit_s"][1] + 0.02)
    assert val["held_out_s"][1] - val["held_out_s"][0] == pytest.approx(0.3 * 40, abs=0.5)


# ---------------------------------------------------------------------------
# synthetic records (sysid_synth): unstable, slow output, clipped, constant, noise
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def roll_truth():
    return physical.truth(load_params(), "roll")


def test_an_unstable_fit_is_never_printed_as_a_result():
    """K/(s(s - 0.5)), held by a PD pilot on the true attitude: the fit finds the right-half-plane pole,
    and neither the negative a, an inertia, nor the diverging simulation's RMS is printed."""
    rng = np.random.default_rng(1)
    pwm, y, _ = closed_loop_stand([1000.0], [1, -0.5, 0], 2000, rng, "roll", kp=2.0, kd=0.3, amp=0.3)
    res = identify_log(make_log("roll", pwm, y, rng), axis="roll", params=load_params()).axes["roll"].record
    unstable = [x for x in res["findings"] if x["code"] == "unstable_fit"]
    assert unstable and unstable[0]["pole_per_s"] == pytest.approx(0.5, abs=0.05)
    assert res["constrained"]["coefficients"]["a"] is None  # withheld: no number of the unstable structure
    assert res["rms_error"] is None and "unstable" in res["rms_error_reason"]
    out = public(res)
    assert all(v["value"] is None for v in out["parameters"].values())
    text = format_result({"axes": {"roll": out}})
    assert "a = -0.5" not in text and "RMS error: not reported: the model is unstable" in text
    assert res["best_model"]["name"] != "constrained"
    # --apply of this model on another record: no absurd RMS, the reason
    rng2 = np.random.default_rng(2)
    pwm2, y2, _ = closed_loop_stand([1000.0], [1, -0.5, 0], 2000, rng2, "roll", kp=2.0, kd=0.3, amp=0.3)
    applied = public(apply_models({"roll": out}, make_log("roll", pwm2, y2, rng2), params=load_params()))
    assert applied["roll"]["rms_error"] is None and "unstable" in applied["roll"]["reason"]
    assert "withheld" in applied["roll"]["reason"]


def test_attitude_at_10_hz_against_a_10_rad_s_pole_is_named(roll_truth):
    rng = np.random.default_rng(4)
    pwm, y, _ = closed_loop_stand([roll_truth["K"]], [1, 10.0, 0], 2000, rng, "roll", kp=0.15, amp=0.8, f_hi=4.0)
    log = make_log("roll", pwm, y, rng)
    full = identify_log(log, axis="roll", params=load_params()).axes["roll"].record
    assert "output_rate_low" not in [x["code"] for x in full["findings"]]  # 50 Hz is enough
    slow = dict(log, ATTITUDE={k: v[::5] for k, v in log["ATTITUDE"].items()})
    res = identify_log(slow, axis="roll", params=load_params()).axes["roll"].record
    f = [x for x in res["findings"] if x["code"] == "output_rate_low"]
    assert f and f[0]["rate_hz"] == pytest.approx(10.0) and "too low for the dynamics" in f[0]["message"]
    assert "SR0_EXTRA1" in f[0]["message"] and "LOG_BITMASK" not in f[0]["message"]  # a tlog: its stream rate
    assert public(res)["parameters"][I_XX]["value"] is None


def test_a_stick_at_its_end_stop_is_named(roll_truth):
    rng = np.random.default_rng(5)
    pwm, y, _ = closed_loop_stand([roll_truth["K"]], [1, roll_truth["a"], 0], 2000, rng, "roll", kp=0.15, amp=1.5)
    at_stop = max(np.mean(pwm == 1000), np.mean(pwm == 2000))
    assert at_stop > diagnose.CLIP_FRACTION
    res = identify_log(make_log("roll", pwm, y, rng), axis="roll", params=load_params()).axes["roll"].record
    f = [x for x in res["findings"] if x["code"] == "input_clipped"]
    assert f and f[0]["fraction"] == pytest.approx(at_stop, abs=0.002) and "end stop" in f[0]["message"]
    assert not f[0]["blocks_physical"]  # the logged input is the clipped one: the fit still holds
    assert res["parameters"]["roll.a_per_s"]["value"] == pytest.approx(roll_truth["a"], rel=0.1)
    # pinned for most of the record: nothing is identified from it
    pinned = np.where(np.arange(pwm.size) < 0.6 * pwm.size, 2000, pwm)
    res = identify_log(make_log("roll", pinned, y, rng), axis="roll", params=load_params()).axes["roll"].record
    assert public(res)["parameters"][I_XX]["value"] is None


def test_a_stick_that_never_moves_and_a_pure_noise_output_are_named():
    rng = np.random.default_rng(6)
    n = 1500
    with pytest.raises(LogError, match="constant"):
        identify_log(make_log("roll", np.full(n, 1500), np.zeros(n), rng), axis="roll", params=load_params())
    with pytest.raises(LogError, match="did not move"):
        identify_log(make_log("roll", np.round(1500 + 200 * np.sin(np.arange(n) * 0.05)).astype(int), np.zeros(n),
                              rng), axis="roll", params=load_params())


# ---------------------------------------------------------------------------
# calibrated standard deviations
# ---------------------------------------------------------------------------

def test_sandwich_std_covers_the_truth_with_coloured_noise():
    """K/(s(s+a)) with AR(1) output noise (rho 0.9, 0.3 deg innovations): the Gauss-Newton std assumes white noise
    and is far too small; the sandwich std covers the truth (RMS z-score about 1). 16 seeds, 20 s each."""
    K, a = 1241.5, 6.84
    z = {"gauss-newton": [], "sandwich": []}
    for seed in range(16):
        rng = np.random.default_rng(100 + seed)
        _, y, u = closed_loop_stand([K], [1, a, 0], 1000, rng, "roll", kp=0.15, amp=0.5)
        e = np.zeros(y.size)
        w = rng.standard_normal(y.size) * math.radians(0.3)
        for k in range(1, y.size):
            e[k] = 0.9 * e[k - 1] + w[k]
        for mode in z:
            structure.COVARIANCE = mode
            try:
                oe = structure.StructuredOE(kind="integrator_pole", nk=0, theta0=[a], local=True).fit(u, y + e)
            finally:
                structure.COVARIANCE = "sandwich"
            z[mode].append((oe.params_["a"] - a) / oe.std_["a"])
    rms = {m: float(np.sqrt(np.mean(np.square(v)))) for m, v in z.items()}
    assert rms["gauss-newton"] > 1.8, rms
    assert 0.6 < rms["sandwich"] < 1.5, rms
