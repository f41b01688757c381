"""The steady wind as a discrepancy candidate, and the excitation report of a strength that is not linear in its
effect (issue 13, "the report says shows, and it is shown").

Oracles: the hidden truth of the designed flights (experiments/discrepancy_cases.py), and the report's own
bounds recomputed by hand from the entry it returns.
"""

from __future__ import annotations

import math

import pytest

from experiments.discrepancy_cases import make_case, power_prediction, power_spec
from sysid import discrepancy as D


def _wind_entry(report):
    return next(e for e in report.effects if e.name == "wind")


def _first_pass(name, strength, seed, design):
    """The cell's flight, the given model, the truth, and the workflow's first pass (prep, base) on it."""
    data, model, truth = make_case(power_spec(name, strength, seed, design))
    prep = D.prepare(data, model)
    return data, model, truth, prep, D.replay(prep, model)


def _wind(model):
    return next(c for c in D.candidates(model) if c.name == "wind")


def test_a_weak_wind_on_the_plain_hover_is_fitted_from_its_second_start(monkeypatch):
    """0.75 m/s from the north (0.25x the file's 3 m/s), plain 30 s hover, seed 5000 (detection-power grid). From
    the file's 3 m/s alone the fit ended in a local minimum (north -0.27, east -1.21 m/s, z 0.8) and nothing was
    named. Started also from a quarter of the file's wind (candidates.PER_FLIGHT_STARTS), the first pass's fit
    is within 3 sigma of the truth, and it fits the training horizons better than the fit from 3 m/s alone (a
    lower minimum of the same cost). The grid then names it, north 0.745 +- 0.020 m/s (docs/discrepancy.md)."""
    from sysid.discrepancy.candidates import PER_FLIGHT_STARTS
    from sysid.discrepancy.fit import fit_candidate

    data, model, truth, prep, base = _first_pass("wind", 0.25, 5000, "hold")
    cand = _wind(model)
    assert cand.parameters == ("effects.wind.north_m_s", "effects.wind.east_m_s")
    fit = fit_candidate(prep, base, cand)
    (north, east), (s_north, s_east) = fit.theta, fit.std
    assert abs(north - truth["effects.wind.north_m_s"]) <= 3 * s_north, (north, s_north)
    assert abs(east) <= 3 * s_east, (east, s_east)
    monkeypatch.setitem(PER_FLIGHT_STARTS, "wind", ())
    alone = fit_candidate(prep, base, cand)
    assert alone.train_cost > fit.train_cost, (alone.theta, alone.train_cost, fit.train_cost)


def test_a_gusty_hover_is_not_said_to_show_a_wind_it_cannot_show():
    """The gusty-wind edit at 0.25x (a steady 0.75 m/s under the file's Dryden gusts), plain hover, seed 5001. The
    report said the wind would show (s_min 0.16): its null bound took the wind's change at the file's 3 m/s, and
    the east component's column for a 3 m/s step. Nothing was named: the fit's sandwich std of the north wind
    was 0.8 m/s on 1 s horizons. Now the bounds are taken again at the strength they give (the change per unit
    strength there, the east column for a tenth of the strength), with 95 % power: the report says the gusts'
    horizon-to-horizon spread hides the wind, and the first pass's fit of the wind agrees: both its components
    are within 3 sigma of zero, so it could not be named. The grid's prediction (power_prediction) is this
    report's."""
    from sysid.discrepancy.fit import fit_candidate

    job = ("edit:gusty_wind", 0.25, 5001, "hold")
    data, model, truth, prep, base = _first_pass(*job)
    entry = _wind_entry(D.excitation_report(prep, base, model))
    s_true = truth["effects.wind.north_m_s"] / model["effects.wind.north_m_s"]
    assert s_true == 0.25 and entry.strength_min > s_true, entry.text
    assert entry.limited_by == "horizon-to-horizon spread", entry.text
    pred = power_prediction(job, (data, model, truth), (prep, base))
    assert pred["strength_min"] == entry.strength_min and not pred["shows"], pred
    cand = _wind(model)
    fit = fit_candidate(prep, base, cand)
    assert D.parameters_null(fit.theta, fit.std, D.Options().null_sigma, D.null_values(cand)), (fit.theta, fit.std)


