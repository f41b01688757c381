"""Verdicts of the discrepancy workflow (issue 13, items 1-2): the final localisation is a re-run's, no channel
made worse, later passes and null parameters, and the excitation report (what the flight could have shown).

Oracles: the hidden truth of the designed flights (experiments/discrepancy_cases.py) and a re-run of the workflow
with the parameter file it wrote.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments.discrepancy_cases import FLIGHTS, CaseSpec, make_case
from sitl import layout as L
from sitl.params import load_params
from sitl.trim import trim_hover
from sysid import discrepancy as D


@pytest.fixture(scope="module")
def motor_torque_case():
    """motor_torque hidden, 30 s hover tour (issue 13: 12/12 such cases said "unexplained residual")."""
    data, model, truth = make_case(CaseSpec(("motor_torque",), seed=200))
    return data, model, truth, D.run(data, model, max_effects=1)


def test_final_localisation_is_what_a_rerun_with_the_updated_file_finds(motor_torque_case):
    """Before: "motor torque: K_m = 0.1628 +- 0.0033; unexplained residual in pitch, yaw, x, y" with a final yaw
    excess of 0.19 rad (fit -169 %), while a re-run with params_updated said "no significant discrepancy"."""
    data, model, truth, res = motor_torque_case
    assert [ev.candidate.name for ev in res.named] == ["motor_torque"], D.verdict(res)
    rerun = D.run(data, res.params_out, max_effects=0)
    for c in D.CHANNELS:
        for key in ("rms", "noise_rms", "excess_rms", "fit_pct", "whiteness_p"):
            assert res.final_localisation.channels[c][key] == pytest.approx(
                rerun.localisation.channels[c][key], rel=1e-9, abs=1e-12), (c, key)
    assert res.final_localisation.flagged == rerun.localisation.flagged == []
    assert res.unexplained == []
    assert D.verdict(res).startswith("motor torque: K_m_Nm_per_deg") and "unexplained" not in D.verdict(res)
    assert D.verdict(rerun) == "no significant discrepancy"
    # and the fitted value is the truth's within its (2 sigma) uncertainty or 5 %
    got, std = res.named[0].theta[0], res.named[0].std[0]
    true = truth["effects.motor_torque.K_m_Nm_per_deg"]
    assert abs(got - true) <= max(2 * std, 0.05 * true)


def test_a_channel_made_worse_beyond_noise_blocks_the_naming():
    """worse_channels on residuals built with a known degradation: heave gets a 2 cm error on top of 1.3 cm
    noise (the issue's cyclic-only delay named "servo delay": heave excess 0.69 -> 2.08 cm); a change at the
    noise level on pitch is no degradation."""
    rng = np.random.default_rng(1)
    h, n = 40, 50
    sigma = np.array([0.0127] * 3 + [np.radians(2.0)] * 3)
    rb = rng.standard_normal((h, n, 6)) * sigma
    ra = rb.copy()
    ra[:, :, 2] += 0.02 * np.sin(np.linspace(0, 3, n))[None, :]           # heave: systematic, 1.6x noise
    ra[:, :, 4] += 0.02 * sigma[4] * rng.standard_normal((h, n))          # pitch: 2 % of the noise
    ym = np.zeros((h, n, 6))
    before, after = D.channel_metrics(rb, ym), D.channel_metrics(ra, ym)
    D.common_noise_floor(before, after)
    wb = np.sum((rb / sigma) ** 2, axis=1)
    wa = np.sum((ra / sigma) ** 2, axis=1)
    delta = (rb - ra) / sigma
    assert D.worse_channels(wb, wa, delta, before, after, D.CHANNELS, D.Options()) == ["heave"]
    # the same comparison with the roles swapped: heave improved, nothing worse
    assert D.worse_channels(wa, wb, -delta, after, before, D.CHANNELS, D.Options()) == []


def test_the_refit_lengths_run_from_the_refit_horizon_down_to_the_long_pass():
    """A named effect is refitted on the longest of these that has four training horizons (the K_g bias falls
    as 1 / horizon length); never on the pass's own length or shorter."""
    from sysid.discrepancy.workflow import refit_lengths

    assert refit_lengths(D.Options(), 1.0) == [4.0, 3.0, 2.0]
    assert refit_lengths(D.Options(), 2.0) == [4.0, 3.0]
    assert refit_lengths(D.Options(refit_horizon_s=0.0), 1.0) == [2.0]
    assert refit_lengths(D.Options(refit_horizon_s=0.0), 2.0) == []
    assert refit_lengths(D.Options(long_horizon_s=0.0), 1.0) == [4.0]


def test_later_passes_and_null_parameters():
    """A later pass must beat a higher threshold; the issue's spurious third effects are null at 3 sigma."""
    opt = D.Options()
    t = [D.pass_threshold(opt, k) for k in range(3)]
    assert t[0] == opt.t_threshold and t[0] < t[1] < t[2]
    from scipy import stats
    assert stats.norm.sf(t[2]) == pytest.approx(stats.norm.sf(opt.t_threshold) / 3, rel=1e-9)
    assert D.parameters_null([0.000195], [9.5e-05], opt.null_sigma)      # hinge_offset l_r_m
    assert D.parameters_null([0.0035], [0.0017], opt.null_sigma)         # servo_delay tau_s
    assert not D.parameters_null([0.114], [0.0032], opt.null_sigma)
    # a servo delay pinned at the fit's lower limit (5 ms, the shortest a 20 ms frame shows) is as small as the
    # fit goes: null (the detection-power grid named "servo delay: tau_s = 0.005001 +- 0.00095" for 20 Hz servos)
    tau = D.Candidate("servo_delay", ("effects.servo_delay.tau_s",))
    assert list(D.null_values(tau)) == [0.005]
    assert D.parameters_null([0.005001], [0.00095], opt.null_sigma, D.null_values(tau))
    assert not D.parameters_null([0.005001], [0.00095], opt.null_sigma)
    assert not D.parameters_null([0.0388], [0.00066], opt.null_sigma, D.null_values(tau))


def test_excitation_report_predicts_what_the_flight_showed(motor_torque_case):
    """The report of the given model predicts the held-out z of the hidden motor_torque at its true strength
    (linear in the strength) within a factor 2 of the z the workflow measured, and calls it detectable."""
    data, model, truth, res = motor_torque_case
    prep0, base0 = res.replays[0]
    rep = D.excitation_report(prep0, base0, model)
    (mt,) = [e for e in rep.effects if e.name == "motor_torque"]
    key = "effects.motor_torque.K_m_Nm_per_deg"
    s_true = truth[key] / model[key]
    z_pred = mt.z_at_file_strength * s_true
    z_seen = res.named[0].t
    assert 0.5 * z_seen <= z_pred <= 2.0 * z_seen, (z_pred, z_seen)
    assert mt.minimum[key] < truth[key] and mt.detectable_at_file_strength
    # the verdict carries the report of the final model, in the JSON too (a new key; the old ones kept)
    doc = json.loads(json.dumps(res.to_json()))
    assert {"named_effects", "unexplained", "verdict", "final_localisation"} <= set(doc)
    names = {e["name"] for e in doc["excitation"]["effects"]}
    assert names == {c.name for c in D.candidates(res.params_out)} and "motor_torque" not in names
    assert all(isinstance(t, str) and "this flight" in t for t in doc["excitation"]["text"])


@pytest.mark.extended
def test_no_discrepancy_says_what_the_flight_could_not_show():
    """fuselage_drag hidden on the hover tour (issue 13: missed silently, 0/3): nothing is named, and the report
    says the drag areas needed exceed the truth, with the speed the flight reached."""
    data, model, truth = make_case(CaseSpec(("fuselage_drag",), seed=5))
    res = D.run(data, model, max_effects=1)
    assert not res.named, D.verdict(res)
    (fd,) = [e for e in res.excitation.effects if e.name == "fuselage_drag"]
    for key, v in fd.minimum.items():
        assert v > truth[key], (key, v, truth[key])
    assert not fd.detectable_at_file_strength
    assert "fuselage_drag would need CdA_x_m2 >" in fd.text and "speed never above" in fd.text
    assert res.excitation.flight["speed_max_m_s"] < 4.0


def test_a_cyclic_only_delay_is_named_a_cyclic_delay_and_no_channel_gets_worse():
    """Issue 13: a 160 ms delay on the cyclic alone was named "servo delay: tau_s = 0.114 +- 0.0032" (all four
    servos), and on held-out data heave went from 0.69 to 2.08 cm and yaw from 0.8 to 1.5 deg. With the per-axis
    candidates it is the cyclic delay, near its truth, and no channel's held-out excess rises beyond noise."""
    spec = CaseSpec(("servo_delay",), seed=300,
                    truth_values=(("effects.servo_delay.axes", "cyclic"), ("effects.servo_delay.tau_s", 0.16)))
    data, model, truth = make_case(spec)
    res = D.run(data, model, max_effects=1)
    assert [ev.candidate.label for ev in res.named] == ["servo_delay (axes=cyclic)"], D.verdict(res)
    ev = res.named[0]
    tau, std = ev.theta[0], ev.std[0]
    assert abs(tau - 0.16) <= max(3 * std, 0.15 * 0.16), (tau, std)
    for c, ba in ev.channels.items():
        assert ba["after"]["excess_rms"] <= ba["before"]["excess_rms"] + 0.25 * ba["after"]["noise_rms"], c
    assert "axes = cyclic" in D.verdict(res)


@pytest.mark.parametrize("k_g", [0.1])
def test_a_tail_gyro_far_below_the_files_value_is_named_near_its_truth(k_g):
    """Issue 13's detection-power grid: a tail gyro hidden at 0.25x and 0.5x of the file's K_g (0.4) was flagged
    in yaw and not named: the candidate fit started at 0.4, every Gauss-Newton step overshot below zero and was
    rejected, and the fit ended where it began. It now also starts from 0.25x, 0.5x and 2x of the file's value
    (sysid.discrepancy.fit.START_SCALES) and names the gyro near the hidden value."""
    spec = CaseSpec(("tail_gyro",), seed=5001, truth_values=(("effects.tail_gyro.K_g_Nms_per_rad", k_g),))
    data, model, truth = make_case(spec)
    assert model["effects.tail_gyro.K_g_Nms_per_rad"] == 0.4 and not model.effect_enabled("tail_gyro")
    res = D.run(data, model, max_effects=1)
    assert [ev.candidate.name for ev in res.named] == ["tail_gyro"], D.verdict(res)
    v, s = res.named[0].theta[0], res.named[0].std[0]
    assert abs(v - k_g) <= max(3 * s, 0.15 * k_g), (v, s)


def test_an_unexplained_residual_masks_a_small_effect_in_the_excitation_report():
    """A 0.75 m/s wind (0.25x of the file's 3 m/s) is named on the hover tour; with the file's Dryden gusts on
    top (a random process no replay fits) it is not, and heave and x are flagged (detection-power grid, seeds
    5000-5002). The excitation report of the given model used to say both flights could show it (its floor
    was the tracker noise alone); a candidate must also explain half of its main channel's residual beyond the
    noise, and stand out from zero by three sandwich sigmas, which the gusts' horizon-to-horizon spread
    inflates. So the gusty flight's report now says the wind would not show, and why. The report of the clean
    flight still says it shows (there the residual to explain is the wind's own)."""
    from experiments.discrepancy_cases import power_spec

    def wind_entry(name):
        data, model, truth = make_case(power_spec(name, 0.25, 5000, "designed"))
        prep = D.prepare(data, model)
        entry = next(e for e in D.excitation_report(prep, D.replay(prep, model), model).effects if e.name == "wind")
        return entry, truth["effects.wind.north_m_s"] / model["effects.wind.north_m_s"]

    entry, s_true = wind_entry("wind")
    assert entry.strength_min < s_true == 0.25, entry.text
    entry, s_true = wind_entry("edit:gusty_wind")
    assert entry.strength_min > s_true == 0.25, entry.text
    why = {"unexplained residual": "must explain 50 % of the model's unexplained",
           "horizon-to-horizon spread": "varies from horizon to horizon beyond the noise"}
    assert entry.limited_by in why and why[entry.limited_by] in entry.text, entry.text


def test_the_excitation_report_says_when_a_flight_cannot_tell_two_candidates_apart():
    """Second-order servos at half the file's bandwidths (servo_dynamics at 2x) on the plain 30 s hover: the grid
    named "servo delay (axes=all)" in 3/3 seeds while the report said servo_dynamics would show. The report now
    asks that a candidate out-score its nearest other candidate by two sigma: the part of its change that the
    delay cannot produce is too small on this flight, so it says it would not show, and names the delay."""
    from experiments.discrepancy_cases import power_spec

    data, model, truth = make_case(power_spec("servo_dynamics", 2.0, 5000, "hold"))
    prep = D.prepare(data, model)
    rep = D.excitation_report(prep, D.replay(prep, model), model)
    entry = next(e for e in rep.effects if e.name == "servo_dynamics")
    assert entry.limited_by == "nearest candidate" and entry.nearest == "servo_delay (axes=all)", entry.text
    assert entry.strength_min > 2.0 and not entry.detectable_at_file_strength
    assert "to be told from servo_delay (axes=all)" in entry.text


def test_the_separation_bound_replays_a_nonlinear_neighbour_at_its_matching_strength():
    """The ground effect at 1x on the plain hover is named 3/3 (detection-power grid). Against the wind at its
    file's 3 m/s the linear separation bound said it would need 3.5x to be told apart: at that strength the
    wind's inflow changes heave much like the ground effect. The wind that would match it is far weaker, and a
    weak wind does not change heave that way (drag and inflow go with the airspeed squared). Replayed at that
    strength, the wind no longer decides, and the report says the flight shows the ground effect."""
    from experiments.discrepancy_cases import power_spec

    data, model, truth = make_case(power_spec("ground_effect", 1.0, 5000, "hold"))
    prep = D.prepare(data, model)
    entry = next(e for e in D.excitation_report(prep, D.replay(prep, model), model).effects
                 if e.name == "ground_effect")
    assert entry.limited_by != "nearest candidate" and entry.detectable_at_file_strength, entry.text


def test_a_misaligned_tracker_is_named_sensor_bias():
    """A tracker whose attitude reads 1 deg of roll and -1 deg of pitch off (sensor_bias in the truth, measurement
    side): before, sensor_bias was no candidate and nothing was named; now it is, with the biases near the truth."""
    spec = CaseSpec(("sensor_bias",), seed=400, truth_values=(("effects.sensor_bias.roll_bias_deg", 1.0),
                                                               ("effects.sensor_bias.pitch_bias_deg", -1.0)))
    data, model, truth = make_case(spec)
    res = D.run(data, model, max_effects=1)
    assert [ev.candidate.name for ev in res.named] == ["sensor_bias"], D.verdict(res)
    ev = res.named[0]
    for k, v, s in zip(ev.candidate.parameters, ev.theta, ev.std, strict=True):
        assert abs(v - truth[k]) <= max(3 * s, 0.15), (k, v, s, truth[k])
    assert D.verdict(res).startswith("sensor bias: roll_bias_deg")


def test_the_sandwich_covers_a_fit_whose_residual_is_correlated_within_horizons():
    """parameter_covariance against Monte Carlo: a linear fit over 40 horizons of 50 frames whose noise is AR(1)
    with rho = 0.9 inside each horizon. The Gauss-Newton std (white-noise formula) is about sqrt((1 + rho) /
    (1 - rho)) ~ 4 times too small; the clustered sandwich matches the spread of the estimates over the draws."""
    rng = np.random.default_rng(7)
    G, n, rho = 40, 50, 0.9
    t = np.linspace(0.0, 1.0, n)
    J = np.stack([np.column_stack([np.ones(n), np.sin(3 * t + j)]) for j in range(G)])   # (G, n, 2)
    H = np.einsum("gni,gnj->ij", J, J)
    est, gn, sw = [], [], []
    for _ in range(300):
        e = np.zeros((G, n))
        e[:, 0] = rng.standard_normal(G)
        for k in range(1, n):
            e[:, k] = rho * e[:, k - 1] + math.sqrt(1 - rho ** 2) * rng.standard_normal(G)
        theta = np.linalg.solve(H, np.einsum("gni,gn->i", J, e))
        r = e - np.einsum("gni,i->gn", J, theta)
        gj = np.einsum("gni,gn->gi", J, r)
        cov = D.parameter_covariance(H, gj, float(np.sum(r ** 2) / (G * n - 2)))
        est.append(theta)
        gn.append(cov["gauss_newton"])
        sw.append(cov["sandwich"])
    spread = np.std(est, axis=0)
    assert np.all(np.mean(gn, axis=0) < 0.4 * spread)
    np.testing.assert_allclose(np.mean(sw, axis=0), spread, rtol=0.15)


def test_the_rotor_speed_candidate_fits_the_governor_and_keeps_the_hover():
    """The rotor_speed candidate fits the governor gain alone; its set speed follows the gain (TIED_PARAMETERS) so
    that the rotor hovers at the file's governed speed whatever gain is fitted: the flight then determines the
    governor's stiffness from the load changes, not from the hover trim. Oracle: the trim of the file's governor
    (K_gov 0.3, 1217.6 rpm). The trims differ only through the collective the governor changes between the
    trims with and without it (3e-4 deg: 1e-5 deg of collective, 2e-6 of the speed at a tenth of the gain)."""
    p = load_params()
    key = "effects.rotor_speed.governor_gain_Nm_s_per_rad"
    by_name = {c.name: c for c in D.candidates(p)}
    assert by_name["rotor_speed"].parameters == (key,)
    assert by_name["servo_dynamics"].parameters == tuple(f"effects.servo_dynamics.{a}_bandwidth_hz"
                                                         for a in ("cyclic", "collective", "tail"))
    tr0 = trim_hover(p.with_values({"effects.rotor_speed.enabled": True}))
    for K in (0.1, 0.3, 1.0):
        upd = {"effects.rotor_speed.enabled": True, key: K}
        upd.update(D.TIED_PARAMETERS["rotor_speed"](p, upd))
        tr = trim_hover(p.with_values(upd))
        assert tr.state[L.X_OMR] == pytest.approx(tr0.state[L.X_OMR], rel=1e-5), K
        assert tr.commands[2] == pytest.approx(tr0.commands[2], abs=1e-4), K
        if K == 0.3:
            assert upd["effects.rotor_speed.setpoint_rpm"] == pytest.approx(1217.6, rel=1e-12)
        else:   # the speed loop's droop K_m delta_o / K_gov, at 4.88 deg
            droop = upd["effects.rotor_speed.setpoint_rpm"] - tr0.state[L.X_OMR] * 60 / (2 * math.pi)
            assert droop == pytest.approx(0.178 * 4.88 / K * 60 / (2 * math.pi), rel=2e-3), K


@pytest.mark.extended
@pytest.mark.timeout(1200)
@pytest.mark.parametrize("effect", ["rotor_speed", "servo_dynamics"])
def test_the_governor_and_the_servo_dynamics_are_named_on_the_load_flight(effect):
    """At the file's values (1x), on the load flight (120 s, 3x multisine, collective doubled): named as
    themselves, not as a servo delay, with the fitted parameters within 3 sigma of the truth (docs/discrepancy.md,
    "Detection power"; before: rotor_speed nothing, servo_dynamics "servo delay (axes=all)")."""
    data, model, truth = make_case(CaseSpec((effect,), seed=5002, **FLIGHTS[effect]))
    res = D.run(data, model, max_effects=1)
    assert [ev.candidate.label for ev in res.named] == [effect], D.verdict(res)
    ev = res.named[0]
    for k, v, s in zip(ev.candidate.parameters, ev.theta, ev.std, strict=True):
        assert abs(v - model[k]) <= 3 * s, (k, v, s, model[k])
    (rep,) = [e for e in D.excitation_report(*res.replays[0], model).effects if e.name == effect]
    assert rep.detectable_at_file_strength, rep.text
