"""Fitting a candidate's physical parameters on the training horizons: variable projection (the horizon initial
states eliminated) with Levenberg-Marquardt, and the parameters' covariances."""

from __future__ import annotations

import numpy as np

from sitl.params import SPECS, Params, kernel_vector
from sysid.discrepancy.candidates import FIT_LOWER, Candidate, params_for
from sysid.discrepancy.kernels import N_RIGID
from sysid.discrepancy.replay import (Prepared, ReplayResult, fit_initial_states, initial_guess, linearize_all,
                                      measured_h, simulate, subset, with_model)
from sysid.discrepancy.results import CandidateFit

__all__ = ["best_start", "candidate_model", "evaluate_model", "fit_candidate", "parameter_covariance"]


def _clip_theta(cand, theta):
    out = []
    for k, v in zip(cand.parameters, theta):
        s = SPECS[k]
        lo = max(s.lo, FIT_LOWER.get(k, s.lo)) if s.lo is not None else -np.inf
        hi = s.hi if s.hi is not None else np.inf
        span = (hi - lo) if np.isfinite(hi - lo) else 1.0
        out.append(float(np.clip(v, lo + 1e-6 * span if lo > 0 else lo, hi)))
    return np.array(out)


def _fd_step(cand, theta):
    steps = []
    for k, v in zip(cand.parameters, theta):
        s = SPECS[k]
        span = (s.hi - s.lo) if s.hi is not None and s.lo is not None else 1.0
        steps.append(1e-3 * abs(v) + 1e-7 * span)
    return np.array(steps)


def _vp_solve(prep, Sx, r, St, idx, lam):
    """Variable-projection Gauss-Newton step for theta with the initial states eliminated.

    Returns the step of theta, the steps of the initial states, the projected Gauss-Newton matrix H and the
    per-horizon projected gradients g_j (h, p) whose sum is H's right-hand side (the sandwich's meat)."""
    w = 1.0 / prep.sigma
    p = St.shape[-1]
    H = np.zeros((p, p))
    gj = np.zeros((len(idx), p))
    proj = []
    for j in range(len(idx)):
        Jx = (Sx[j] * w[None, :, None]).reshape(-1, N_RIGID)
        Jt = (St[j] * w[None, :, None]).reshape(-1, p)
        rr = (r[j] * w[None, :]).reshape(-1)
        Q, _ = np.linalg.qr(Jx)
        Jtp = Jt - Q @ (Q.T @ Jt)
        rp = rr - Q @ (Q.T @ rr)
        H += Jtp.T @ Jtp
        gj[j] = Jtp.T @ rp
        proj.append((Q, Jx, Jt, rr))
    Hd = H + lam * np.diag(np.diag(H)) + (1e-12 * np.trace(H) + 1e-300) * np.eye(p)
    dtheta = np.linalg.lstsq(Hd, gj.sum(axis=0), rcond=None)[0]
    dX = []
    for Q, Jx, Jt, rr in proj:
        dX.append(np.linalg.lstsq(Jx, rr - Jt @ dtheta, rcond=None)[0])
    return dtheta, np.array(dX), H, gj


def parameter_covariance(H, gj, s2) -> dict:
    """Standard deviations of a fit's parameters from its projected Gauss-Newton matrix ``H`` and per-horizon
    gradients ``gj`` at the optimum (weighted units; ``s2`` the residual variance per observation).

    ``gauss_newton``: sqrt(diag(s2 H^-1)), which holds when the residual is white noise of variance s2.
    ``sandwich``: the horizon-clustered sandwich H^-1 (sum_j g_j g_j') H^-1 x G/(G - 1) (G horizons), which
    also holds when the residual is correlated within a horizon (what the initial states and the model leave).
    ``std``: the larger of the two per parameter (the Gauss-Newton one is too small when the residual is
    correlated; the sandwich, from few horizons, can be too small by chance).
    """
    Hi = np.linalg.pinv(H)
    gn = np.sqrt(np.maximum(np.diag(Hi) * s2, 0.0))
    G = gj.shape[0]
    meat = gj.T @ gj * (G / (G - 1.0) if G > 1 else 1.0)
    sw = np.sqrt(np.maximum(np.diag(Hi @ meat @ Hi), 0.0))
    return {"gauss_newton": gn, "sandwich": sw, "std": np.maximum(gn, sw)}


def candidate_model(prep, cand, theta):
    """Kernel vector and prepared data (commands through the candidate's stick mapping) of a candidate."""
    pc = params_for(prep.params, cand, theta)
    return kernel_vector(pc), with_model(prep, pc)


