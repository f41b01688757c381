"""Steps 4-6, the loop (:func:`run`): candidates scored on short horizons, then on long ones when none is
significant there; the named effect switched on and the search repeated; the mis-specification check of the given
model (:func:`base_model_check`) and the refit of a named effect on long horizons
(:func:`refine_on_long_horizons`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sitl.errors import HeliSitlError
from sitl.params import Params
from sysid.discrepancy.candidates import candidates, params_for
from sysid.discrepancy.data import DiscrepancyError, FlightData
from sysid.discrepancy.excitation import excitation_report
from sysid.discrepancy.fit import fit_candidate
from sysid.discrepancy.localise import localise
from sysid.discrepancy.lookalike import choose, with_fits
from sysid.discrepancy.options import ATTITUDE_CHANNELS, Options
from sysid.discrepancy.replay import heldout_state, prepare, replay, subset
from sysid.discrepancy.results import (
    BaseModelCheck,
    BaseModelPass,
    CandidateFit,
    Evaluation,
    ExcitationReport,
    Result,
    Unexplained,
    describe,
)
from sysid.discrepancy.scoring import compare_models, null_values, parameters_null, pass_threshold
from sysid.discrepancy.screen import evaluate_pass
from sysid.discrepancy.terms import sparse_regression
from sysid.discrepancy.turbulence import final_turbulence, turbulence_params, wind_against_gusts

__all__ = ["attitude_gap", "base_model_check", "refine_on_long_horizons", "refit_candidate", "refit_lengths",
           "run"]


class _Serial:
    def map(self, fn, *its):
        return map(fn, *its)


def attitude_gap(channels: dict, key: str | None = None) -> tuple[float, dict]:
    """max over the attitude channels of excess RMS / noise floor, and the per-channel ratios.

    ``channels``: :func:`channel_metrics` output, or ``{c: {"before": m, "after": m}}`` with ``key``.
    """
    ratios = {}
    for c in ATTITUDE_CHANNELS:
        m = channels[c] if key is None else channels[c][key]
        ratios[c] = float(m["excess_rms"] / max(m["noise_rms"], 1e-300))
    return max(ratios.values()), ratios


def base_model_check(passes: list, options: Options) -> BaseModelCheck | None:
    """Is the given model far from the data on an attitude channel that no library effect brings back?

    ``passes``: per horizon length evaluated for the given model, ``(horizon_s, base channel metrics,
    candidate evaluations, best significant evaluation or None)``. Per pass and attitude channel, the gap
    (held-out excess RMS / noise floor, :func:`attitude_gap`) left by the best the library offers for that
    channel: the lower of the base model's and of every candidate's. The statistic is the largest of these
    over roll, pitch and yaw (two missing effects on different channels are each closed by their own
    candidate), on the pass that named an effect or, when none did, the largest over the passes. The model
    is mis-specified when it exceeds ``options.misspec_threshold`` and no candidate reduces that channel's gap
    by ``options.misspec_min_reduction`` or more (a candidate that halves it is progress: two missing effects
    on one channel, each found in its turn).
    """
    thr = float(options.misspec_threshold)
    rows = []
    for h, base_ch, evs, best in passes:
        g_base, ratios = attitude_gap(base_ch)
        remaining = dict(ratios)
        by = {c: None for c in ATTITUDE_CHANNELS}
        for e in evs:
            if not e.channels:
                continue
            _, ra = attitude_gap(e.channels, "after")
            for c in ATTITUDE_CHANNELS:
                if ra[c] < remaining[c]:
                    remaining[c], by[c] = ra[c], e.candidate.label
        worst = max(remaining, key=remaining.get)
        reduction = 1.0 - remaining[worst] / ratios[worst] if ratios[worst] > 0 else 0.0
        rows.append(BaseModelPass(horizon_s=h, statistic=remaining[worst], base_statistic=g_base, channels=ratios,
                                  remaining=remaining, worst_channel=worst, reduction=reduction,
                                  best_candidate=by[worst],
                                  best_candidate_statistic=remaining[worst] if by[worst] else None,
                                  named_here=best is not None))
    if not rows:
        return None
    named = [r for r in rows if r.named_here]
    decide = named[-1] if named else max(rows, key=lambda r: r.statistic)
    mis = decide.statistic > thr and decide.reduction < options.misspec_min_reduction
    return BaseModelCheck(**vars(decide), threshold=thr, misspecified=bool(mis), passes=rows,
                          definition="max over roll, pitch, yaw of the held-out excess RMS / noise floor that the best "
                                     "library effect for that channel (or the base model, when lower) leaves; "
                                     "mis-specified above the threshold unless that effect reduces the channel's gap "
                                     f"by {100 * options.misspec_min_reduction:.0f} % or more")


def refit_lengths(options: Options, named_on_s: float) -> list:
    """Horizon lengths, longest first, a candidate named on ``named_on_s`` horizons is refitted on: from the
    refit length (``options.refit_horizon_s``) down in steps of 1 s to the long pass's, those longer than
    ``named_on_s`` (a short flight has too few training horizons of the longest)."""
    top = max(options.refit_horizon_s, options.long_horizon_s)
    steps = [top - k for k in range(int(top - options.long_horizon_s) + 1)] if options.long_horizon_s else [top]
    return [h for h in sorted(set(steps) | {options.long_horizon_s}, reverse=True) if h and h > named_on_s]


def refit_candidate(data: FlightData, params: Params, named: Params, cand, h: float, options: Options, executor,
                    ground_shift_m: float = 0.0):
    """The candidate's parameters refitted, from their values in ``named``, on the training horizons of length
    ``h`` (None unless four or more replay and the fit is determined). ``ground_shift_m``: the ground put that
    much lower under the readings (m; the height of every reading raised by it)."""
    try:
        ph = prepare(data, named, replace(options, horizon_s=h))
        if ground_shift_m:
            Y = ph.Ymeas.copy()
            Y[:, 2] -= ground_shift_m
            ph = replace(ph, Ymeas=Y, z_shift_m=ph.z_shift_m - ground_shift_m)
        # as many frames as max_fit_horizons of the long pass (a 4 s refit costs what a 2 s one does)
        n_fit = max(4, int(options.max_fit_horizons * min(1.0, (options.long_horizon_s or h) / h)))
        keep = subset(np.flatnonzero(ph.train), n_fit)
        ph = replace(ph, K0=ph.K0[keep], train=np.ones(keep.size, bool))
        bh = replay(ph, named, executor=executor)
        if int(bh.ok.sum()) < 4:
            return None
        fit = fit_candidate(ph, bh, cand, scan=False, executor=executor)
    except (DiscrepancyError, np.linalg.LinAlgError, FloatingPointError, HeliSitlError):
        return None
    if not (np.all(np.isfinite(fit.std)) and np.all(np.isfinite(fit.theta))):
        return None
    return replace(fit, params=params_for(params, cand, fit.theta), horizon_s=h, ground_std_m=ph.ground_std_m)


def _as_precise(std_refit, std_pass) -> bool:
    """The refit is at least as precise as the pass's fit: the geometric mean of the std ratios is at most 1.

    Only such a refit can show a named effect to be null. On most flights longer horizons give smaller
    uncertainties (the initial states absorb less), and a refit that runs a servo delay down to its 5 ms limit
    unmasks a finding the pass could not tell from one. Where the residual grows with the horizon faster than
    the effect's signature (gusts: a random process that no replay follows for long), the longer horizons are
    less precise; they still give the value and its uncertainty, but the pass decides that the effect is there
    (issue 13's grid: a 3 m/s wind under Dryden gusts, named on 1 s horizons at 2.58 +- 0.37 m/s, came out
    2.40 +- 1.7 on 3 s horizons and was dropped as null)."""
    a, b = np.asarray(std_refit, float), np.asarray(std_pass, float)
    ok = np.isfinite(b) & (b > 0)
    if not np.any(ok):
        return True
    return bool(np.mean(np.log(np.maximum(a[ok], 1e-300) / b[ok])) <= 0.0)


def refine_on_long_horizons(data: FlightData, params: Params, ev: Evaluation, options: Options,
                            executor=None) -> CandidateFit | None:
    """Refit a named candidate's parameters on longer horizons, from its fitted values.

    Every horizon's 12 initial states are fitted alongside the effect's parameters. On a flight whose pilot
    feeds the tracker's noise back into the sticks (a heading hold on the logged yaw), these incidental
    parameters bias the effect's estimate by a term of order noise variance / frames per horizon. Issue 13: K_g
    came out 15 % low on yaw multisine flights fitted on 1 s horizons, 9 % on 2 s, 3 % on 4 s, and within 2 %
    on every length when the pilot's noise is independent of the logged one (docs/discrepancy.md, "The K_g
    bias"). The values come from the longest of :func:`refit_lengths` whose training horizons replay (4 or
    more) and give a determined fit.

    Their uncertainty adds, to that fit's own, the error of the flight's ground height
    (:func:`~sysid.discrepancy.replay.ground_height`): one error common to every horizon, which no sigma from
    the horizons' residuals sees (docs/discrepancy.md, "The ground height"). The candidate is refitted once more
    with the ground moved by its standard error; the change of each parameter is that parameter's ground term
    (delta method), added in quadrature (``std_ground``).
    ``params`` is the model before the naming, ``ev`` the named candidate (:func:`evaluate_candidate`).
    Returns :func:`fit_candidate`'s fit with ``params`` (the model with the refitted values) and ``horizon_s``
    set, or None when no length qualifies. ``executor``: the replay's (:func:`replay`).
    """
    for h in refit_lengths(options, ev.horizon_s):
        fit = refit_candidate(data, params, ev.params, ev.candidate, h, options, executor)
        if fit is None:
            continue
        std_ground = np.zeros_like(fit.std)
        if fit.ground_std_m > 0.0:
            moved = refit_candidate(data, params, fit.params, ev.candidate, h, options, executor, fit.ground_std_m)
            if moved is None:   # not determined with the ground moved by one standard error: a shorter length
                continue
            std_ground = np.abs(moved.theta - fit.theta)
        return replace(fit, std=np.hypot(fit.std, std_ground), std_fit=fit.std, std_ground=std_ground)
    return None


def run(data: FlightData, params: Params, max_effects: int = 3, options: Options | None = None,
        executor=None, progress=None) -> Result:
    """The whole workflow on one flight (steps 1-6); nothing is written here (see :func:`write_outputs`).

    Candidates are first scored on short horizons (``options.horizon_s``), which stay
    robust when the model is far off; only if none is significant there, they are
    scored again on the longer ``options.long_horizon_s`` horizons, where slowly acting
    or subtle effects (a near-constant moment, the collective compliance) are not
    absorbed by the fitted initial states. Each pass has its own significance test.
    A steady wind is named only when it beats turbulence (:func:`~sysid.discrepancy.turbulence.wind_against_gusts`),
    and the wind's Dryden gusts are fitted to the final model's residual as a stochastic candidate
    (:func:`~sysid.discrepancy.turbulence.final_turbulence`; ``Result.turbulence``).
    """
    opt = options or Options()
    if max_effects < 0:
        raise DiscrepancyError("max_effects must be >= 0")
    ex = executor or _Serial()
    say = progress or (lambda s: None)
    current = params
    prep = prepare(data, current, opt)
    say(f"{prep.K0.size} horizons of {opt.horizon_s:g} s ({int(prep.train.sum())} train, "
        f"{int((~prep.train).sum())} held out)")
    base = replay(prep, current, executor=ex)
    loc0 = localise(prep, base)
    say("flagged channels: " + (", ".join(loc0.flagged) or "none"))
    passes = {opt.horizon_s: [prep, base, True]}
    lengths = [opt.horizon_s] + ([opt.long_horizon_s] if opt.long_horizon_s and opt.long_horizon_s > opt.horizon_s
                                 else [])
    named, ranking, replays = [], [], [(prep, base)]
    lookalikes = []

    def state(h):
        """(prep, base) of horizon length h for the current model, built (or rebuilt after a naming) exactly
        as a re-run of the workflow with the updated parameters would: prepared and replayed from scratch
        (model-free initial states, the updated model's own sensitivities). A warm start from the previous
        model's states and sensitivities can stay in that model's basin and leave a residual that a re-run
        does not have (issue 13: "unexplained" yaw of 0.27 rad after a correct motor_torque naming)."""
        if h not in passes or not passes[h][2]:
            try:
                ph = prepare(data, current, replace(opt, horizon_s=h))
            except DiscrepancyError:
                passes.pop(h, None)
                return None
            passes[h] = [ph, replay(ph, current, executor=ex), True]
        return passes[h][0], passes[h][1]

    base_check = None
    wind_tests = []
    for step in range(max_effects):
        cands = candidates(current)
        if not cands:
            break
        sig = []
        checks = []
        for h in lengths:
            st = state(h)
            if st is None:
                continue
            ph, bh = st
            t_need = pass_threshold(opt, len(named))
            evs = evaluate_pass(ex, ph, bh, cands, t_need, per_channel=step == 0)
            if step == 0:
                base_ch = loc0.channels if h == opt.horizon_s else localise(ph, bh).channels
                sig_h = [e for e in evs if e.significant]
                checks.append((h, base_ch, evs, max(sig_h, key=lambda e: e.score) if sig_h else None))
            ranking.append([e.ranking_entry(h) for e in evs])
            sig = [e for e in evs if e.significant]
            if sig:
                for e in sig:
                    e.horizon_s = h
                break
        if step == 0:
            base_check = base_model_check(checks, opt)
            if base_check and base_check.misspecified:
                say("the base model is mis-specified (attitude gap "
                    f"{base_check.statistic:.2f} > {base_check.threshold:g}): no effect named")
                break
        best, pairs = None, []
        while sig:
            best, pairs = choose(ph, sig, opt, evs)   # the best score, unless a look-alike is told from it
            ref = refine_on_long_horizons(data, current, best, opt, ex) if best.candidate.parameters else None
            # a steady wind is tested against turbulence, which looks like a slow gust (docs, "Turbulence")
            gusts = _wind_against_gusts(ph, bh, current, best, ref, opt, ex) if best.candidate.name == "wind" else None
            if gusts is not None:
                wind_tests.append(gusts)
            if (gusts is None or not gusts["null"]) and (
                    ref is None or not _as_precise(ref.std_fit, best.std)
                    or not parameters_null(ref.theta, ref.std, opt.null_sigma, null_values(best.candidate))):
                break
            # the refit puts it at its null (a servo delay run down to the 5 ms limit): no finding, the next one
            best.significant, best.parameters_null = False, True
            for entry in ranking[-1]:   # the pass's ranking, written before the refit
                if entry.candidate == best.candidate.label:
                    entry.significant, entry.parameters_null = False, True
            sig.remove(best)
            best = None
        if best is None:
            break
        if ref is not None:
            best.pass_fit = {"theta": best.theta, "std": best.std, "horizon_s": best.horizon_s}
            best.theta, best.std, best.params = ref.theta, ref.std, ref.params
            best.std_gauss_newton, best.std_sandwich = ref.std_gauss_newton, ref.std_sandwich
            best.std_ground = ref.std_ground
            best.fit_horizon_s = ref.horizon_s
        if gusts is not None:
            best.std = np.asarray(gusts["std_with_gusts"])   # the fit's own and the gusts' spread
        if len(lengths) > 1:
            # the report needs the held-out horizons only: a long pass not replayed yet replays those alone
            h_long = lengths[-1]
            st = state(h_long) if h_long in passes and passes[h_long][2] else heldout_state(data, current, opt, h_long,
                                                                                            ex)
            if st is not None:
                report = compare_models(st[0], st[1], best.params, executor)
                if report is not None:
                    best.channels_pass = best.channels
                    best.channels = report.channels
                    best.report_horizon_s = lengths[-1]
                    best.residuals = report.residuals
        say(describe(best) + f" (score {best.score:.4g}, z {best.t:.1f}, {best.horizon_s:g} s horizons)")
        for r in pairs:   # a declared look-alike's fit refitted on long horizons as the named one's was
            other = next(replace(e, horizon_s=best.horizon_s) for e in evs if e.candidate.label == r.names[1])
            ref = (None if r.decided or not other.candidate.parameters
                   else refine_on_long_horizons(data, current, other, opt, ex))
            lookalikes.append(with_fits(r, best, None if ref is None else replace(
                other, theta=ref.theta, std=ref.std, fit_horizon_s=ref.horizon_s)))
        named.append(best)
        current = best.params
        for v in passes.values():
            v[2] = False
        st = state(opt.horizon_s)
        if st is not None:
            prep, base = st
        replays.append((prep, base))
    loc1 = localise(prep, base) if named else loc0
    unexplained, sparse = [], None
    if loc1.flagged:
        sparse = sparse_regression(prep, base)
        for c in loc1.flagged:
            m = loc1.channels[c]
            unexplained.append(Unexplained(c, m["excess_rms"], m["noise_rms"], m["whiteness_p"],
                                           [t for t in sparse.terms if t["channel"] == c][:5],
                                           [e for e in sparse.equations if e.startswith(c + ":")]))
    if base_check is None:   # no candidate was evaluated: the base model's own gap
        base_check = base_model_check([(opt.horizon_s, loc0.channels, [], None)], opt)
    # the gusts, unless the given model is too far from the data for anything to be named
    turb = (None if base_check is not None and base_check.misspecified
            else _final_turbulence(prep, base, current, loc1.flagged, opt, wind_tests, ex))
    if turb is not None and turb.named:   # channels whose excess the gusts' predicted spectrum accounts for
        unexplained = [u for u in unexplained if not turb.channels.get(u.channel, {}).get("accounted")]
    try:
        excitation = excitation_report(prep, base, current, executor)
    except (HeliSitlError, np.linalg.LinAlgError, FloatingPointError) as exc:
        excitation = ExcitationReport(error=str(exc))
    out = turbulence_params(current, turb.theta) if turb is not None and turb.named else current
    res = Result(named, unexplained, loc0, loc1, ranking, out, sparse, prep, replays, base_check, excitation,
                 lookalikes, turbulence=turb)
    return res


def _wind_against_gusts(ph, bh, current, best, ref, opt, ex):
    """:func:`~sysid.discrepancy.turbulence.wind_against_gusts`, or None when it cannot be computed."""
    try:
        return wind_against_gusts(ph, bh, current, best, ref, opt, ex)
    except (HeliSitlError, np.linalg.LinAlgError, FloatingPointError, ValueError):
        return None


def _final_turbulence(prep, base, current, flagged, opt, wind_tests, ex):
    """:func:`~sysid.discrepancy.turbulence.final_turbulence`, or None when it cannot be computed."""
    try:
        return final_turbulence(prep, base, current, flagged, opt, wind_tests, ex)
    except (HeliSitlError, np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError):
        return None
