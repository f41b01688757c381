"""The issue's accuracy targets on stand tlogs made by the simulator (quasi-steady flybar, paper tracker noise).

Every tlog is flown by the real vehicle (mavlink_bridge.vehicle.Vehicle) and read
back with flightlog.tlog.read_tlog; the truth is the parameter set flown and
its analytic structure (sitl.analytic via sysid.physical.truth). Records are 120 s
(three times the paper's 40 s per axis): at 40 s the per-session standard deviation
of I_xx and I_zz is 4-7 % (measured; Table 2's own spread is 7-22 %), too close to
the 5-10 % targets for one session to test them (docs/identification.md).
"""

import math

import numpy as np
import pytest

from sysid import physical
from sysid.identify import identify_log

ATT_NOISE_DEG = 2.0
POS_NOISE_M = 0.5 * 0.0254

I_XX, I_YY, I_ZZ = "body.I_xx_kg_m2", "body.I_yy_kg_m2", "body.I_zz_kg_m2"
K_G = "effects.tail_gyro.K_g_Nms_per_rad"
K5, K6 = "effects.collective_compliance.K5_per_s", "effects.collective_compliance.K6_per_s2"

CASES = [
    # name, axis, parameter updates relative to the defaults (factor), {parameter: tolerance}
    ("roll_default", "roll", {}, {I_XX: 0.10}),
    ("roll_Ixx_plus30", "roll", {I_XX: 1.3}, {I_XX: 0.10}),
    ("pitch_Iyy_minus30", "pitch", {I_YY: 0.7}, {I_YY: 0.10}),
    ("yaw_Izz_minus30_Kg_plus30", "yaw", {I_ZZ: 0.7, K_G: 1.3}, {I_ZZ: 0.05, K_G: 0.05}),
    ("yaw_Izz_plus30_Kg_minus30", "yaw", {I_ZZ: 1.3, K_G: 0.7}, {I_ZZ: 0.05, K_G: 0.05}),
]


def _scaled(factors):
    from sitl.params import load_params

    p = load_params()
    return {k: p[k] * f for k, f in factors.items()}


@pytest.mark.parametrize("name,axis,factors,targets", CASES, ids=[c[0] for c in CASES])
def test_targets_roll_pitch_yaw(stand_log, name, axis, factors, targets):
    path, params = stand_log(name, axis, _scaled(factors))
    res = identify_log(path, axis=axis, params=params).axes[axis].record
    for pname, tol in targets.items():
        est = res["parameters"][pname]
        truth = params[pname]
        err = est["mean"] / truth - 1
        assert abs(err) < tol, f"{pname}: {est['mean']:.5g} vs truth {truth:.5g} ({100 * err:+.1f} %)"
        # and the reported uncertainty is honest: the error is within 3 of its standard deviations
        assert abs(est["mean"] - truth) < 3 * est["std"] + 1e-12
    # RMS error of the identified transfer function <= 1.2 x the tracker noise (2 deg)
    assert res["rms_error_unit"] == "deg"
    assert res["rms_error"] <= 1.2 * ATT_NOISE_DEG
    # the simplified coefficients against eq. (30) / section 4.2 of the flown parameters
    tr = physical.truth(params, axis)
    coef = res["constrained"]["coefficients"]
    assert coef["a"] == pytest.approx(tr["a"], rel=0.10)


HEAVE_MOVED = {"effects.ground_effect.strength": 0.7, K5: 27.7 * 1.3, K6: 5760 * 0.7}
_HEAVE_RESULTS: dict = {}


def _heave(stand_log, name, updates, heave_sensors="auto"):
    """(heave result, params) of a stand log; one identification per log and sensor choice, shared by the
    tests that assert different things of the same result."""
    path, params = stand_log(name, "heave", updates)
    key = (name, heave_sensors)
    if key not in _HEAVE_RESULTS:
        _HEAVE_RESULTS[key] = identify_log(path, axis="heave", params=params,
                                           heave_sensors=heave_sensors).axes["heave"].record
    return _HEAVE_RESULTS[key], params


#: the heave stand with moved parameters, for these two tests in the extended run only (-m extended): the default run
#: keeps the shipped model's case of each and the moved model in the IMU test, so the suite fits the 2-core
#: machine's 10 minutes
_HEAVE_CASES = [("heave_default", {}), pytest.param("heave_moved", HEAVE_MOVED, marks=pytest.mark.extended)]


@pytest.mark.parametrize("name,updates", _HEAVE_CASES, ids=["default", "moved"])
def test_targets_heave_slow_pair(stand_log, name, updates):
    res, params = _heave(stand_log, name, updates)
    tr = physical.truth(params, "heave")
    P = res["parameters"]
    assert P["heave.K1_per_s"]["mean"] == pytest.approx(tr["K1"], rel=0.10)
    assert P["heave.K2_per_s2"]["mean"] == pytest.approx(tr["K2"], rel=0.10)
    assert res["rms_error_unit"] == "m"
    assert res["rms_error"] <= 1.2 * POS_NOISE_M