def fit_candidate(prep: Prepared, base: ReplayResult, cand: Candidate) -> CandidateFit:
    """Fit the candidate's parameters on the training horizons (variable projection + LM)."""
    opt = prep.options
    idx = subset(np.flatnonzero(prep.train & base.ok), opt.max_fit_horizons)
    Ym = measured_h(prep, idx)
    Sx = base.Sx[idx]
    X0 = base.X0[idx].copy()
    w = 1.0 / prep.sigma
    theta = np.array([prep.params[k] for k in cand.parameters], float)
    theta = _clip_theta(cand, theta)
    kp, pc = candidate_model(prep, cand, theta)
    X0, Y, ok = best_start(pc, kp, X0, idx, 3)
    _, _, Sx, _ = linearize_all(pc, kp, X0, idx)   # sensitivities of the candidate model

    def cost(Y, ok):
        r = np.where(ok[:, None, None], (Ym - Y) * w, 0.0)
        return float(np.sum(np.nan_to_num(r, nan=1e3) ** 2))

    c = cost(Y, ok)
    H = None
    if cand.parameters:
        lam = 1e-3
        for _ in range(opt.candidate_iterations):
            steps = _fd_step(cand, theta)
            St = np.zeros(Y.shape + (len(theta),))
            for j in range(len(theta)):
                th = theta.copy()
                hi = SPECS[cand.parameters[j]].hi
                if hi is not None and th[j] + steps[j] > hi:
                    steps[j] = -steps[j]  # at the upper bound: difference backwards
                th[j] += steps[j]
                kpj, pcj = candidate_model(prep, cand, th)
                Yj, _ = simulate(pcj, kpj, X0, idx)
                St[..., j] = np.nan_to_num((Yj - Y) / steps[j])
            r = np.nan_to_num(Ym - Y)
            improved = False
            for _try in range(4):
                dth, dX, H, _ = _vp_solve(prep, Sx, r, St, np.arange(len(idx)), lam)
                th_new = _clip_theta(cand, theta + dth)
                kp_new, pcn = candidate_model(prep, cand, th_new)
                X0n = X0 + dX
                X0n, Yn, okn = fit_initial_states(pcn, kp_new, X0n, Sx, 2, idx)
                cn = cost(Yn, okn)
                if cn < c:
                    if np.any(np.abs(th_new - theta) > 0.1 * np.abs(theta) + 1e-9):
                        # the model moved: new initial-state sensitivities, a few more LM steps on x0
                        _, _, Sx, _ = linearize_all(pcn, kp_new, X0n, idx)
                        X0n, Yn, okn = fit_initial_states(pcn, kp_new, X0n, Sx, 2, idx)
                        cn = min(cn, cost(Yn, okn))
                    theta, X0, Y, ok, c, kp = th_new, X0n, Yn, okn, cn, kp_new
                    lam = max(lam / 10, 1e-6)
                    improved = True
                    break
                lam *= 10
            if not improved or np.all(np.abs(dth) < 1e-4 * (np.abs(theta) + _fd_step(cand, theta) * 1e3)):
                break
    n_obs = int(ok.sum()) * prep.n * 6
    dof = max(n_obs - 12 * int(ok.sum()) - len(theta), 1)
    s2 = c / dof
    std_gn = std_sw = None
    if H is not None and len(theta):
        try:
            # H and the per-horizon gradients at the optimum: the last sensitivities, the final residual
            r = np.where(ok[:, None, None], np.nan_to_num(Ym - Y), 0.0)
            _, _, H, gj = _vp_solve(prep, Sx, r, np.where(ok[:, None, None, None], St, 0.0), np.arange(len(idx)), 0.0)
            cov = parameter_covariance(H, gj[ok], s2)
            std, std_gn, std_sw = cov["std"], cov["gauss_newton"], cov["sandwich"]
        except np.linalg.LinAlgError:
            std = np.full(len(theta), np.inf)
    else:
        std = np.zeros(len(theta))
    return CandidateFit(theta, std, std_gn, std_sw, c, s2)


def evaluate_model(prep: Prepared, base: ReplayResult, params: Params, idx) -> tuple:
    """Replay ``params`` on horizons ``idx`` (initial states refitted): residual, ok."""
    kp = kernel_vector(params)
    pc = with_model(prep, params)
    X0, Y, ok = best_start(pc, kp, base.X0[idx], idx, prep.options.gn_iterations)
    return measured_h(prep, idx) - Y, ok


def best_start(prep, kp, X0_base, idx, iterations):
    """Initial states of a (new) model on horizons ``idx``, from the better of two starts per horizon.

    Starts: the previous model's fitted states and the model-free local fit of the
    readings. A previous model far from the data can leave its fitted states far
    from the truth, and the Levenberg-Marquardt iterations of the new model would
    not always recover from there.
    """
    X0_free = initial_guess(prep)[idx]
    _, _, Sx, _ = linearize_all(prep, kp, X0_free, idx)
    Xa, Ya, oka = fit_initial_states(prep, kp, X0_base.copy(), Sx, iterations, idx)
    Xb, Yb, okb = fit_initial_states(prep, kp, X0_free.copy(), Sx, iterations, idx)
    w = 1.0 / prep.sigma
    Ym = measured_h(prep, idx)
    ca = np.where(oka, np.sum(np.nan_to_num((Ym - Ya) * w, nan=1e6) ** 2, axis=(1, 2)), np.inf)
    cb = np.where(okb, np.sum(np.nan_to_num((Ym - Yb) * w, nan=1e6) ** 2, axis=(1, 2)), np.inf)
    pick_b = cb < ca
    X0 = np.where(pick_b[:, None], Xb, Xa)
    Y = np.where(pick_b[:, None, None], Yb, Ya)
    ok = np.where(pick_b, okb, oka)
    return X0, Y, ok
