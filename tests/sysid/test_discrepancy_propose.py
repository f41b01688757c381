"""The proposer of designed flights (sysid/discrepancy/propose.py): its family of plans, its prediction, its files
and the command's option. The loop (missed, proposed, flown, named) is tests/experiments/test_discrepancy_loop.py."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from control.flightplan import SPEED_MAX_M_S, STICK_AMPLITUDE_MAX, DesignedFlight, fly_plan
from experiments.discrepancy_flights import TOUR, fly
from heli_sitl import cli
from scenarios.maneuvers import DEFAULT_AMPLITUDE
from sitl.params import load_params
from sysid import discrepancy as D
from sysid.discrepancy import propose as P
from sysid.discrepancy.data import DiscrepancyError


def test_family_within_the_limits_cheapest_first():
    # the layer's copies of the manoeuvre module's 1x amplitudes and the hover tour are those
    assert P.BASE_AMPLITUDE == DEFAULT_AMPLITUDE
    assert P.HOVER_TOUR == TOUR
    for kind in ("speed", "compliance", "load", "hover", "tour"):
        plans = P.ladder(kind, seed=3)
        assert 2 <= len(plans) <= P.MAX_PLANS
        costs = [P.plan_cost(p) for p in plans]
        assert costs == sorted(costs) and len(set(costs)) == len(costs)
        for p in plans:
            assert 30.0 <= p.duration_s <= 180.0
            assert all(0 < g.speed_m_s <= SPEED_MAX_M_S for g in p.legs)
            assert all(0 <= a <= STICK_AMPLITUDE_MAX for a in p.excitation.amplitude.values())
            assert p.excitation.seed == 3
            assert DesignedFlight.from_dict(p.to_dict()) == p   # a valid plan file


def test_hover_ladder_holds_the_take_off_point():
    # the tracker bias's plans: no legs (the pilot holds the take-off point), the 1x multisine, the plans' height
    assert P.KIND["sensor_bias"] == "hover" and "hover" in P.OWN_LADDER
    plans = P.ladder("hover", seed=4)
    for plan in plans:
        assert plan.legs == () and plan.takeoff_height_m == P.HEIGHT_M
        assert plan.excitation.amplitude == P.BASE_AMPLITUDE
        assert "a hover over the take-off point" in P._plan_words(plan)
    plan = plans[0]
    f = fly_plan(load_params(), DesignedFlight(8.0, plan.takeoff_height_m, plan.legs, True, plan.excitation))
    # oracle: the set point stays over the take-off point; the readings within the multisine's sway of it
    assert np.max(np.hypot(f["pos_I_m"][:, 0], f["pos_I_m"][:, 1])) < 0.3


def _fake_job_result(names):
    """A workflow Result with only what propose_flight reads: the report's entries of ``names`` above the target."""
    entries = [SimpleNamespace(candidate=n, name=n, error=None, strength_min=2.0, parameters={},
                               limited_by="noise", nearest=None) for n in names]
    return SimpleNamespace(excitation=SimpleNamespace(error=None, effects=entries, flight={}), lookalikes=[],
                           named=[], params_out=load_params(),
                           prep=SimpleNamespace(options=None, attitude_only=False))


def test_own_ladder_effect_takes_no_plan_flown_for_another(monkeypatch):
    # the wind (speed kind) is proposed for first; a fake report says its fast-leg plan would show the tracker
    # bias too (0.3), the hover only from 90 s (0.45): the bias keeps to its own ladder and gets the 90 s hover
    def predict(model, plan, noise, options=None, seed=0, executor=None, meta=None, attitude_only=False):
        bias = 0.3 if plan.legs else (0.45 if plan.duration_s >= 90.0 else 0.6)
        return SimpleNamespace(effects=[SimpleNamespace(candidate="wind", error=None, strength_min=0.1),
                                        SimpleNamespace(candidate="sensor_bias", error=None, strength_min=bias)]), {}

    monkeypatch.setattr(P, "predict", predict)
    monkeypatch.setattr(P, "log_noise_floor", lambda res: (0.0127, 2.0))
    data = SimpleNamespace(meta={})
    res = _fake_job_result(["wind", "sensor_bias"])
    props = {q.candidate: q for q in P.propose_flight(res, data, seed=2)}
    bias = props["sensor_bias"]
    assert bias.plan.legs == () and bias.plan.duration_s == 90.0 and bias.reached
    assert bias.strength_min == 0.45 and bias.plans_flown == 2
    # without the rule it would have taken the wind's 60 s legs (cheaper than the 90 s hover, 0.3 predicted)
    monkeypatch.setattr(P, "OWN_LADDER", ())
    bias = {q.candidate: q for q in P.propose_flight(res, data, seed=2)}["sensor_bias"]
    assert bias.plan.legs and bias.plan.duration_s == 60.0 and bias.strength_min == 0.3


