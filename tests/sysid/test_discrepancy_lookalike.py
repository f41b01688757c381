"""Look-alikes (issue 26, item 3): two significant candidates whose scores are within the noise of the score are
told apart by the held-out evidence, or declared in the verdict with both fits (sysid/discrepancy/lookalike.py).

Oracles: hand numbers for the rule; the workflow's white-noise statistic (gain 2 e'c + |c|^2, std 2|c|) by Monte
Carlo; Parseval for the bands; the analytic first- and second-order servo responses; the hidden truth of the
cases (experiments/discrepancy_cases.py, seeds no other test uses).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from discrepancy_schema import check

from experiments.discrepancy_cases import CaseSpec, make_case
from sitl.params import load_params
from sysid import discrepancy as D
from sysid.discrepancy.localise import BANDS_HZ
from sysid.discrepancy.lookalike import (
    clustered_std,
    evidence_z,
    pair_rule,
    pair_statistics,
    servo_path,
    servo_separation,
)
from sysid.discrepancy.replay import sampled_mask
from sysid.discrepancy.results import Evaluation, HeldOutResiduals
from sysid.discrepancy.statistics import heldout_noise_floor


def test_the_pair_rule_on_hand_numbers():
    """(pair, decided, winner) of the rule, z required 2."""
    # the case: the lag leads by its BIC penalty (score z 2.26), the data do not tell (evidence z -0.4)
    assert pair_rule(154.0, 147.1, 3.04, -0.4, 2.0) == (True, False, None)
    # a lead beyond noise on the score and on the evidence: no pair
    assert pair_rule(100.0, 50.0, 5.0, 12.0, 2.0) == (False, False, "a")
    # a score lead beyond noise that is the penalty alone (the evidence within noise): a pair, declared
    assert pair_rule(100.0, 90.0, 3.0, 1.5, 2.0) == (True, False, None)
    # within the score's noise, but the evidence says a (beyond 2 std): told apart, a
    assert pair_rule(10.0, 9.0, 3.0, 3.0, 2.0) == (True, True, "a")
    # the best score's lead is its penalty, and the evidence says b beyond noise: told apart, b
    assert pair_rule(10.0, 9.0, 3.0, -2.5, 2.0) == (True, True, "b")
    # the evidence: the larger of the whole-spectrum and band-weighted z when they agree, none when they do not
    assert evidence_z(2.07, 1.51) == 2.07 and evidence_z(1.23, 2.53) == 2.53 and evidence_z(-0.12, 0.2) == 0.0
    # the clustered std of a sum: sqrt(G/(G-1) sum (d - mean)^2) = sqrt(4/3 * 5) for 1, 2, 3, 4
    assert clustered_std(np.array([1.0, 2.0, 3.0, 4.0])) == pytest.approx(math.sqrt(4 / 3 * 5.0))


def test_the_servo_paths_are_the_analytic_lag_and_second_order_servo():
    """servo_path against the hand forms: a first-order lag of 40 ms has gain 1/sqrt(2) and phase -45 deg at
    1/(2 pi tau) = 3.98 Hz; a second-order servo of 5 Hz -3 dB bandwidth (damping 0.7) has gain 1/sqrt(2) at 5 Hz
    and phase -90 deg at its natural frequency; the tail of a cyclic-only lag is untouched."""
    p = load_params()
    f_lag = 1.0 / (2 * math.pi * 0.04)
    lag = p.with_values({"effects.servo_delay.enabled": True, "effects.servo_delay.tau_s": 0.04,
                         "effects.servo_delay.axes": "cyclic"})
    h = servo_path(lag, np.array([f_lag]))
    assert abs(h["roll"][0]) == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    assert math.degrees(np.angle(h["pitch"][0])) == pytest.approx(-45.0, abs=1e-9)
    assert h["tail"][0] == 1.0 and h["collective"][0] == 1.0
    srv = p.with_values({"effects.servo_dynamics.enabled": True, "effects.servo_dynamics.cyclic_bandwidth_hz": 5.0,
                         "effects.servo_dynamics.damping_ratio": 0.7})
    assert abs(servo_path(srv, np.array([5.0]))["roll"][0]) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    wn = D_omega_n(5.0, 0.7)
    assert math.degrees(np.angle(servo_path(srv, np.array([wn / (2 * math.pi)]))["roll"][0])) == \
        pytest.approx(-90.0, abs=1e-9)
    sep = servo_separation(lag, srv)
    assert sep["axis"] in ("roll", "pitch", "collective", "tail")
    assert sep["difference"] == pytest.approx(
        max(np.max(np.abs(servo_path(lag)[a] - servo_path(srv)[a])) for a in ("roll", "pitch", "collective", "tail")))
    assert servo_separation(p, p) is None


def D_omega_n(bw, zeta):
    from sitl.servo import omega_n_from_bandwidth

    return omega_n_from_bandwidth(bw, zeta)


@pytest.fixture(scope="module")
def short_prep():
    """A real 12 s flight prepared on 1 s horizons (the residuals below are synthetic, the horizons real)."""
    from experiments.discrepancy_flights import fly

    p = load_params()
    data = fly(p, duration_s=12.0, seed=6301)
    return D.prepare(data, p)


def _evaluations(prep, rng, c_scale):
    """Two Evaluations on the held-out horizons: a's residual the white floor noise e, b's e + c with c a 5 Hz
    pitch oscillation of ``c_scale`` noise std (plus a 2 Hz one in roll of half that; both periodic over the
    1 s horizon)."""
    te = np.flatnonzero(~prep.train)
    n = prep.n
    sig = prep.sigma
    t = np.arange(n) * 0.02
    e = rng.standard_normal((te.size, n, 6)) * sig
    c = np.zeros((te.size, n, 6))
    c[:, :, 4] = c_scale * sig[4] * np.sqrt(2) * np.sin(2 * np.pi * 5.0 * t)[None, :]
    c[:, :, 3] = 0.5 * c_scale * sig[3] * np.sqrt(2) * np.sin(2 * np.pi * 2.0 * t + 0.3)[None, :]
    t0 = prep.data.t_s[prep.K0[te]]
    before = e + 3 * c
    cands = D.candidates(prep.params)
    a = Evaluation(cands[0], score=10.0, residuals=HeldOutResiduals(before, e, t0))
    b = Evaluation(cands[1], score=9.0, residuals=HeldOutResiduals(before, e + c, t0))
    return a, b, e, c


def test_the_pair_statistic_is_the_workflows_gain_and_noise_and_its_bands_add_up(short_prep):
    """On synthetic residuals (a right: white noise of the floor; b: that plus a known c): the gain difference is
    |r_b|^2 - |r_a|^2 in noise units (hand sum), the bands add up to it (Parseval), a 5 Hz difference falls in the
    3-8 Hz band and a 2 Hz one in the 1-3 Hz band, and over 200 noise draws the z has mean |c|/2 and std 1 (the
    workflow's 2|c| noise)."""
    prep = short_prep
    rng = np.random.default_rng(6302)
    a, b, e, c = _evaluations(prep, rng, 0.3)
    st = pair_statistics(prep, a, b)
    te = np.flatnonzero(~prep.train)
    assert st["horizons"] == te.size
    sig = heldout_noise_floor(prep, a.residuals.before, sampled_mask(prep, te))
    hand = float(np.sum(((e + c) / sig) ** 2 - (e / sig) ** 2))
    assert st["gain_difference"] == pytest.approx(hand, rel=1e-9)
    assert sum(v["gain_difference"] for v in st["bands"].values()) == pytest.approx(hand, rel=1e-9)
    assert len(st["bands"]) == len(BANDS_HZ)
    assert max(st["bands"], key=lambda k: st["bands"][k]["difference"]) == "3-8 Hz"
    assert st["bands"]["3-8 Hz"]["channel"] == "pitch"
    assert st["bands"]["1-3 Hz"]["channel"] == "roll"
    for quiet in ("0-1 Hz", "8-25 Hz"):
        assert st["bands"][quiet]["difference"] < 1e-9 * st["difference"]
    zs, wz, norm, ez = [], [], [], []
    for _ in range(200):
        a, b, e, c = _evaluations(prep, rng, 0.3)
        s = pair_statistics(prep, a, b)
        zs.append(s["gain_z"])
        wz.append(s["weighted_z"])
        norm.append(s["difference"])
        ez.append(s["expected_z"])
    zs, wz = np.array(zs), np.array(wz)
    assert abs(np.mean(zs) - np.mean(norm) / 2) < 0.25
    assert 0.8 < np.std(zs) < 1.2
    # the bands weighted by what each shows: white noise, so about the whole spectrum's z (weights 1/4 where the
    # white std holds), its mean the expected z and its std 1
    assert abs(np.mean(wz) - np.mean(ez)) < 0.3
    assert 0.8 < np.std(wz) < 1.2


@pytest.fixture(scope="module")
def servo_dynamics_case():
    """Issue 26's look-alike: servo_dynamics hidden at the file's 5/5/8 Hz on the 30 s hover tour (seed 6100)."""
    data, model, truth = make_case(CaseSpec(("servo_dynamics",), seed=6100))
    return data, model, D.run(data, model, max_effects=1)


def test_hidden_servo_dynamics_is_named_or_declared_with_both_fits(servo_dynamics_case):
    """Before: "servo delay: tau_s = 0.04169 +- 0.0015, axes = all", servo_dynamics also significant and behind by
    its BIC penalty alone (147.1 against 154.0). Now: servo_dynamics named, or the pair declared with both fits
    and the truth (the file's bandwidths) within 3 sigma of the servo_dynamics fit, the record JSON as documented,
    and the separating flight's band spanning the servo bandwidth and the lag's corner 1/(2 pi tau)."""
    data, model, res = servo_dynamics_case
    v = D.verdict(res)
    named = [ev.candidate.label for ev in res.named]
    if named == ["servo_dynamics"]:
        return
    assert named == ["servo_delay (axes=all)"], v
    (rec,) = [r for r in res.lookalikes if set(r.names) == {"servo_delay (axes=all)", "servo_dynamics"}]
    assert not rec.decided and rec.winner is None
    assert v.startswith("servo_delay (axes=all) and servo_dynamics cannot be told apart on this flight: either "
                        "servo delay: tau_s = "), v
    assert "servo dynamics: cyclic_bandwidth_hz = " in v
    fit = rec.fits[rec.names.index("servo_dynamics")]
    for k, val in fit["parameters"].items():
        assert abs(val - model[k]) <= 3 * fit["uncertainty"][k], (k, val, fit["uncertainty"][k], model[k])
    tau = rec.fits[rec.names.index("servo_delay (axes=all)")]["parameters"]["effects.servo_delay.tau_s"]
    lo, hi = rec.separating["servo"]["band_hz"]
    assert lo <= min(5.0, 1 / (2 * math.pi * tau)) and hi >= max(5.0, 1 / (2 * math.pi * tau))
    doc = json.loads(json.dumps(res.to_json()))
    assert [p for p in check(doc) if "lookalikes" in p] == []   # the record as docs/discrepancy.md documents it
    assert doc["lookalikes"][0]["names"] == rec.names


def test_hidden_servo_delay_is_still_named_servo_delay():
    """servo_delay hidden (tau drawn from 20-60 ms) on the 30 s hover tour (seed 6200): named servo delay, not
    declared a look-alike of the servo dynamics, tau within 3 sigma of the truth."""
    data, model, truth = make_case(CaseSpec(("servo_delay",), seed=6200))
    res = D.run(data, model, max_effects=1)
    assert [ev.candidate.label for ev in res.named] == ["servo_delay (axes=all)"], D.verdict(res)
    assert not [r for r in res.lookalikes if not r.decided], D.verdict(res)
    ev = res.named[0]
    assert abs(ev.theta[0] - truth["effects.servo_delay.tau_s"]) <= 3 * ev.std[0]
    assert D.verdict(res).startswith("servo delay: tau_s = ")


def test_choose_declares_every_lookalike_within_noise_and_the_verdict_names_them_all(short_prep):
    """Three significant candidates whose held-out residuals differ by far less than the noise: the best score is
    named, both others are declared look-alikes of it (no winner), and the verdict gives all three fits; a fourth
    within the noise of the score but whose residual is worse by 10 noise std on every horizon is told apart."""
    prep = short_prep
    rng = np.random.default_rng(6303)
    te = np.flatnonzero(~prep.train)
    e = rng.standard_normal((te.size, prep.n, 6)) * prep.sigma
    t0 = prep.data.t_s[prep.K0[te]]
    cands = [c for c in D.candidates(prep.params) if c.parameters][:4]

    def ev(i, score, extra):
        c = cands[i]
        theta = np.array([prep.params[k] for k in c.parameters])
        return Evaluation(c, significant=True, score=score, theta=theta, std=0.1 * np.abs(theta) + 1e-3, t=6.0,
                          residuals=HeldOutResiduals(e, e + extra, t0), params=prep.params)

    tiny = 0.02 * prep.sigma * rng.standard_normal((te.size, prep.n, 6))
    bad = np.zeros_like(e)
    bad[:, :, 4] = 10.0 * prep.sigma[4] / math.sqrt(prep.n)   # 10 noise std per horizon on pitch
    evs = [ev(0, 10.0, 0.0), ev(1, 9.5, tiny), ev(2, 9.0, -tiny), ev(3, 8.0, bad)]
    best, recs = D.choose(prep, evs[:3] + evs[3:], D.Options())
    assert best is evs[0]
    declared = [r for r in recs if not r.decided]
    assert sorted(r.names[1] for r in declared) == sorted([cands[1].label, cands[2].label])
    assert all(r.winner is None for r in declared)
    # the fourth's score is within the noise of the score (a lead of 2 against 10 sqrt(G) noise std), its held-out
    # gain is not: told apart, the best named
    (told,) = [r for r in recs if r.decided]
    assert told.names == [cands[0].label, cands[3].label] and told.winner == cands[0].label
    assert told.score_z < 2.0 < told.evidence["evidence_z"]
    assert told.text.startswith(f"{cands[0].label} told from {cands[3].label}")
    res = D.Result([best], [], None, None, [], prep.params, None, prep, lookalikes=recs)
    v = D.verdict(res)
    assert v.startswith(f"{cands[0].label} and ") and "cannot be told apart on this flight" in v
    for c in cands[:3]:
        assert D.describe(next(x for x in evs if x.candidate is c)) in v, v
    assert D.describe(evs[3]) not in v