@pytest.mark.parametrize("name,updates", [("heave_default", {}), ("heave_moved", HEAVE_MOVED)],
                         ids=["default", "moved"])
def test_heave_compliance_with_the_imu_meets_the_targets(stand_log, name, updates):
    """The same stand logs hold the vehicle's HIGHRES_IMU (0.05 m/s^2 RMS accelerometer noise by
    default): fitted on height and vertical acceleration jointly, K3K4, K5 and K6 come within the
    10 % target, K1 and K2 stay within it, and the model explains the acceleration down to its noise."""
    res, params = _heave(stand_log, name, updates)
    assert res["heave_sensors"] == "height+accel"
    tr = physical.truth(params, "heave")
    P = res["parameters"]
    for pname, key in (("heave.K3K4_m_per_s4_deg", "K"), (K5, "K5"), (K6, "K6"), ("heave.K1_per_s", "K1"),
                       ("heave.K2_per_s2", "K2")):
        err = P[pname]["mean"] / tr[key] - 1
        assert abs(err) < 0.10, f"{pname}: {P[pname]['mean']:.5g} vs truth {tr[key]:.5g} ({100 * err:+.1f} %)"
    acc_noise = params["sensors.accel_noise_m_s2"]
    assert res["accel"]["rms_error"] <= 1.2 * acc_noise
    assert res["rms_error"] <= 1.2 * POS_NOISE_M
    # the height-only fit of the same record is still reported (the paper's experiment)
    assert set(res["parameters_height_only"]) == set(P)


@pytest.mark.parametrize("name,updates", _HEAVE_CASES, ids=["default", "moved"])
def test_heave_compliance_from_height_alone_is_undetermined_and_reported_so(stand_log, name, updates):
    """The paper's experiment, tracker only (--heave-sensors height): K5, K6 (and so K3K4 = K3 K4,
    K4 = gain K6) are not identifiable from 0.5 in RMS height data within the stand's linear range;
    the 12 Hz compliance mode moves the height by about a millimetre (docs/identification.md,
    finding 3). What is asserted is that the tool says so: the likelihood-ratio test finds the pair
    unresolved, K3K4, K5 and K6 are reported undetermined (std inf -> null) in the parameters and
    in the constrained fit, a warning names them, and the static gain K3K4 / K6, which the height
    does determine, is within 10 % of the flown model's."""
    path, params = stand_log(name, "heave", updates)
    res = identify_log(path, axis="heave", params=params, heave_sensors="height").axes["heave"].record
    assert res["heave_sensors"] == "height" and "accel" not in res
    assert res["compliance_test"]["resolved"] is False
    assert res["compliance_test"]["statistic"] < res["compliance_test"]["threshold"]
    P = res["parameters"]
    for pname in ("heave.K3K4_m_per_s4_deg", K5, K6):  # withheld: no number, the reason "undetermined"
        assert P[pname]["withheld"] and P[pname]["std"] is None, (pname, P[pname])
        assert "infinite std" in P[pname]["reason"]
    assert all(res["constrained"]["coefficients"][k] is None and res["constrained"]["std"][k] is None
               for k in ("K", "K5", "K6"))
    assert any("does not resolve the collective compliance" in w for w in res["warnings"])
    tr = physical.truth(params, "heave")
    static = P["heave.K3K4_over_K6_m_per_s2_deg"]
    assert static["mean"] == pytest.approx(tr["K"] / tr["K6"], rel=0.10)
    assert math.isfinite(static["std"])


TEN = {  # axis: [(parameter, Table 2 relative spread)]
    "yaw": [(I_ZZ, 0.00234 / 0.0323), (K_G, 0.0104 / 0.400)],
    "roll": [(I_XX, 0.0228 / 0.137)],
}