def test_plan_paths_and_bad_files(tmp_path):
    assert [str(p) for p in P.plan_paths(tmp_path / "plan.json", 3)] == [
        str(tmp_path / "plan.json"), str(tmp_path / "plan-2.json"), str(tmp_path / "plan-3.json")]
    P.check_plan_path(tmp_path / "plan.json")   # a new file in a writable directory
    for bad, words in ((tmp_path, "is a directory"), (tmp_path / "nowhere" / "plan.json", "no such directory")):
        with pytest.raises(DiscrepancyError, match=words) as exc:
            P.check_plan_path(bad)
        assert "\n" not in str(exc.value)
    log = tmp_path / "flight.tlog"
    log.write_bytes(b"")
    with pytest.raises(DiscrepancyError, match="is an input file"):
        P.check_plan_path(log, inputs=(log,))


@pytest.fixture
def heli(monkeypatch):
    if "sysid.discrepancy.cli" not in cli.COMMAND_MODULES:
        monkeypatch.setattr(cli, "COMMAND_MODULES", cli.COMMAND_MODULES + ("sysid.discrepancy.cli",))
    return cli.main


def test_bad_plan_path_is_one_line_before_the_analysis(tmp_path, heli, capsys):
    log = tmp_path / "flight.tlog"
    log.write_bytes(b"not read: the plan path is checked first")
    rc = heli(["discrepancy", str(log), "--out", str(tmp_path / "out"),
               "--propose-flight", str(tmp_path / "missing" / "plan.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "no such directory" in err and "Traceback" not in err


def test_propose_flight_is_for_one_log_not_a_batch(tmp_path, heli, capsys):
    logs = [tmp_path / "a.tlog", tmp_path / "b.tlog"]
    for log in logs:
        log.write_bytes(b"")
    rc = heli(["discrepancy", *map(str, logs), "--out", str(tmp_path / "batch"),
               "--propose-flight", str(tmp_path / "plan.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--propose-flight: for one log only" in err


def test_log_noise_floor_is_the_trackers(tmp_path):
    # oracle: the simulated tracker's white noise (sitl.sensors) is what the floor measures, within its sampling
    # error, and a model fitting the log leaves nothing else
    p = load_params()
    noisy = p.with_values({"sensors.position_noise_m": 0.02, "sensors.attitude_noise_deg": 1.0})
    data = fly(noisy, duration_s=20.0, seed=9400)
    res = D.run(data, p, max_effects=0)
    pos, att = P.log_noise_floor(res)
    assert pos == pytest.approx(0.02, rel=0.1)
    assert att == pytest.approx(1.0, rel=0.1)


def test_predict_is_the_workflows_report_on_the_plan_flown():
    # the prediction of a plan is the excitation report of the same flight prepared and replayed as the workflow
    # does on a log (the independent path: fly_plan + run's own first pass)
    p = load_params().with_values({"effects.fuselage_drag.enabled": False})
    plan = P.ladder("tour", seed=1)[0]
    plan = DesignedFlight(20.0, plan.takeoff_height_m, plan.legs, True, plan.excitation)
    noise = (0.0127, 2.0)
    rep, fx = P.predict(p, plan, noise, seed=5)
    sim = p.with_values({"sensors.position_noise_m": noise[0], "sensors.attitude_noise_deg": noise[1]})
    f = fly_plan(sim, plan, seed=5)
    data = D.FlightData(f["t_s"], f["sticks"], f["pos_I_m"], f["euler_rad"], f["armed"])
    res = D.run(data, p, max_effects=0)
    mine = {e.candidate: e.strength_min for e in rep.effects}
    theirs = {e.candidate: e.strength_min for e in res.excitation.effects}
    assert mine.keys() == theirs.keys() and "fuselage_drag" in mine
    for k, v in mine.items():
        assert (math.isinf(v) and math.isinf(theirs[k])) or v == pytest.approx(theirs[k], rel=1e-9)
    assert fx["speed_max_m_s"] == pytest.approx(res.excitation.flight["speed_max_m_s"], rel=1e-12)
    assert np.isfinite(list(mine.values())).any()


def test_propose_writes_plans_that_load_and_the_json_key(tmp_path):
    # fuselage drag hidden on the 30 s hover tour: missed (speed never above ~2.6 m/s); the proposal reaches the
    # target on a faster flight, and its file loads back with the prediction in it
    p = load_params()
    model = p.with_values({"effects.fuselage_drag.enabled": False})
    data = fly(p, duration_s=30.0, seed=9401)
    res = D.run(data, model, max_effects=1)
    assert not any(ev.candidate.name == "fuselage_drag" for ev in res.named)
    props = P.propose_flight(res, data, effects=("fuselage_drag",), seed=9401)
    assert [q.candidate for q in props] == ["fuselage_drag"]
    q = props[0]
    assert q.strength_min_log > P.TARGET_STRENGTH   # why it was proposed
    assert q.reached and q.strength_min <= P.TARGET_STRENGTH
    assert q.flight["speed_max_m_s"] > 2.0 * res.excitation.flight["speed_max_m_s"]
    for k, v in q.parameters.items():
        assert q.minimum[k] == pytest.approx(q.strength_min * v)
    written = P.write_proposals(props, tmp_path / "plan.json")
    assert written == [str(tmp_path / "plan.json")] and q.file == written[0]
    back = DesignedFlight.load(tmp_path / "plan.json")
    assert back == q.plan and back.effects == ("fuselage_drag",)
    assert back.predicted["fuselage_drag"]["strength_min"] == pytest.approx(q.strength_min)
    text = (tmp_path / "plan.json.txt").read_text()
    assert "fuselage_drag" in text and "m/s" in text and q.reason in text
    res.proposals = [x.to_dict() for x in props]
    doc = json.loads(json.dumps(res.to_json()))
    assert doc["proposals"][0]["candidate"] == "fuselage_drag"
    res.proposals = None
    assert "proposals" not in res.to_json()   # unchanged without the option


def test_cli_propose_flight_writes_plans_summaries_and_json(tmp_path, heli, capsys):
    # the command end to end on a headless-vehicle tlog: every plan the JSON names exists, loads, serves the
    # effects it lists and has its summary beside it; the document keeps the documented schema
    from discrepancy_schema import check as check_schema

    from experiments.discrepancy_flights import fly_tlog

    log = tmp_path / "flight.tlog"
    fly_tlog(log, load_params(), duration_s=20.0, seed=9402)
    plan = tmp_path / "plan.json"
    rc = heli(["discrepancy", str(log), "--out", str(tmp_path / "out"), "--max-effects", "1",
               "--propose-flight", str(plan), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert check_schema(doc) == []
    props = doc["proposals"]
    assert props and all(q["strength_min_log"] > P.TARGET_STRENGTH for q in props)
    files = list(dict.fromkeys(q["file"] for q in props))
    assert files[0] == str(plan) and files == [str(p) for p in P.plan_paths(plan, len(files))]
    for f in files:
        back = DesignedFlight.load(f)
        served = [q for q in props if q["file"] == f]
        assert set(back.effects) == {q["name"] for q in served}
        assert set(back.predicted) == {q["candidate"] for q in served}
        assert "Why this flight:" in open(f + ".txt").read()
    assert json.loads((tmp_path / "out" / "discrepancy.json").read_text()) == doc
