"""Fitting a candidate's physical parameters on the training horizons: variable projection (the horizon initial
states eliminated) with Levenberg-Marquardt, and the parameters' covariances."""

from __future__ import annotations

import numpy as np

from sitl.params import SPECS, Params, kernel_vector
from sysid.discrepancy.candidates import FIT_LOWER, Candidate, params_for, start_points
from sysid.discrepancy.replay import (
    Prepared,
    ReplayResult,
    fit_initial_states,
    initial_guess,
    linearize_all,
    measured_h,
    simulate,
    subset,
    with_model,
)
from sysid.discrepancy.results import CandidateFit
from sysid.shooting import parameter_covariance, vp_step

__all__ = ["best_start", "bounded_fd_step", "candidate_model", "clip_theta", "evaluate_model", "fd_step",
           "fit_candidate", "parameter_covariance"]


def clip_theta(cand, theta):
    """``theta`` kept within the candidate's parameter bounds (and :data:`FIT_LOWER`)."""
    out = []
    for k, v in zip(cand.parameters, theta, strict=True):
        s = SPECS[k]
        lo = max(s.lo, FIT_LOWER.get(k, s.lo)) if s.lo is not None else -np.inf
        hi = s.hi if s.hi is not None else np.inf
        span = (hi - lo) if np.isfinite(hi - lo) else 1.0
        out.append(float(np.clip(v, lo + 1e-6 * span if lo > 0 else lo, hi)))
    return np.array(out)


def fd_step(cand, theta):
    """Finite-difference steps of the candidate's parameters at ``theta``."""
    steps = []
    for k, v in zip(cand.parameters, theta, strict=True):
        s = SPECS[k]
        span = (s.hi - s.lo) if s.hi is not None and s.lo is not None else 1.0
        steps.append(1e-3 * abs(v) + 1e-7 * span)
    return np.array(steps)


def bounded_fd_step(cand, theta):
    """:func:`fd_step`, negated where a forward step would pass the parameter's upper bound (a backward
    difference there)."""
    steps = fd_step(cand, theta)
    for j, k in enumerate(cand.parameters):
        hi = SPECS[k].hi
        if hi is not None and theta[j] + steps[j] > hi:
            steps[j] = -steps[j]
    return steps


def candidate_model(prep, cand, theta):
    """Kernel vector and prepared data (commands through the candidate's stick mapping) of a candidate."""
    pc = params_for(prep.params, cand, theta)
    return kernel_vector(pc), with_model(prep, pc)


#: Multiples of the file's parameter values that a candidate fit restarts from when it cannot leave the file's
#: values (:func:`fit_candidate`).
START_SCALES = (0.25, 0.5, 2.0)


