"""Screening of the candidates: a cheap prediction of each candidate's held-out gain, so that only the candidates
that can matter are fitted in full (docs/discrepancy.md, "Screening").

The prediction (:func:`screen_candidate`) is one linearised step of the full fit
(:func:`sysid.discrepancy.fit.fit_candidate`): the candidate is switched on at the file's values of its parameters
and replayed from the given model's fitted initial states; the change of the outputs ``e`` and the parameter
sensitivities ``J`` (finite differences) give, with the horizon initial states eliminated (projected out of each
horizon's initial-state sensitivities, as the fit and the held-out refit do), the Gauss-Newton step of the
parameters on the training horizons

    d_theta = argmin sum_j || P_j (r_j - e_j - J_j d_theta) ||^2,    P_j = I - Q_j Q_j'

and, on the held-out horizons, the candidate with the stepped parameters replayed from the same states, its change
``c_j`` of the outputs and the residual after it ``P_j (r_j - c_j)`` (initial states refitted to first order): the
held-out gain, z and score of :func:`sysid.discrepancy.scoring.evaluate_candidate`, predicted. Which candidates are
then fitted in full: :func:`to_fit`, round by round in :func:`evaluate_pass`; the others are in the ranking as
:func:`screened_entry`.

The array helpers (:func:`orthonormal_bases`, :func:`project_out`, :func:`linear_step`, :func:`heldout_change`)
work on arrays already weighted (noise units); :func:`screen_candidate` makes them from the replays.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.errors import HeliSitlError
from sysid.discrepancy.candidates import Candidate, split_variants, start_points, variants_to_try
from sysid.discrepancy.fit import bounded_fd_step, candidate_model, clip_theta
from sysid.discrepancy.options import ATTITUDE_CHANNELS, CH_INDEX, CHANNELS
from sysid.discrepancy.replay import Prepared, ReplayResult, active_channels, measured_h, sampled_mask, simulate, subset
from sysid.discrepancy.results import Evaluation
from sysid.discrepancy.scoring import channel_z, evaluate_candidate
from sysid.discrepancy.statistics import heldout_noise_floor

__all__ = ["evaluate_pass", "heldout_change", "linear_step", "orthonormal_bases", "project_out", "screen_candidate",
           "screened_entry", "to_fit"]


def orthonormal_bases(Sx_w: np.ndarray) -> np.ndarray:
    """Per horizon an orthonormal basis of the weighted initial-state sensitivities: (h, n, 6, 12) -> (h, 6 n, 12)."""
    h = Sx_w.shape[0]
    return np.linalg.qr(Sx_w.reshape(h, -1, Sx_w.shape[-1]))[0]


def project_out(Q: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``a - Q Q' a`` per horizon: Q (h, m, k), a (h, m) or (h, m, p)."""
    if a.ndim == 2:
        return a - np.einsum("hmk,hk->hm", Q, np.einsum("hmk,hm->hk", Q, a))
    return a - np.einsum("hmk,hkp->hmp", Q, np.einsum("hmk,hmp->hkp", Q, a))


def linear_step(Q: np.ndarray, r: np.ndarray, e: np.ndarray, J: np.ndarray) -> np.ndarray:
    """The parameter step that minimises ``sum_j ||P_j (r_j - e_j - J_j d)||^2`` (training horizons).

    Q (h, m, k) orthonormal bases of the initial-state directions, r, e (h, m) the residual and the switch-on change,
    J (h, m, p) the parameter sensitivities, all weighted. Returns d (p,); p = 0 gives an empty step.
    """
    p = J.shape[-1]
    if p == 0:
        return np.zeros(0)
    Jp = project_out(Q, J).reshape(-1, p)
    b = project_out(Q, r - e).reshape(-1)
    H = Jp.T @ Jp
    H = H + (1e-12 * np.trace(H) + 1e-300) * np.eye(p)
    return np.linalg.lstsq(H, Jp.T @ b, rcond=None)[0]