@pytest.mark.extended
@pytest.mark.parametrize("axis", ["yaw", "roll"])
def test_ten_sessions(stand_log, axis):
    """Table 2's form: ten sessions of one record (here 10 x 40 s, the paper's stand duration; the
    paper cut 10 minutes into ten). The spread is of the order of Table 2's (I_xx 16.6 %, I_zz 7.2 %,
    K_g 2.6 % relative): within one order of magnitude (measured: 2-5 times smaller, the simulator
    has no unmodelled dynamics; docs/identification.md). The mean covers the truth: the truth lies
    within the mean +- 3 standard errors (a 99.7 % interval; the noise-free test below shows there is
    no structural bias to hide)."""
    # the pilot-like multisine (the accuracy tests use the designed bang-bang input on yaw)
    path, params = stand_log(f"{axis}_10x40s", axis, {}, duration_s=400.0, seed=3, pilot={"kind": "multisine"})
    res = identify_log(path, axis=axis, sessions=10, params=params).axes[axis].record
    assert len(res["sessions"]) == 10
    for pname, table2_rel in TEN[axis]:
        est = res["parameters"][pname]
        assert est["std_source"] == "sessions"
        rel = est["std"] / est["mean"]
        assert table2_rel / 10 < rel < table2_rel * 10, f"{pname}: spread {100 * rel:.2f} %"
        # the mean covers the truth
        assert abs(est["mean"] - params[pname]) < 3 * est["std"] / math.sqrt(10)
        # the reported std is the sample std over the sessions...
        vals = np.array([s["parameters"][pname] for s in res["sessions"]])
        assert np.std(vals, ddof=1) == pytest.approx(est["std"])
        # ...and it agrees with what each session's own covariance claims (honest uncertainties)
        claimed = np.median([s["parameters_std"][pname] for s in res["sessions"]])
        assert 0.5 < est["std"] / claimed < 2.0
    for s in res["sessions"]:
        assert s["rms_error"] <= 1.2 * ATT_NOISE_DEG


@pytest.mark.parametrize("axis,names", [("roll", [I_XX]), ("yaw", [I_ZZ, K_G])])
def test_noise_free_stand_data_give_the_truth_exactly(stand_log, axis, names):
    """Oracle: with the tracker noise switched off, the whole path (vehicle, tlog, reader,
    resampling, fit) returns the flown parameters to 1e-6: no structural bias anywhere."""
    quiet = {"sensors.attitude_noise_deg": 1e-9, "sensors.position_noise_m": 1e-9}
    path, params = stand_log(f"{axis}_noise_free", axis, quiet, duration_s=30.0)
    res = identify_log(path, axis=axis, params=params).axes[axis].record
    for n in names:
        assert res["parameters"][n]["mean"] == pytest.approx(params[n], rel=1e-6)
    assert res["rms_error"] < 1e-5


def test_blade_fidelity_finding(stand_log):
    """On `blade` data the flybar lag is real (not eq. 27's quasi-steady tilt): the paper's
    integrator+pole structure still fits to the noise level, but its I_xx is far from the truth.
    This records the finding (docs/identification.md); the numbers are asserted as measured ranges."""
    path, params = stand_log("roll_blade", "roll", {}, duration_s=120.0, fidelity="blade", flybar="first_harmonic")
    res = identify_log(path, axis="roll", params=params).axes["roll"].record
    err = res["parameters"][I_XX]["mean"] / params[I_XX] - 1
    assert err < -0.25  # measured: about -42 %
    assert res["rms_error"] <= 1.2 * ATT_NOISE_DEG  # the residual does not reveal it
    # ...but the coefficients do: the fitted pole is far from eq. (30)'s
    tr = physical.truth(params, "roll")
    assert res["constrained"]["coefficients"]["a"] > 1.3 * tr["a"]


@pytest.mark.extended  # a 40 s free flight with the virtual pilot and two fits (~25 s)
def test_coupled_pitch_and_roll_run(stand_log, tmp_path_factory):
    """Table 1's coupled experiment: the single-axis models identified on the roll and pitch stands,
    applied to a free flight with both cyclic inputs excited (virtual pilot flying from the tracker).
    Oracle: the true linear models (eq. 30 of the flown parameters) applied the same way; the
    identified models do as well, and the error is reported (docs/identification.md)."""
    import json

    from experiments.stands import fly_coupled
    from sysid.identify import apply_models

    models = {}
    for axis, name in (("roll", "roll_default"), ("pitch", "pitch_default")):
        path, params = stand_log(name, axis, {})
        models[axis] = identify_log(path, axis=axis, params=params).to_dict()["axes"][axis]
    path = tmp_path_factory.mktemp("coupled") / "coupled.tlog"
    _, t_ex, t_end = fly_coupled(path, params, duration_s=40.0, seed=0)
    applied = apply_models(models, path, params=params, window_s=(t_ex, t_end))
    truth_models = json.loads(json.dumps(models))
    for axis in truth_models:
        tr = physical.truth(params, axis)
        truth_models[axis]["constrained"]["coefficients"] = {"K": tr["K"], "a": tr["a"]}
    oracle = apply_models(truth_models, path, params=params, window_s=(t_ex, t_end))
    for axis in ("roll", "pitch"):
        rms = applied[axis]["rms_error"]
        assert math.isfinite(rms) and rms > 0
        assert rms <= 1.05 * oracle[axis]["rms_error"]
        assert rms <= 1.2 * ATT_NOISE_DEG
