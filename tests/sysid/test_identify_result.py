"""sysid.result: the typed result of identify_log against its own JSON document and the truth it was made from."""

import json

import numpy as np
import pytest
from sysid_synth import closed_loop_stand, make_log

from sitl.params import load_params
from sysid import physical
from sysid.cli import format_result
from sysid.identify import apply_models, identify_log
from sysid.result import ESTIMATED, WITHHELD, AxisResult, Identification, Parameter

PARAMS = load_params()
I_XX = "body.I_xx_kg_m2"


@pytest.fixture(scope="module")
def roll_result():
    tr = physical.truth(PARAMS, "roll")
    rng = np.random.default_rng(11)
    pwm, y, _ = closed_loop_stand([tr["K"]], [1, tr["a"], 0], 3000, rng, "roll", kp=0.1, amp=0.7, f_hi=2.5)
    log = make_log("roll", pwm, y, rng)
    return log, identify_log(log, axis="roll", params=PARAMS, sessions=2, keep_signals=True)


def test_attributes_are_the_json_documents_numbers(roll_result):
    _, res = roll_result
    assert isinstance(res, Identification) and list(res.axes) == ["roll"]
    ax = res.axes["roll"]
    doc = json.loads(json.dumps(res.to_dict()))  # what identify --json prints (less its "log")
    rec = doc["axes"]["roll"]
    assert list(ax.parameters) == list(rec["parameters"])
    for name, p in ax.parameters.items():
        e = rec["parameters"][name]
        assert p.name == name and p.std_source == e["std_source"]
        assert p.status == (WITHHELD if e.get("withheld") else ESTIMATED)
        assert p.value == e["value"] and p.std == e["std"] and p.reason == e.get("reason")
    assert ax.rms_error == rec["rms_error"] and ax.fit_percent == rec["fit_percent"]
    assert ax.delay_samples == rec["delay_samples"] and ax.output_excitation == rec["output_excitation"]
    assert ax.best_model == rec["best_model"]["name"] and ax.warnings == rec["warnings"]
    assert [(s.t_s[0], s.t_s[1], s.rms_error, s.values, s.std) for s in ax.sessions] == [
        (s["t_s"][0], s["t_s"][1], s["rms_error"], s["parameters"], s["parameters_std"]) for s in rec["sessions"]]
    assert doc["assessment"] == json.loads(json.dumps(res.to_dict()["assessment"]))
    assert not any(k.startswith("_") for k in rec)  # the private signals stay out of the JSON


def test_the_estimate_is_the_truth_within_its_spread(roll_result):
    _, res = roll_result
    p = res["roll"].parameters[I_XX]
    assert p.estimated and p.std_source == "sessions" and res["roll"].withheld == {}
    assert abs(p.value - PARAMS[I_XX]) < 3 * p.std + 0.05 * PARAMS[I_XX]
    assert res["roll"].value(I_XX) == p.value
    with pytest.raises(KeyError, match="no parameter 'body.I_yy_kg_m2'"):
        res["roll"].value("body.I_yy_kg_m2")
    with pytest.raises(KeyError, match="no axis 'pitch' identified; there are roll"):
        res["pitch"]


def test_signals_are_kept_per_session(roll_result):
    _, res = roll_result
    for s in res["roll"].sessions:
        sig = s.signals
        assert sig.t_s.size == sig.u.size == sig.y.size == sig.y_fit.size == sig.y_arx.size > 100
        assert sig.t_s[0] == pytest.approx(s.t_s[0]) and sig.t_s[-1] == pytest.approx(s.t_s[1])
        # the session's RMS error is the constrained model's simulation against the measured output
        assert np.sqrt(np.mean((sig.y - sig.y_fit) ** 2)) * 180 / np.pi == pytest.approx(s.rms_error, rel=1e-6)


def test_json_round_trip_prints_and_applies_alike(roll_result):
    log, res = roll_result
    back = Identification.from_dict(json.loads(json.dumps(res.to_dict())))
    assert back.to_dict() == json.loads(json.dumps(res.to_dict()))
    assert back["roll"].parameters == res["roll"].parameters
    assert format_result(back) == format_result(res) == format_result(res.to_dict())
    a = apply_models(res, log, params=PARAMS)["roll"]
    b = apply_models(back.to_dict()["axes"], log, params=PARAMS)["roll"]
    assert a["rms_error"] == b["rms_error"] and a["rms_error"] < 2 * res["roll"].rms_error


def test_a_withheld_record_has_no_number():
    p = Parameter.from_record(I_XX, {"mean": None, "std": None, "value": None, "withheld": True,
                                     "std_source": "covariance", "reason": "closed loop suspected", "_mean": 0.2})
    assert (p.value, p.std, p.status, p.reason, p.estimated) == (None, None, WITHHELD, "closed loop suspected", False)
    und = Parameter.from_record(I_XX, {"mean": 0.1, "std": float("inf"), "std_source": "undetermined"})
    assert und.estimated and und.value == 0.1 and und.std is None
    ax = AxisResult.from_record("roll", {"parameters": {I_XX: {"mean": None, "std": None, "withheld": True,
                                                              "reason": "r"}}})
    assert ax.withheld == {I_XX: "r"} and ax.sessions == [] and ax.best_model is None