def heldout_change(Q: np.ndarray, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The change of the residual ``r`` (h, m) when the model's outputs change by ``c`` (h, m) and each horizon's
    initial states are refitted to first order (least squares over the directions Q (h, m, k)): the residual becomes
    ``P (r - c)``; returns ``r - P (r - c)``."""
    return r - project_out(Q, r - c)


def to_fit(predictions: list, fitted: set, reference: float | None, t_required: float, keep: int,
           factor: float, z_factor: float) -> list:
    """Which candidates of a pass to fit in full next (indices into ``predictions``, none of ``fitted``).

    ``predictions``: per candidate ``None`` (no prediction: it is fitted) or a dict with ``excess``, the predicted
    held-out score beyond that of refitting the initial states alone (the part every candidate shares), and ``t``,
    the predicted held-out z. ``reference``: None on the first round, then the predicted excess of the best
    candidate whose full fit was significant (0 when none was).

    First round: every candidate without a prediction, the ``keep`` best by predicted excess, and every contender:
    predicted z above ``t_required / z_factor`` and predicted excess at least the best one's over ``factor``. Later
    rounds: the candidates not fitted yet with a predicted z above ``t_required / z_factor`` whose predicted excess
    times ``factor`` exceeds ``reference``, those that could still be named instead. An empty list: the pass is
    decided.
    """
    scored = sorted(((i, p) for i, p in enumerate(predictions) if p is not None and i not in fitted),
                    key=lambda ip: -ip[1]["excess"])
    out = {i for i, p in enumerate(predictions) if p is None and i not in fitted}
    z_min = t_required / z_factor
    if reference is None:
        out.update(i for i, _ in scored[:keep])
        top = max((p["excess"] for _, p in scored), default=0.0)
        out.update(i for i, p in scored if p["t"] > z_min and p["excess"] > 0 and p["excess"] * factor >= top)
    else:
        out.update(i for i, p in scored if p["t"] > z_min and p["excess"] * factor > max(reference, 0.0))
    return sorted(out)


def screen_candidate(job) -> dict | None:
    """The predicted held-out score and z of a candidate without its full fit (picklable job: (prep, base, cand)).

    The first step of :func:`~sysid.discrepancy.fit.fit_candidate`, linearised (the module's docstring): on
    ``options.screen_fit_horizons`` of the training horizons, the candidate at the file's values and one replay per
    parameter (its sensitivities) from the given model's fitted initial states, the initial-state directions of the
    given model's sensitivities projected out, give a Gauss-Newton step of the parameters; the candidate with the
    stepped parameters is replayed on the held-out horizons of :func:`~sysid.discrepancy.scoring.evaluate_candidate`
    and scored as there, with its initial states refitted to first order (projected out). Returns ``{"candidate",
    "theta", "t", "score", "excess", "channel_z", "channel_excess"}`` (``excess``: the predicted score beyond that of
    refitting the initial states alone), or None when it cannot be predicted: it cannot be built, or it diverges
    from the given model's states on more than a tenth of the horizons.
    """
    prep, base, cand = job[:3]
    opt = prep.options
    tr = subset(np.flatnonzero(prep.train & base.ok), opt.screen_fit_horizons)
    te = subset(np.flatnonzero(~prep.train & base.ok), opt.max_eval_horizons)
    if tr.size < 3 or te.size < 3:
        return None

    def replays(thetas, idx):
        """Outputs of the candidate at each theta on horizons idx from the given model's states, and the horizons
        where all of them stay finite."""
        runs = []
        for th in thetas:
            kp, pc = candidate_model(prep, cand, th)
            runs.append(simulate(pc, kp, base.X0[idx], idx))
        ok = np.all([o & np.all(np.isfinite(Y), axis=(1, 2)) for Y, o in runs], axis=0)
        return [np.nan_to_num(Y) for Y, _ in runs], ok

    theta_file = clip_theta(cand, np.array([prep.params[k] for k in cand.parameters], float))
    # training: the fit's weights (nominal noise), a diverged horizon left out
    w = (1.0 / prep.sigma)[None, None, :]
    r_tr = measured_h(prep, tr) - base.Y[tr]
    thetas = []
    try:
        # from the file's values (and a per-flight effect's other starts, PER_FLIGHT_STARTS): the start and its
        # linear step
        for theta0 in (clip_theta(cand, th) for th in start_points(cand, theta_file)):
            steps = bounded_fd_step(cand, theta0)
            Ys, ok = replays([theta0] + [theta0 + s * e for s, e in zip(steps, np.eye(len(steps)), strict=True)], tr)
            if (~ok).sum() > tr.size // 10:
                continue
            h, m = int(ok.sum()), 6 * prep.n
            Q = orthonormal_bases(base.Sx[tr[ok]] * w[..., None])
            J = np.zeros((h, prep.n, 6, len(steps)))
            for j, (Y, s) in enumerate(zip(Ys[1:], steps, strict=True)):
                J[..., j] = (Y - Ys[0])[ok] * w / s
            d = linear_step(Q, (r_tr[ok] * w).reshape(h, m),
                            ((Ys[0] - base.Y[tr])[ok] * w).reshape(h, m), J.reshape(h, m, len(steps)))
            thetas += [theta0, clip_theta(cand, theta0 + d)] if d.size else [theta0]
        if not thetas:
            return None
        Y1s = [replays([th], te) for th in thetas]
    except (HeliSitlError, FloatingPointError, np.linalg.LinAlgError):
        return None
    # held out: the score's weights (the noise floor of the given model's residual), sampled frames, measured channels
    mask = sampled_mask(prep, te)
    rb = np.nan_to_num(base.residual(prep)[te])
    sig = heldout_noise_floor(prep, rb, mask)
    act = prep.active if prep.active is not None else np.ones(6, bool)
    wt = (1.0 / sig)[None, None, :] * mask[:, :, None]
    Q = orthonormal_bases(base.Sx[te] * wt[..., None])
    n_obs = int(mask.sum()) * int(act.sum())
    k = len(cand.parameters) + 1
    best = None
    for th, ((Y1,), ok) in zip(thetas, Y1s, strict=True):   # the best of the starts and the stepped ones
        if (~ok).sum() > te.size // 10:
            continue
        rbw = (rb[ok] * wt[ok]).reshape(int(ok.sum()), -1)
        delta = heldout_change(Q[ok], rbw, ((Y1 - base.Y[te])[ok] * wt[ok]).reshape(rbw.shape)).reshape(
            (-1,) + rb.shape[1:])
        # the gain of refitting the initial states alone (the same for every candidate): the excess over it ranks
        null = heldout_change(Q[ok], rbw, np.zeros_like(rbw)).reshape(delta.shape)
        rbw = rbw.reshape(delta.shape)
        wb, wa, w0 = (np.sum(a ** 2, axis=1) for a in (rbw, rbw - delta, rbw - null))
        gain, dwd = float(np.sum(wb - wa)), float(np.sum(delta ** 2))
        score = 0.5 * gain - opt.bic_penalty * 0.5 * k * math.log(max(n_obs, 2))
        if best is None or score > best["score"]:
            best = {"candidate": cand, "theta": th, "t": gain / (2.0 * math.sqrt(dwd)) if dwd > 0 else 0.0,
                    "score": score, "excess": score - 0.5 * float(np.sum(wb - w0)),
                    "channel_z": channel_z(wb, wa, delta, active_channels(prep)),
                    "channel_excess": {c: 0.5 * float(np.sum(w0[:, CH_INDEX[c]] - wa[:, CH_INDEX[c]]))
                                       for c in CHANNELS}}
    return best


def screened_entry(pred: dict) -> Evaluation:
    """The evaluation of a candidate that was not fitted in full: its predicted score, z, parameters and channel z
    (:func:`screen_candidate`), not significant, ``screened``."""
    return Evaluation(pred["candidate"], significant=False, score=pred["score"], theta=pred["theta"], t=pred["t"],
                      channel_z=pred["channel_z"], screened=True)


def evaluate_pass(ex, prep: Prepared, base: ReplayResult, cands: list[Candidate], t_required: float,
                  per_channel: bool = False) -> list[Evaluation]:
    """Evaluate one pass's candidates: screened (:func:`screen_candidate`), then fitted in full
    (:func:`~sysid.discrepancy.scoring.evaluate_candidate`) in rounds while a candidate not yet fitted could still
    be the named one (:func:`to_fit`). ``per_channel``: also fit the candidate with the largest predicted gain on
    each attitude channel (the mis-specification check compares what the library leaves per channel). The one-axis
    variants are screened when their family's first member shows something
    (:func:`~sysid.discrepancy.candidates.variants_to_try`, on the full or the predicted channel z). Returns one
    evaluation per candidate tried, in the order of ``cands``: the fitted candidate's, or :func:`screened_entry`.
    ``ex``: an executor (None: serial); ``options.screen`` False: every candidate is fitted."""
    mapper = ex.map if ex is not None else map
    opt = prep.options
    first, variants = split_variants(cands)
    if not opt.screen:
        evs = list(mapper(evaluate_candidate, [(prep, base, c, t_required) for c in first]))
        return evs + list(mapper(evaluate_candidate,
                                 [(prep, base, c, t_required) for c in variants_to_try(evs, variants, opt)]))
    out = {}
    for group in (first, None):
        if group is None:
            group = variants_to_try([out[c] for c in first], variants, opt)
        preds = list(mapper(screen_candidate, [(prep, base, c) for c in group]))
        nxt = to_fit(preds, set(), None, t_required, opt.screen_keep, opt.screen_factor, opt.screen_z_factor)
        if per_channel and group is first:
            for c in ATTITUDE_CHANNELS:
                gains = [(p["channel_excess"][c], i) for i, p in enumerate(preds) if p is not None]
                if gains and max(gains)[0] > 0:
                    nxt = sorted(set(nxt) | {max(gains)[1]})
        fitted = set()
        while nxt:
            out.update({e.candidate: e for e in
                        mapper(evaluate_candidate, [(prep, base, group[i], t_required) for i in nxt])})
            fitted.update(nxt)
            reference = max([preds[i]["excess"] if preds[i] else 0.0 for i in fitted if out[group[i]].significant],
                            default=0.0)
            nxt = to_fit(preds, fitted, reference, t_required, opt.screen_keep, opt.screen_factor,
                         opt.screen_z_factor)
        out.update({c: screened_entry(preds[i]) for i, c in enumerate(group) if i not in fitted})
    return [out[c] for c in first + variants if c in out]
