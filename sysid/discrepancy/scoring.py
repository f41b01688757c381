"""Step 3, naming: a candidate fitted and scored on the held-out horizons (held-out z, BIC score, explained
fraction, channels made worse) and the thresholds a named effect must pass."""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr, ndtri  # the normal CDF and its inverse (scipy.stats takes a second to import)

from sitl.errors import HeliSitlError
from sitl.params import Params
from sysid.discrepancy.candidates import FIT_LOWER, params_for
from sysid.discrepancy.fit import evaluate_model, fit_candidate
from sysid.discrepancy.options import CH_INDEX, CHANNELS, Options
from sysid.discrepancy.replay import Prepared, ReplayResult, active_channels, measured_h, sampled_mask, subset
from sysid.discrepancy.results import Comparison, Evaluation, HeldOutResiduals
from sysid.discrepancy.statistics import channel_metrics, common_noise_floor, compress, heldout_noise_floor

__all__ = ["channel_z", "compare_models", "evaluate_candidate", "null_values", "parameters_null", "pass_threshold",
           "worse_channels"]


def parameters_null(theta, std, n_sigma: float = 2.0, null=None) -> bool:
    """True when the candidate has continuous parameters and every one is within ``n_sigma`` std of its null
    (finite std; an undetermined std does not count as null). ``null``: the values at which the effect vanishes
    as far as the fit can tell, zero by default (see :func:`null_values`)."""
    theta = np.asarray(theta, float)
    std = np.asarray(std, float)
    if theta.size == 0 or not np.all(np.isfinite(std)):
        return False
    null = np.zeros_like(theta) if null is None else np.asarray(null, float)
    return bool(np.all(np.abs(theta - null) <= n_sigma * std))


def null_values(cand) -> np.ndarray:
    """Per fitted parameter, its null: zero, or the fit's lower limit :data:`FIT_LOWER` where the fit stops
    above zero (a servo delay of 5 ms, the shortest that shows in 20 ms frames, is as small as the fit goes:
    a tau pinned there is no finding; issue 13's grid named "servo delay: tau_s = 0.005001" for 20 Hz servos)."""
    return np.array([FIT_LOWER.get(k, 0.0) for k in cand.parameters], float)


def worse_channels(wb, wa, delta, before, after, channels, opt: Options) -> list:
    """Channels a candidate makes worse beyond noise on the held-out horizons.

    ``wb``, ``wa`` (h, 6): weighted residual sums of squares per horizon and output before and after;
    ``delta`` (h, m, 6): the change of the replayed outputs in noise units. A channel is worse when its
    paired held-out z (the workflow's statistic restricted to that channel) is below ``-opt.worse_z`` and its
    excess RMS rises by more than ``opt.worse_excess_ratio`` x its noise floor (the flagging ratio): a
    significant and material degradation, not a wobble at the noise level.
    """
    out = []
    zc = channel_z(wb, wa, delta, channels)
    for c in channels:
        rise = after[c]["excess_rms"] - before[c]["excess_rms"]
        if zc[c] < -opt.worse_z and rise > opt.worse_excess_ratio * after[c]["noise_rms"]:
            out.append(c)
    return out


def channel_z(wb, wa, delta, channels) -> dict:
    """Per channel, the held-out z of a candidate's gain restricted to that channel (as :func:`worse_channels`)."""
    out = {}
    for c in channels:
        i = CH_INDEX[c]
        d = float(np.nansum(wb[:, i] - wa[:, i]))
        dwd = float(np.nansum(delta[:, :, i] ** 2))
        out[c] = d / (2.0 * math.sqrt(dwd)) if dwd > 0 else 0.0
    return out


def pass_threshold(opt: Options, n_named: int) -> float:
    """The held-out z a candidate must beat after ``n_named`` effects were already named.

    The first pass uses ``opt.t_threshold``; every named effect is one more search of the library, so the
    one-sided tail probability of the threshold is divided by the number of searches made (Bonferroni):
    4.0 -> 4.17 -> 4.26 for the second and third effects.
    """
    if n_named <= 0:
        return float(opt.t_threshold)
    return float(-ndtri(ndtr(-opt.t_threshold) / (n_named + 1)))   # isf(sf(t) / (n + 1)) of the normal


