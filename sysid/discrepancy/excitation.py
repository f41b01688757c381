"""The excitation report: per candidate, the smallest strength this flight could have detected, in plain
words."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sitl.errors import HeliSitlError
from sitl.params import SPECS, Params
from sysid.discrepancy.candidates import EXCITED_BY, SAME_MECHANISM, STRENGTH_PARAMETERS, candidates, params_for
from sysid.discrepancy.data import FRAME_S
from sysid.discrepancy.fit import candidate_model, evaluate_model
from sysid.discrepancy.kernels import N_RIGID
from sysid.discrepancy.options import OUTPUT_CHANNELS
from sysid.discrepancy.replay import Prepared, ReplayResult, measured_h, sampled_mask, simulate, smooth, subset
from sysid.discrepancy.results import ExcitationEntry, ExcitationReport
from sysid.discrepancy.statistics import channel_metrics, heldout_noise_floor
from sysid.shooting import parameter_covariance

__all__ = ["excitation_report", "flight_excitation", "flight_phrase"]


#: The step of the other free parameters' columns of the null bound, relative to the largest strength parameter.
STRENGTH_STEP = 0.1
#: The bounds of a strength parameter are iterated at the strength they give while they change by more than this
#: fraction of it, at most STRENGTH_ITERATIONS times, within 1/STRENGTH_SPAN to STRENGTH_SPAN of the file's.
STRENGTH_TOLERANCE = 0.05
STRENGTH_ITERATIONS = 3
STRENGTH_SPAN = 8.0
#: Replays of a candidate at its fitted strength for the residual beyond it (excitation_report's ``beyond``).
BEYOND_ITERATIONS = 3


def _per_channel(ds: list) -> np.ndarray:
    """|d|^2 per output channel, summed over the horizons that replayed (``ds``: per horizon (n * 6,) or None)."""
    return sum((np.sum(d.reshape(-1, 6) ** 2, axis=0) for d in ds if d is not None), np.zeros(6))


def flight_excitation(prep: Prepared) -> dict:
    """Ranges of what the flight did on its replayed horizons (readings, 13-frame smoothing)."""
    idx = np.concatenate([np.arange(k0, k0 + prep.n) for k0 in prep.K0])
    Y = prep.Ymeas
    out = {}
    if not prep.attitude_only:
        v = np.gradient(np.column_stack([smooth(Y[:, j], 13) for j in range(3)]), FRAME_S, axis=0)
        out["speed_max_m_s"] = float(np.max(np.hypot(v[idx, 0], v[idx, 1])))
        h = -Y[idx, 2] - prep.params["ground.cg_height_landed_m"]
        out["height_min_m"], out["height_max_m"] = float(np.min(h)), float(np.max(h))
    yaw = smooth(Y[:, 5], 13)
    out["yaw_rate_max_rad_s"] = float(np.max(np.abs(np.gradient(yaw, FRAME_S)[idx])))
    st = prep.data.sticks
    rate = np.abs(np.diff(st, axis=0, prepend=st[:1])) / FRAME_S
    out["stick_rate_rms_per_s"] = float(np.sqrt(np.mean(rate[idx][:, [0, 1, 3]] ** 2)))
    out["collective_range"] = [float(np.min(st[idx, 2])), float(np.max(st[idx, 2]))]
    out["collective_rate_rms_per_s"] = float(np.sqrt(np.mean(rate[idx, 2] ** 2)))
    out["cyclic_rms"] = float(np.sqrt(np.mean((st[idx, :2] - st[idx, :2].mean(axis=0)) ** 2)))
    return out


def flight_phrase(kind: str, fx: dict, most: str = "never above") -> str:
    """What a flight (``flight_excitation``'s ``fx``) did, in the terms of what an effect of ``kind``
    (:data:`EXCITED_BY`) needs; ``most`` words its maxima ("never above" for a flight that fell short, "up to"
    for one that reaches)."""
    if kind == "speed" and "speed_max_m_s" in fx:
        return f"speed {most} {fx['speed_max_m_s']:.2g} m/s"
    if kind == "height" and "height_min_m" in fx:
        return f"skid height {fx['height_min_m']:.2g}-{fx['height_max_m']:.2g} m"
    if kind == "yaw_rate":
        return f"yaw rate {most} {fx['yaw_rate_max_rad_s']:.2g} rad/s"
    if kind == "stick_rate":
        return f"stick rate {fx['stick_rate_rms_per_s']:.2g} /s RMS"
    if kind == "collective_rate":
        return f"collective stick rate {fx['collective_rate_rms_per_s']:.2g} /s RMS"
    if kind == "collective":
        lo, hi = fx["collective_range"]
        return f"collective stick {lo:.2f}-{hi:.2f}"
    if kind == "cyclic":
        return f"cyclic stick {fx['cyclic_rms']:.2g} RMS"
    return ""


def _lstsq(D: list, R: list) -> tuple:
    """The linear fit of the columns ``D`` (per horizon (m, q)) to ``R`` (per horizon (m,)), both of the horizons
    kept: theta = A^-1 sum D_j' r_j (pseudo-inverse) and A = sum D_j' D_j."""
    A = sum(d.T @ d for d in D)
    return np.linalg.pinv(A) @ sum(d.T @ r for d, r in zip(D, R, strict=True)), A


def _others(nominal: np.ndarray, scaled: np.ndarray) -> list:
    """The other free parameters a fit moves with the strength: those at zero in the file's values ``nominal``
    beside strength parameters (``scaled``; the wind's east component beside its north). Their columns of the null
    bound are steps of STRENGTH_STEP of the largest strength parameter."""
    return [i for i, v in enumerate(nominal) if not scaled[i] and v == 0.0] if scaled.any() else []


def _null_bound(D: list, R: list, null_sigma: float, D_at: list | None = None) -> float:
    """The strength below which a fit's strength stays within ``null_sigma`` horizon-clustered std of zero.

    ``D``: per horizon the output changes (n, q) in noise units, column 0 the candidate at the file's strength and
    the others its other free parameters stepped from zero (None where a model did not replay); ``R``: the
    model's residual per horizon (n,). The strength and the others are fitted linearly to the residual,
    theta = A^-1 sum D_j' r_j with A = sum D_j' D_j; the strength's std is :func:`parameter_covariance`'s of
    that fit (the larger of the white-noise sqrt(A^-1[0, 0]) and the sandwich of the per-horizon gradients
    g_j = D_j' e_j, e_j = r_j - D_j theta the residual beyond the fitted effect). ``D_at``: the columns at
    another strength: the std of a fit there, A and g_j from them, e_j still from the fit of ``D``. 0 with fewer
    than 3 horizons.
    """
    cols = D_at if D_at is not None else D
    pairs = [(d, r, c) for d, r, c in zip(D, R, cols, strict=True) if d is not None and c is not None]
    if len(pairs) < 3:
        return 0.0
    theta, A0 = _lstsq([d for d, _, _ in pairs], [r for _, r, _ in pairs])
    A = sum(c.T @ c for _, _, c in pairs)
    if A0[0, 0] <= 0 or A[0, 0] <= 0:
        return 0.0
    gj = np.array([c.T @ (r - d @ theta) for d, r, c in pairs])
    return null_sigma * float(parameter_covariance(A, gj, 1.0)["std"][0])


def _spread(U: list, D: list, R: list) -> np.ndarray:
    """Per output channel, the noise of a held-out statistic along ``U`` relative to white noise: at least 1.

    ``U``: per horizon the change per unit strength (n * 6,) in noise units; ``D``, ``R``: the null bound's
    columns and the residual per horizon (:func:`_null_bound`), None where a model did not replay. The
    workflow's held-out z and explained fraction take the residual beyond the effect, e_j = r_j - D_j theta (theta
    fitted linearly as in :func:`_null_bound`), to be white noise of the floor, so the noise of their part along
    the effect, sum_j u_j' e_j, to have a variance |u|^2. Where it varies from horizon to horizon beyond that
    (gusts: a random process the replay does not follow), its variance is the horizon-clustered
    sum_j (u_j' e_j)^2 x G/(G - 1), as in :func:`~sysid.shooting.parameter_covariance`. Returns per channel (6,)
    and, last, over all channels (7,): sqrt of the clustered variance over the white one, at least 1 (1 with
    fewer than 3 horizons).

    ``R`` is the model's residual, or, where it holds the candidate's own effect strongly, the residual of the
    candidate replayed near its fitted strength: there the linear change and the refitted initial states part by
    terms of second order in the effect, which no gust makes (:func:`excitation_report`'s ``beyond``; the fit
    here is then the Gauss-Newton step from that strength).
    """
    trip = [(u, d, r) for u, d, r in zip(U, D, R, strict=True) if u is not None and d is not None and r is not None]
    kappa = np.ones(7)
    if len(trip) < 3:
        return kappa
    theta, A = _lstsq([d for _, d, _ in trip], [r for _, _, r in trip])
    if A[0, 0] <= 0:
        return kappa
    # per horizon and channel u_j' e_j, and |u_j|^2
    ue = np.array([np.sum(u.reshape(-1, 6) * (r - d @ theta).reshape(-1, 6), axis=0) for u, d, r in trip])
    uu = np.array([np.sum(u.reshape(-1, 6) ** 2, axis=0) for u, _, _ in trip])
    G = len(trip)
    clustered = np.append(np.sum(ue ** 2, axis=0), np.sum(np.sum(ue, axis=1) ** 2)) * G / (G - 1.0)
    white = np.append(np.sum(uu, axis=0), np.sum(uu))
    ok = white > 0
    kappa[ok] = np.maximum(1.0, np.sqrt(clustered[ok] / white[ok]))
    return kappa


def _separation_bound(ds: list, ds_other: list, penalty: float) -> float:
    """The strength below which another candidate, at its best-fitting strength, scores within two sigma of the
    candidate itself. ``ds``, ``ds_other``: per horizon the output changes at the file's strengths (noise units,
    None where a model did not replay); ``penalty``: the BIC penalty of the candidate's extra parameters.

    With d_perp the part of d that the other's change cannot produce (one strength over all horizons), the
    candidate at strength s out-scores the other by (s |d_perp|)^2 / 2 - penalty, with a noise std s |d_perp|:
    two sigma ahead once s |d_perp| > 2 + sqrt(4 + 2 penalty). Infinite when d_perp vanishes.
    """
    dd = do = dx = 0.0
    for d, o in zip(ds, ds_other, strict=True):
        if d is None or o is None:
            continue
        dd += float(d @ d)
        do += float(o @ o)
        dx += float(d @ o)
    if dd <= 0 or do <= 0:
        return 0.0
    perp2 = dd - dx * dx / do
    if perp2 <= 1e-12 * dd:
        return math.inf
    return (2.0 + math.sqrt(4.0 + 2.0 * penalty)) / math.sqrt(perp2)


class _Signature(NamedTuple):
    """One candidate's change of the held-out outputs at the file's values (:func:`excitation_report`)."""

    cand: object
    entry: ExcitationEntry
    ds: list            # per horizon the change d (noise units, initial states out; None: not replayed)
    dq: list            # per horizon the null bound's columns (n, 1 + other free parameters), or None
    g2_ch: np.ndarray   # |d|^2 per output channel
    k: int              # parameter count + 1
    nominal: np.ndarray  # the file's values of the parameters
    scaled: np.ndarray   # the strength parameters among them

    def at(self, strength: float) -> np.ndarray:
        """The parameters with the strength parameters scaled from the file's values by ``strength``."""
        theta = self.nominal.copy()
        theta[self.scaled] *= strength
        return theta


def _nearest(sig: _Signature, sigs: list, s_min: float, penalty_per_parameter: float, change_at,
             refinements: int = 3):
    """The other candidate hardest to tell ``sig``'s from, and its :func:`_separation_bound`.

    The bound is linear in the other's change at its file's strength. An effect whose output change is not
    linear in its strength (the wind: drag and inflow go with the airspeed squared) changes shape with it, so
    the other candidate that would decide (its bound above ``s_min``) is replayed again at the strength that best
    matches ``sig``'s change (its strength parameters scaled by <d, d_other> / |d_other|^2) and its bound taken
    from that change; up to ``refinements`` times, while the deciding candidate is a new one. A strength the
    parameters' ranges refuse keeps the linear bound. The variants of an effect in :data:`SAME_MECHANISM` are
    not competitors of each other.
    """
    cand = sig.cand
    rivals = {o.cand.label: o for o in sigs
              if o.cand is not cand and not (o.cand.name == cand.name and cand.name in SAME_MECHANISM)}
    if not rivals:
        return None, 0.0
    penalty = {lb: max(0, sig.k - o.k) * penalty_per_parameter for lb, o in rivals.items()}
    bound = {lb: _separation_bound(sig.ds, o.ds, penalty[lb]) for lb, o in rivals.items()}
    refined = set()
    for _ in range(refinements):
        label = max(bound, key=bound.get)
        o = rivals[label]
        if bound[label] <= s_min or label in refined or not o.scaled.any():
            break
        refined.add(label)
        pairs = [(d, e) for d, e in zip(sig.ds, o.ds, strict=True) if d is not None and e is not None]
        ee = sum(float(e @ e) for _, e in pairs)
        if ee <= 0:
            continue
        alpha = sum(float(d @ e) for d, e in pairs) / ee
        alpha = math.copysign(min(max(abs(alpha), 0.02), 5.0), alpha)
        try:
            bound[label] = _separation_bound(sig.ds, change_at(o.cand, o.at(alpha)), penalty[label])
        except (HeliSitlError, FloatingPointError, np.linalg.LinAlgError):
            pass
    label = max(bound, key=bound.get)
    return label, bound[label]


def excitation_report(prep: Prepared, base: ReplayResult, params: Params, executor=None) -> ExcitationReport:
    """For each candidate of ``params``: the smallest strength this flight could have detected.

    On the held-out horizons the workflow scores a candidate on, the candidate at the file's values of its
    parameters (those whose null is zero scaled together by a strength s) is replayed from the fitted initial
    states of ``params``; the change of the outputs, in units of the measured noise floor and with the
    initial-state directions projected out (they are refitted, :func:`sysid.shooting.vp_step`), has a norm ``g``. A
    candidate that explains such a change has a held-out z of about ``s g / 2`` and a log-likelihood gain of
    ``(s g)^2 / 2``, so it is named (z above ``t_threshold``, BIC score positive) in 95 % of the noise draws
    once ``s > s_min = max(2 (t + power_z kappa), sqrt(bic k ln N)) / g`` (linear in the strength near its null;
    ``kappa``, at least 1, the noise of the held-out z along the effect over white noise's, :func:`_spread`).
    ``s_min`` is raised by what else the naming asks, each with the same power: to explain ``min_explained`` of
    the main channel's residual beyond the noise; a strength beyond ``null_sigma`` of its sandwich std
    (:func:`_null_bound`); and a lead of two sigma over the nearest other candidate (:func:`_separation_bound`).
    For a strength parameter the first three are taken again at the strength they give (from the change per unit
    strength there), until they hold it. ``limited_by`` names the bound that decided.
    ``s_min <= 1``: the flight shows the effect at the file's strength. ``executor``: the replays'
    (:func:`~sysid.discrepancy.replay.simulate`).
    """
    opt = prep.options
    te = subset(np.flatnonzero(~prep.train & base.ok), opt.max_eval_horizons)
    fx = flight_excitation(prep)
    out = ExcitationReport(int(te.size), fx, [], [],
                           "smallest strength (parameters whose null is zero scaled together from the file's values) "
                           "at which the candidate would be named on this flight's held-out horizons in 95 % of the "
                           "noise draws (power_z): z = s g / 2 > t_threshold + power_z kappa and the BIC score "
                           "positive, g = norm of the output change per unit strength in noise units, initial states "
                           "projected out, kappa (noise_spread, at least 1) the held-out z's noise over white "
                           "noise's from the residual beyond the effect; explaining min_explained of the main "
                           "channel's residual beyond the "
                           "noise; a strength fitted to the residual beyond null_sigma + power_z of its "
                           "horizon-clustered std; and a two-sigma lead in score over the nearest other candidate; "
                           "for a strength parameter, at the strength these give (the effect's change per unit "
                           "strength there)")
    if te.size < 3:
        return out
    mask = sampled_mask(prep, te)
    rb = base.residual(prep)[te]
    w = 1.0 / heldout_noise_floor(prep, rb, mask)
    act = prep.active if prep.active is not None else np.ones(6, bool)
    # the residual the model leaves beyond the noise, per channel and frame in noise units: a candidate is named
    # only if it explains opt.min_explained of its main channel's excess, so an unexplained residual (gusts, an
    # effect outside the library) masks a small effect that the noise alone would not
    before = channel_metrics(rb, measured_h(prep, te), mask, prep.floor)
    excess2 = np.nan_to_num([(before[c]["excess_rms"] / before[c]["noise_rms"]) ** 2 if before[c]["noise_rms"] > 0
                             else 0.0 for c in OUTPUT_CHANNELS])
    n_frames = int(mask.sum())
    Qs = [np.linalg.qr((base.Sx[j] * w[None, :, None]).reshape(-1, N_RIGID))[0] for j in te]
    Y0 = base.Y[te]
    n_obs = int(mask.sum()) * int(act.sum())

    def noise_units(x, j):
        """Horizon j's output difference ``x`` (n, 6) in noise units on the sampled frames, its initial-state
        directions projected out (they are refitted)."""
        v = np.where(mask[j][:, None], x * w[None, :], 0.0).reshape(-1)
        return v - Qs[j] @ (Qs[j].T @ v)

    def change_at(cand, theta):
        """The candidate's change from the model at ``theta``, per horizon (None: it did not replay)."""
        kq, pq = candidate_model(prep, cand, theta)
        Y1, ok1 = simulate(pq, kq, base.X0[te], te, executor)
        return [noise_units(Y1[j] - Y0[j], j) if ok1[j] and np.all(np.isfinite(Y1[j])) else None
                for j in range(te.size)]

    def null_columns(cand, nominal, scaled, theta, d, per_unit):
        """Per horizon the null bound's columns at ``theta`` (None where a model did not replay): the change per
        unit strength (``per_unit``: ``d``, the change at ``theta``, over its strength, the secant from zero), then
        per other free parameter a fit moves with the strength (those at zero in the file's values ``nominal``
        beside strength parameters: the wind's east component) its change for a step of STRENGTH_STEP of the
        largest strength parameter."""
        others = _others(nominal, scaled)
        step = STRENGTH_STEP * float(np.max(np.abs(theta[scaled]))) if others else 0.0
        stepped = []
        for i in others:
            th = theta.copy()
            th[i] += step
            stepped.append(change_at(cand, th))
        out = []
        for j, (dj, uj) in enumerate(zip(d, per_unit, strict=True)):
            cols = [uj] + [None if dj is None or c[j] is None else c[j] - dj for c in stepped]
            out.append(None if any(c is None for c in cols) else np.column_stack(cols))
        return out

    # the model's residual per horizon, in the units of the changes
    Rw = [noise_units(np.nan_to_num(rb[j]), j) for j in range(te.size)]
    sigs = []
    for cand in candidates(params):
        nominal = np.array([params[k] for k in cand.parameters], float)
        # a strength parameter: its null (the effect vanishes) is zero, at or near the lower bound
        if cand.name in STRENGTH_PARAMETERS:
            scaled = np.array([k in STRENGTH_PARAMETERS[cand.name] for k in cand.parameters], bool)
        else:
            scaled = np.array([(SPECS[k].lo is None or SPECS[k].lo <= 0.01 * abs(v)) and v != 0.0
                               for k, v in zip(cand.parameters, nominal, strict=True)], bool)
        entry = ExcitationEntry(cand.label, cand.name,
                                {k: float(v) for k, v, f in zip(cand.parameters, nominal, scaled, strict=True) if f})
        out.effects.append(entry)
        try:
            ds = change_at(cand, nominal)
            dq = null_columns(cand, nominal, scaled, nominal, ds, ds)
        except (HeliSitlError, FloatingPointError, np.linalg.LinAlgError) as exc:
            entry.error = str(exc)
            continue
        sigs.append(_Signature(cand, entry, ds, dq, _per_channel(ds), len(cand.parameters) + 1, nominal, scaled))
    ln_n = math.log(max(n_obs, 2))

    beyond_cache = {}

    def beyond(sig):
        """Per held-out horizon the residual beyond the candidate itself (noise units, projected as the changes;
        None where it did not replay), or None when the model's residual does not hold it clearly. For a candidate
        with a strength parameter whose strength (and other free parameters), fitted linearly to the model's
        residual with the columns at the file's values (``sig.dq``), has a z (s_hat g / 2) of at least
        ``t_threshold``: the candidate is replayed at s_hat with its initial states refitted
        (:func:`~sysid.discrepancy.fit.evaluate_model`, as the workflow scores it), s_hat corrected by the same
        linear fit to the residual left, and replayed again, up to BEYOND_ITERATIONS times while the correction
        is more than STRENGTH_TOLERANCE of s_hat (an effect not linear in its strength, the wind, is overshot by
        the linear fit: 1.24x for a 1x wind on the hover tour) and the replay's residual falls; the residual of the
        best replay. Once per candidate."""
        if sig.cand.label in beyond_cache:
            return beyond_cache[sig.cand.label]
        best = None   # (mean squared residual per horizon, residual) of the best replay
        pairs = [j for j, d in enumerate(sig.dq) if d is not None]
        if sig.scaled.any() and len(pairs) >= 3:
            th, A = _lstsq([sig.dq[j] for j in pairs], [Rw[j] for j in pairs])
            if A[0, 0] > 0 and th[0] * math.sqrt(A[0, 0]) / 2.0 >= opt.t_threshold:
                others = _others(sig.nominal, sig.scaled)
                step = STRENGTH_STEP * float(np.max(np.abs(sig.nominal[sig.scaled])))
                for _ in range(BEYOND_ITERATIONS):
                    theta = sig.at(th[0])
                    for c, i in enumerate(others, start=1):
                        theta[i] += th[c] * step
                    try:
                        r_after, ok = evaluate_model(prep, base, params_for(params, sig.cand, theta), te, executor)
                    except (HeliSitlError, FloatingPointError, np.linalg.LinAlgError):
                        break
                    E = [noise_units(np.nan_to_num(r_after[j]), j) if ok[j] and np.all(np.isfinite(r_after[j]))
                         else None for j in range(te.size)]
                    left = [j for j in pairs if E[j] is not None]
                    if len(left) < 3:
                        break
                    cost = sum(float(E[j] @ E[j]) for j in left) / len(left)
                    if best is not None and cost >= best[0]:
                        break   # the correction made it worse (an ill-determined other parameter): the best so far
                    best = (cost, E)
                    dth, _ = _lstsq([sig.dq[j] for j in left], [E[j] for j in left])
                    if abs(dth[0]) <= STRENGTH_TOLERANCE * abs(th[0]) or th[0] + dth[0] <= 0:
                        break
                    th = th + dth
        out = best[1] if best is not None else None
        beyond_cache[sig.cand.label] = out
        return out

    def bounds(sig, per_unit, dq_at=None):
        """(s_min, limited_by, why, spread) from the noise, the unexplained residual and the null bound, for the
        candidate ``sig`` with the change per unit strength ``per_unit`` and the null bound's columns ``sig.dq`` at
        the file's strength and ``dq_at`` at the strength in question (per horizon; None: the file's); ``spread``:
        the held-out z's noise over white noise's (:func:`_spread`; from the residual beyond the candidate itself
        where the model's residual holds it clearly, :func:`beyond`)."""
        dq = sig.dq
        g2_ch = _per_channel(per_unit)
        g = math.sqrt(float(g2_ch.sum()))
        zp = opt.power_z
        # the noise of the held-out statistics along the effect, relative to white noise (_spread: the
        # horizon-to-horizon spread of the residual beyond the effect, gusts)
        cols = dq_at if dq_at is not None else dq
        kappa = _spread(per_unit, cols, Rw)
        if kappa[6] >= 1.1:
            E = beyond(sig)
            if E is not None:
                # a fit that misses the effect leaves some of it along u and only adds to the spread: the smaller
                kappa = np.minimum(kappa, _spread(per_unit, cols, E))
        # the held-out z, s g / 2 with a noise std of kappa (1 for white noise), above t_threshold in 95 % of the
        # noise draws
        need = max(2.0 * (opt.t_threshold + zp * kappa[6]), math.sqrt(opt.bic_penalty * sig.k * ln_n))
        s_min = need / g if g > 0 else math.inf
        limited_by, why = "noise", None
        if kappa[6] >= 1.1:
            why = (f"the residual beyond it varies from horizon to horizon: its held-out z is {kappa[6]:.2g}x as "
                   "noisy as with white noise")
        # ... and explain min_explained of its main channel's excess: at strength s it explains ~ (s g_c)^2 of the
        # channel's n_frames * excess^2, with a noise std of 2 s g_c kappa_c, so with 95 % power once
        # (s g_c)^2 - 2 zp kappa_c s g_c >= min_explained n_frames excess^2. This decides where the flight's
        # residual beyond the noise is larger than the effect
        main = int(np.argmax(np.where(act, g2_ch, -1.0)))
        if g2_ch[main] > 0:
            zk = zp * kappa[main]
            s_explained = (zk + math.sqrt(zk ** 2 + opt.min_explained * n_frames * excess2[main])) / math.sqrt(
                g2_ch[main])
            if s_explained > s_min:
                s_min, limited_by = s_explained, "unexplained residual"
                why = (f"it must explain {100 * opt.min_explained:.0f} % of the model's unexplained "
                       f"{OUTPUT_CHANNELS[main]} residual")
        # ... and stand out from its null: a named effect's parameter lies beyond null_sigma of its std, the
        # horizon-clustered sandwich (sysid.shooting.parameter_covariance). Where the residual varies from horizon
        # to horizon beyond white noise (gusts, an effect outside the library) that std is larger than 1 / g.
        # (the fitted strength, of that std, beyond null_sigma of it in 95 % of the draws)
        s_null = _null_bound(dq, Rw, opt.null_sigma + zp, dq_at)
        if s_null > s_min:
            s_min, limited_by = s_null, "horizon-to-horizon spread"
            why = ("the residual the model leaves varies from horizon to horizon beyond the noise, so a fit could not "
                   f"tell a weaker one from zero within {opt.null_sigma:g} sigma")
        return s_min, limited_by, why, float(kappa[6])

    for sig in sigs:
        cand, entry, ds = sig.cand, sig.entry, sig.ds
        g = math.sqrt(float(sig.g2_ch.sum()))
        s_min, limited_by, why, spread = bounds(sig, ds)   # linear in the strength: from its change at the file's
        if sig.scaled.any():
            # An effect not linear in its strength (the wind: drag and inflow go with the airspeed squared) is
            # smaller, and differently shaped, at the strength the linear bounds give than that strength times
            # its change at the file's: the bounds again from its change per unit strength at that strength (the
            # secant from zero), until they hold it to STRENGTH_TOLERANCE (at most STRENGTH_ITERATIONS times). A
            # strength beyond STRENGTH_SPAN of the file's, or one the parameters' ranges refuse, keeps the last
            # bounds.
            for _ in range(STRENGTH_ITERATIONS):
                if not (1.0 / STRENGTH_SPAN <= s_min <= STRENGTH_SPAN):
                    break
                theta = sig.at(s_min)
                try:
                    d_s = change_at(cand, theta)
                    per_unit = [None if d is None else d / s_min for d in d_s]
                    cols = null_columns(cand, sig.nominal, sig.scaled, theta, d_s, per_unit)
                except (HeliSitlError, FloatingPointError, np.linalg.LinAlgError):
                    break
                s_new, lb_new, why_new, spread = bounds(sig, per_unit, cols)
                held = abs(s_new - s_min) <= STRENGTH_TOLERANCE * s_min
                s_min, limited_by, why = s_new, lb_new, why_new
                if held:
                    break
        # ... and be told from the other candidates: the one named is the best score, so the part of its change
        # that the nearest other candidate cannot produce must carry the score difference (_separation_bound)
        nearest, s_sep = _nearest(sig, sigs, s_min, 0.5 * opt.bic_penalty * ln_n, change_at)
        if s_sep > s_min:
            s_min, limited_by = s_sep, "nearest candidate"
            why = f"to be told from {nearest}"
        entry.gain_norm, entry.z_at_file_strength, entry.strength_min = g, g / 2.0, float(s_min)
        entry.limited_by = limited_by if math.isfinite(s_min) else None
        entry.nearest, entry.noise_spread = nearest, spread
        entry.detectable_at_file_strength = bool(s_min <= 1.0)
        entry.minimum = ({kk: float(s_min * v) for kk, v in entry.parameters.items()} if math.isfinite(s_min)
                         else {kk: None for kk in entry.parameters})
        phrase = "; ".join(p for p in (flight_phrase(EXCITED_BY.get(cand.name, ""), fx), why) if p)
        tail = f" ({phrase})" if phrase else ""
        label = cand.name + (f" ({cand.label[len(cand.name) + 2:-1]})" if cand.fixed else "")
        if not math.isfinite(s_min):
            txt = f"{label} cannot show on this flight{tail}"
        elif entry.parameters:
            mins = " and ".join(f"{kk.rsplit('.', 1)[1]} > {s_min * v:.2g}" for kk, v in entry.parameters.items())
            txt = f"{label} would need {mins} to show on this flight{tail}"
        else:
            txt = (f"{label} switched on would " + ("" if s_min <= 1.0 else "not ")
                   + f"show on this flight (z {g / 2.0:.1f}){tail}")
        entry.text = txt
    out.text = [e.text for e in out.effects if e.text]
    return out