def test_the_report_names_with_95_percent_power():
    """A candidate without a strength parameter (rotor_speed, switched on at the file's values) is limited by the
    noise on the negative control's hover tour (nothing hidden, seed 5000): its s_min is the held-out z's
    threshold plus power_z standard deviations of its noise (the entry's noise_spread, 1 for white noise, at
    least 1), over g / 2 (hand calculation from the entry's own gain and spread)."""
    data, model, truth = make_case(power_spec("none", 1.0, 5000, "designed"))
    prep = D.prepare(data, model)
    rep = D.excitation_report(prep, D.replay(prep, model), model)
    opt = D.Options()
    noise_limited = [e for e in rep.effects if e.limited_by == "noise" and not e.parameters]
    assert noise_limited, [(e.name, e.limited_by) for e in rep.effects]
    for e in noise_limited:
        assert e.noise_spread >= 1.0
        assert e.strength_min == pytest.approx(2.0 * (opt.t_threshold + opt.power_z * e.noise_spread) / e.gain_norm,
                                               rel=1e-12)
        assert e.detectable_at_file_strength == (e.strength_min <= 1.0)
    assert math.isclose(opt.power_z, 1.645)


@pytest.mark.parametrize("job, shows", [(("wind", 1.0, 5000, "designed"), True),
                                        (("edit:gusty_wind", 0.5, 5000, "designed"), False)])
def test_the_reports_noise_spread_is_that_of_the_residual_beyond_the_true_effect(job, shows):
    """The report's noise_spread of the wind (excitation._spread through its ``beyond``) against the same spread
    computed here from the residual the flight leaves beyond the true wind: the given model with the hidden
    steady wind switched in at its true value, initial states refitted (evaluate_model), in noise units with each
    horizon's initial-state directions projected out (written out here), along the report's own change per unit
    strength at its s_min. On the steady 3 m/s wind of the hover tour the residual beyond it is the tracker noise
    (a spread near 1; a linear fit of the wind to the given model's residual left 12.7, its overshoot to 1.24x
    and the wind's change with the airspeed squared): the report says the wind shows, and the grid names it 3/3.
    Under the Dryden gusts (0.5x: a steady 1.5 m/s) the gusts remain beyond the wind, the held-out z is noisier
    than white noise, and the report says it would not show at 0.5x (named in 1 of the 3 seeds; at seed 5000
    the fit explained 49 % of the heave excess where 50 % is asked)."""
    import numpy as np

    from sysid.discrepancy.candidates import params_for
    from sysid.discrepancy.excitation import _spread
    from sysid.discrepancy.fit import candidate_model, evaluate_model
    from sysid.discrepancy.replay import sampled_mask, simulate, subset
    from sysid.discrepancy.statistics import heldout_noise_floor

    data, model, truth, prep, base = _first_pass(*job)
    entry = _wind_entry(D.excitation_report(prep, base, model))
    s_true = truth["effects.wind.north_m_s"] / model["effects.wind.north_m_s"]
    assert s_true == job[1] and (entry.strength_min <= s_true) == shows, entry.text
    opt = prep.options
    te = subset(np.flatnonzero(~prep.train & base.ok), opt.max_eval_horizons)
    mask = sampled_mask(prep, te)
    w = 1.0 / heldout_noise_floor(prep, base.residual(prep)[te], mask)
    Q = [np.linalg.qr((base.Sx[j] * w[None, :, None]).reshape(-1, base.Sx.shape[-1]))[0] for j in te]

    def noise_units(x, j):
        v = np.where(mask[j][:, None], x * w[None, :], 0.0).reshape(-1)
        return v - Q[j] @ (Q[j].T @ v)

    cand = _wind(model)
    north = model["effects.wind.north_m_s"]
    kq, pq = candidate_model(prep, cand, np.array([north * entry.strength_min, 0.0]))
    Y1, ok1 = simulate(pq, kq, base.X0[te], te)
    U = [noise_units(Y1[j] - base.Y[te][j], j) / entry.strength_min if ok1[j] else None for j in range(te.size)]
    r_true, ok = evaluate_model(prep, base, params_for(model, cand, np.array([truth["effects.wind.north_m_s"], 0.0])),
                                te)
    E = [noise_units(np.nan_to_num(r_true[j]), j) if ok[j] else None for j in range(te.size)]
    kappa_true = _spread(U, [None if u is None else u[:, None] for u in U], E)[6]
    assert entry.noise_spread == pytest.approx(kappa_true, rel=0.25), (entry.noise_spread, kappa_true)
    assert (kappa_true < 1.5) == shows, kappa_true