def evaluate_candidate(job) -> Evaluation:
    """Fit one candidate and score it on the held-out horizons (picklable job: (prep, base, cand) or
    (prep, base, cand, t_required), the z to beat: :func:`pass_threshold`)."""
    prep, base, cand = job[:3]
    t_required = job[3] if len(job) > 3 else None
    opt = prep.options
    try:
        fit = fit_candidate(prep, base, cand)
    except (np.linalg.LinAlgError, FloatingPointError, HeliSitlError) as exc:
        return Evaluation(cand, error=str(exc))
    params_new = params_for(prep.params, cand, fit.theta)
    te = subset(np.flatnonzero(~prep.train & base.ok), opt.max_eval_horizons)
    r_after, ok_after = evaluate_model(prep, base, params_new, te)
    r_before = base.residual(prep)[te]
    good = ok_after & np.all(np.isfinite(r_after), axis=(1, 2))
    lost = int((~good).sum())
    if good.sum() < 3:
        return Evaluation(cand, theta=fit.theta, std=fit.std, t=0.0, explained=0.0, params=params_new,
                          lost_horizons=lost, error="the fitted model diverges on the held-out horizons")
    rb, ra = r_before[good], r_after[good]
    ym = measured_h(prep, te)[good]
    mask = sampled_mask(prep, te)[good]
    # the statistics on the frames the log sampled (interpolated frames have correlated noise), on the
    # channels it measures (an attitude-only log: position unweighted)
    rbs, ras = compress(rb, mask), compress(ra, mask)
    # noise floor per output from the residual of the model before (first differences)
    sig = heldout_noise_floor(prep, rb, mask)
    act = prep.active if prep.active is not None else np.ones(6, bool)
    wb = np.nansum((rbs / sig[None, None, :]) ** 2, axis=1)
    wa = np.nansum((ras / sig[None, None, :]) ** 2, axis=1)
    d = (wb - wa).sum(axis=1)
    n_h = d.size
    # Under "the candidate explains nothing" (residual = white noise of the floor sig),
    # the held-out gain d = 2 e'W delta - delta'W delta has standard deviation 2 sqrt(delta'W delta),
    # delta = change of the replayed outputs: z = sum(d) / (2 sqrt(sum delta'W delta)).
    delta = (rbs - ras) / sig[None, None, :]
    dwd = float(np.nansum(delta ** 2))
    t_stat = float(d.sum() / (2.0 * math.sqrt(dwd))) if dwd > 0 else 0.0
    n_obs = int(mask.sum()) * int(act.sum())
    k = len(cand.parameters) + 1
    score = float(0.5 * d.sum() - opt.bic_penalty * 0.5 * k * math.log(max(n_obs, 2)))
    before = channel_metrics(rb, ym, mask, prep.floor)
    after = channel_metrics(ra, ym, mask, prep.floor)
    common_noise_floor(before, after)
    # main channel: largest reduction of the excess mean square, in noise units (measured channels only)
    red = {c: (before[c]["excess_rms"] ** 2 - after[c]["excess_rms"] ** 2) / max(before[c]["noise_rms"] ** 2, 1e-300)
           for c in active_channels(prep)}
    main = max(red, key=red.get)
    exb = before[main]["excess_rms"]
    explained = 1.0 - (after[main]["excess_rms"] ** 2) / exb ** 2 if exb > 0 else 0.0
    # An effect whose fitted parameters are all indistinguishable from zero (the value at which the
    # effect vanishes) is not a finding, whatever the held-out gain: the gain then comes from the refitted
    # initial states or the longer horizons, not from the effect (e.g. a hinge offset of -5e-05 +- 1.2e-04 m
    # named after the tail gyro).
    null = parameters_null(fit.theta, fit.std, opt.null_sigma, null_values(cand))
    # No channel may get worse beyond noise on the held-out horizons: an effect that repairs its main
    # channel by damaging another is the wrong mechanism (issue 13: a cyclic-only delay named "servo delay",
    # which delays all four servos, doubled the heave excess). Per channel, the paired held-out z of the
    # gain (as t_stat, on that channel alone) and the rise of the excess beyond noise.
    worse = worse_channels(wb, wa, delta, before, after, active_channels(prep), opt)
    t_need = opt.t_threshold if t_required is None else t_required
    significant = bool(t_stat > t_need and score > 0 and explained >= opt.min_explained
                       and lost <= max(1, n_h // 10) and not null and not worse)
    return Evaluation(cand, significant=significant, score=score, theta=fit.theta, std=fit.std, t=t_stat,
                      std_gauss_newton=fit.std_gauss_newton, std_sandwich=fit.std_sandwich,
                      channel_z=channel_z(wb, wa, delta, active_channels(prep)), parameters_null=null,
                      worse_channels=worse, t_required=float(t_need), main_channel=main, explained=float(explained),
                      channels={c: {"before": before[c], "after": after[c]} for c in CHANNELS}, params=params_new,
                      lost_horizons=lost, residuals=HeldOutResiduals(rb, ra, prep.data.t_s[prep.K0[te][good]]))


def compare_models(prep: Prepared, base: ReplayResult, params_new: Params, executor=None) -> Comparison | None:
    """Step 5: per-channel before/after metrics of ``params_new`` against ``base`` on the held-out horizons.
    ``executor``: the replays' (:func:`~sysid.discrepancy.replay.simulate`)."""
    opt = prep.options
    te = subset(np.flatnonzero(~prep.train & base.ok), 2 * opt.max_eval_horizons)
    r_after, ok_after = evaluate_model(prep, base, params_new, te, executor)
    good = ok_after & np.all(np.isfinite(r_after), axis=(1, 2))
    if good.sum() < 3:
        return None
    rb, ra = base.residual(prep)[te][good], r_after[good]
    ym = measured_h(prep, te)[good]
    mask = sampled_mask(prep, te)[good]
    before, after = channel_metrics(rb, ym, mask, prep.floor), channel_metrics(ra, ym, mask, prep.floor)
    common_noise_floor(before, after)
    return Comparison({c: {"before": before[c], "after": after[c]} for c in CHANNELS},
                      HeldOutResiduals(rb, ra, prep.data.t_s[prep.K0[te][good]]))