def fit_candidate(prep: Prepared, base: ReplayResult, cand: Candidate, scan: bool = True,
                  executor=None) -> CandidateFit:
    """Fit the candidate's parameters on the training horizons (variable projection + LM).

    ``scan``: start from the parameters' values in ``prep.params`` or, for a per-flight effect, from the
    :data:`~sysid.discrepancy.candidates.PER_FLIGHT_STARTS` start that fits better; when no step from the start
    is accepted, start again from the best of :data:`START_SCALES` of those values (False when the values are a
    fit already, as in the refit on the long horizons: the fit starts from them). ``executor``: the replays' and
    linearisations' (:func:`~sysid.discrepancy.replay.simulate`); only from the workflow's own thread, never
    inside a job of the same executor.
    """
    opt = prep.options
    idx = subset(np.flatnonzero(prep.train & base.ok), opt.max_fit_horizons)
    Ym = measured_h(prep, idx)
    Sx_base = base.Sx[idx]
    X0_base = base.X0[idx].copy()
    w = 1.0 / prep.sigma
    theta0 = clip_theta(cand, np.array([prep.params[k] for k in cand.parameters], float))

    def cost(Y, ok):
        r = np.where(ok[:, None, None], (Ym - Y) * w, 0.0)
        return float(np.sum(np.nan_to_num(r, nan=1e3) ** 2))

    def start_at(theta):
        """The candidate at ``theta``, its initial states from best_start (steered by the given model's
        sensitivities) and its cost."""
        kp, pc = candidate_model(prep, cand, theta)
        X0, Y, ok = best_start(pc, kp, X0_base, idx, 3, Sx_base, executor)
        return theta, kp, pc, X0, Y, ok, cost(Y, ok)

    def levenberg_marquardt(theta, kp, pc, X0, Y, ok, c):
        """LM on the parameters, the initial states projected out. Returns the fit, its last sensitivities and
        ``stuck``: every step of the first iteration was rejected (the fit never left its start)."""
        _, _, Sx, _ = linearize_all(pc, kp, X0, idx, executor=executor)   # sensitivities of the candidate model
        H = St = None
        stuck = False
        lam = 1e-3
        for it in range(opt.candidate_iterations):
            steps = bounded_fd_step(cand, theta)
            St = np.zeros(Y.shape + (len(theta),))
            for j in range(len(theta)):
                th = theta.copy()
                th[j] += steps[j]
                kpj, pcj = candidate_model(prep, cand, th)
                Yj, _ = simulate(pcj, kpj, X0, idx, executor)
                St[..., j] = np.nan_to_num((Yj - Y) / steps[j])
            r = np.nan_to_num(Ym - Y)
            improved = converged = False
            for _try in range(4):
                dth, dX, H, gj = vp_step(Sx, r, St, w, lam)
                if _try == 0 and 2.0 * dth @ gj.sum(axis=0) - dth @ H @ dth < opt.fit_min_decrease:
                    converged = True   # the step would lower the cost by less than fit_min_decrease
                    break
                th_new = clip_theta(cand, theta + dth)
                kp_new, pcn = candidate_model(prep, cand, th_new)
                X0n = X0 + dX
                X0n, Yn, okn = fit_initial_states(pcn, kp_new, X0n, Sx, 2, idx, executor)
                cn = cost(Yn, okn)
                if cn < c:
                    if np.any(np.abs(th_new - theta) > 0.1 * np.abs(theta) + 1e-9):
                        # the model moved: new initial-state sensitivities, a few more LM steps on x0
                        _, _, Sx, _ = linearize_all(pcn, kp_new, X0n, idx, executor=executor)
                        X0n, Yn, okn = fit_initial_states(pcn, kp_new, X0n, Sx, 2, idx, executor)
                        cn = min(cn, cost(Yn, okn))
                    theta, X0, Y, ok, c, kp = th_new, X0n, Yn, okn, cn, kp_new
                    lam = max(lam / 10, 1e-6)
                    improved = True
                    break
                lam *= 10
            stuck = stuck or (it == 0 and not improved and not converged)
            if not improved or np.all(np.abs(dth) < 1e-4 * (np.abs(theta) + fd_step(cand, theta) * 1e3)):
                break
        return theta, X0, Y, ok, c, Sx, St, H, stuck

    # the file's values, or a per-flight effect's start that fits the training horizons better (PER_FLIGHT_STARTS)
    starts = [clip_theta(cand, th) for th in start_points(cand, theta0)] if scan else [theta0]
    theta, kp, pc, X0, Y, ok, c = min((start_at(th) for th in starts), key=lambda a: a[-1])
    Sx, St, H = Sx_base, None, None
    if cand.parameters:
        theta, X0, Y, ok, c, Sx, St, H, stuck = levenberg_marquardt(theta, kp, pc, X0, Y, ok, c)
        if scan and stuck and np.any(theta0 != 0.0):
            # From the file's values every step was rejected: an effect much weaker (or stronger) than those
            # values, where the Gauss-Newton step overshoots (a tail gyro at 0.25x: from K_g 0.4 it lands below
            # zero) and the fit ends where it began. Start again from the best of START_SCALES of the values.
            alt = min((start_at(clip_theta(cand, theta0 * f)) for f in START_SCALES), key=lambda a: a[-1])
            if alt[-1] < c:
                theta, X0, Y, ok, c, Sx, St, H, _ = levenberg_marquardt(*alt)
    n_obs = int(ok.sum()) * prep.n * 6
    dof = max(n_obs - 12 * int(ok.sum()) - len(theta), 1)
    s2 = c / dof
    std_gn = std_sw = None
    if H is not None and len(theta):
        try:
            # H and the per-horizon gradients at the optimum: the last sensitivities, the final residual
            r = np.where(ok[:, None, None], np.nan_to_num(Ym - Y), 0.0)
            _, _, H, gj = vp_step(Sx, r, np.where(ok[:, None, None, None], St, 0.0), w, 0.0)
            cov = parameter_covariance(H, gj[ok], s2)
            std, std_gn, std_sw = cov["std"], cov["gauss_newton"], cov["sandwich"]
        except np.linalg.LinAlgError:
            std = np.full(len(theta), np.inf)
    else:
        std = np.zeros(len(theta))
    return CandidateFit(theta, std, std_gn, std_sw, c, s2)


def evaluate_model(prep: Prepared, base: ReplayResult, params: Params, idx, executor=None) -> tuple:
    """Replay ``params`` on horizons ``idx`` (initial states refitted): residual, ok. ``executor``: the replays'
    (:func:`~sysid.discrepancy.replay.simulate`)."""
    kp = kernel_vector(params)
    pc = with_model(prep, params)
    X0, Y, ok = best_start(pc, kp, base.X0[idx], idx, prep.options.gn_iterations, base.Sx[idx], executor)
    return measured_h(prep, idx) - Y, ok


def best_start(prep, kp, X0_base, idx, iterations, Sx=None, executor=None):
    """Initial states of a (new) model on horizons ``idx``, from the better of two starts per horizon.

    Starts: the previous model's fitted states and the model-free local fit of the
    readings. A previous model far from the data can leave its fitted states far
    from the truth, and the Levenberg-Marquardt iterations of the new model would
    not always recover from there. ``Sx``: sensitivities to steer the iterations by, e.g. the previous model's at
    the model-free start (:func:`~sysid.discrepancy.replay.replay`'s); by default the new model's there.
    ``executor``: the replays' (:func:`~sysid.discrepancy.replay.simulate`).
    """
    X0_free = initial_guess(prep)[idx]
    if Sx is None:
        _, _, Sx, _ = linearize_all(prep, kp, X0_free, idx, executor=executor)
    Xa, Ya, oka = fit_initial_states(prep, kp, X0_base.copy(), Sx, iterations, idx, executor)
    Xb, Yb, okb = fit_initial_states(prep, kp, X0_free.copy(), Sx, iterations, idx, executor)
    w = 1.0 / prep.sigma
    Ym = measured_h(prep, idx)
    ca = np.where(oka, np.sum(np.nan_to_num((Ym - Ya) * w, nan=1e6) ** 2, axis=(1, 2)), np.inf)
    cb = np.where(okb, np.sum(np.nan_to_num((Ym - Yb) * w, nan=1e6) ** 2, axis=(1, 2)), np.inf)
    pick_b = cb < ca
    X0 = np.where(pick_b[:, None], Xb, Xa)
    Y = np.where(pick_b[:, None, None], Yb, Ya)
    ok = np.where(pick_b, okb, oka)
    return X0, Y, ok
