"""Screening of the discrepancy candidates (sysid.discrepancy.screen).

Oracles: the joint least-squares fit of the parameters and every horizon's initial states (np.linalg.lstsq on the
stacked problem) for the linearised step and the held-out refit; hand-made prediction lists for the selection; the
full fit and held-out score of the same candidate (evaluate_candidate) and the workflow without screening for the
prediction on a flight.
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments.discrepancy_cases import CaseSpec, make_case
from sysid import discrepancy as D
from sysid.discrepancy import screen as S


def _problem(seed=0, h=6, m=48, k=4, p=2):
    rng = np.random.default_rng(seed)
    Sx = rng.standard_normal((h, m, k))
    J = rng.standard_normal((h, m, p))
    e = rng.standard_normal((h, m))
    return rng, Sx, J, e


def test_linear_step_is_the_joint_least_squares_fit_with_the_initial_states():
    """The projected step equals the parameter part of the joint fit of (theta, x_1..x_h) to r - e, and recovers a
    theta that generated the residual exactly."""
    rng, Sx, J, e = _problem()
    h, m, k = Sx.shape
    p = J.shape[-1]
    Q = S.orthonormal_bases(Sx.reshape(h, m // 6, 6, k))
    theta_true = np.array([0.7, -1.3])
    x_true = rng.standard_normal((h, k))
    r_exact = e + J @ theta_true + np.einsum("hmk,hk->hm", Sx, x_true)
    np.testing.assert_allclose(S.linear_step(Q, r_exact, e, J), theta_true, rtol=1e-10)
    # with noise: against the stacked problem [J_j, 0 .. Sx_j .. 0] [theta; x] = r_j - e_j
    r = r_exact + 0.3 * rng.standard_normal((h, m))
    A = np.zeros((h * m, p + h * k))
    for j in range(h):
        A[j * m:(j + 1) * m, :p] = J[j]
        A[j * m:(j + 1) * m, p + j * k:p + (j + 1) * k] = Sx[j]
    joint = np.linalg.lstsq(A, (r - e).reshape(-1), rcond=None)[0]
    np.testing.assert_allclose(S.linear_step(Q, r, e, J), joint[:p], rtol=1e-9)
    assert S.linear_step(Q, r, e, np.zeros((h, m, 0))).shape == (0,)


def test_heldout_change_is_the_refit_of_the_initial_states():
    """The change of the residual after a model change c with each horizon's initial states refitted by least
    squares; a change along the initial-state directions alone changes nothing."""
    rng, Sx, J, e = _problem(1)
    h, m, k = Sx.shape
    Q = S.orthonormal_bases(Sx.reshape(h, m // 6, 6, k))
    r = rng.standard_normal((h, m))
    c = rng.standard_normal((h, m))
    got = S.heldout_change(Q, r, c)
    for j in range(h):
        x = np.linalg.lstsq(Sx[j], r[j] - c[j], rcond=None)[0]
        after = r[j] - c[j] - Sx[j] @ x
        np.testing.assert_allclose(got[j], r[j] - after, atol=1e-10)
    along = np.einsum("hmk,hk->hm", Sx, rng.standard_normal((h, k)))
    np.testing.assert_allclose(S.heldout_change(Q, r, along), S.heldout_change(Q, r, np.zeros_like(r)), atol=1e-10)


def test_to_fit_keeps_the_best_and_the_contenders_then_what_could_still_win():
    preds = [{"excess": 100.0, "t": 12.0}, {"excess": 90.0, "t": 11.0}, {"excess": 40.0, "t": 7.0},
             {"excess": 20.0, "t": 5.0}, {"excess": 30.0, "t": 1.5}, None]
    # first round: the two best, the contender within a factor 3 of the best (40), the one without a prediction
    assert S.to_fit(preds, set(), None, 4.0, 2, 3.0, 2.0) == [0, 1, 2, 5]
    # the best fitted one is significant, predicted at 95: nothing left could beat it within a factor 3
    assert S.to_fit(preds, {0, 1, 2, 5}, 95.0, 4.0, 2, 3.0, 2.0) == []
    # none of them was significant (reference 0): the rest with a predicted z above 4 / 2 are fitted
    assert S.to_fit(preds, {0, 1, 2, 5}, 0.0, 4.0, 2, 3.0, 2.0) == [3]
    # nothing predicted beyond the initial states' own gain: only the two best are fitted
    quiet = [{"excess": -10.0, "t": 30.5}, {"excess": -12.0, "t": 30.3}, {"excess": -30.0, "t": 1.0}]
    assert S.to_fit(quiet, set(), None, 4.0, 2, 3.0, 2.0) == [0, 1]
    assert S.to_fit(quiet, {0, 1}, 0.0, 4.0, 2, 3.0, 2.0) == []


@pytest.fixture(scope="module")
def motor_torque_flight():
    data, model, truth = make_case(CaseSpec(("motor_torque",), seed=200))
    prep = D.prepare(data, model)
    return prep, D.replay(prep, model), model


def test_screening_predicts_the_full_fit_of_the_hidden_effect(motor_torque_flight):
    """motor_torque hidden (30 s hover tour): the screened parameter is its full fit's within 25 %, the predicted z
    is above the threshold as the full fit's, and its predicted excess over refitting the initial states alone is
    the best by far."""
    prep, base, model = motor_torque_flight
    cands = D.candidates(model)
    preds = [D.screen_candidate((prep, base, c)) for c in cands]
    (i,) = [j for j, c in enumerate(cands) if c.name == "motor_torque"]
    full = D.evaluate_candidate((prep, base, cands[i]))
    assert full.significant
    assert preds[i]["theta"][0] == pytest.approx(full.theta[0], rel=0.25)
    assert preds[i]["t"] > prep.options.t_threshold
    others = [p["excess"] for j, p in enumerate(preds) if j != i and p is not None]
    assert preds[i]["excess"] > 3 * max(others)


def test_a_screened_pass_lists_every_candidate_and_fits_the_named_one(motor_torque_flight):
    """evaluate_pass: one entry per candidate (the one-axis delays when their gate opens), the hidden effect fitted
    in full and significant; the screened ones carry their predicted score and z and are not significant."""
    prep, base, model = motor_torque_flight
    cands = D.candidates(model)
    evs = D.evaluate_pass(None, prep, base, cands, D.pass_threshold(prep.options, 0))
    first, variants = D.split_variants(cands)
    labels = [e.candidate.label for e in evs]
    assert labels[:len(first)] == [c.label for c in first] and set(labels) <= {c.label for c in cands}
    best = max((e for e in evs if e.significant), key=lambda e: e.score)
    assert best.candidate.name == "motor_torque" and best.channels and not best.screened
    screened = [e for e in evs if e.screened]
    assert screened and all(not e.significant and np.isfinite(e.score) for e in screened)
    # in the JSON ranking a screened entry has the keys of a fitted one
    assert list(screened[0].ranking_entry(1.0).to_dict()) == list(best.ranking_entry(1.0).to_dict())


@pytest.mark.extended
def test_screening_names_what_the_unscreened_workflow_names(motor_torque_flight):
    """The workflow with and without screening: the same named effect, the same fitted value."""
    prep, base, model = motor_torque_flight
    data = prep.data
    a = D.run(data, model, max_effects=1)
    b = D.run(data, model, max_effects=1, options=D.Options(screen=False))
    assert [e.candidate.label for e in a.named] == [e.candidate.label for e in b.named] == ["motor_torque"]
    np.testing.assert_allclose(a.named[0].theta, b.named[0].theta, rtol=1e-3)
