"""Multiple shooting: the one core of the gray-box fit (:mod:`sysid.graybox`) and the discrepancy replay
(:mod:`sysid.discrepancy`).

Both cut a record into short horizons (segments), give each its own initial state, and fit physical parameters
``theta`` with the initial states as nuisance parameters, by output error weighted by the tracker noise.
What they share is defined here once:

* :func:`local_fit` - value and time derivative of each signal at each start, from a least-squares
  quadratic over +-``half_width`` samples (a local Savitzky-Golay fit: it passes a parabola exactly
  and averages white noise over the 2 ``half_width`` + 1 samples);
* :func:`body_rates` - body rates from Euler angles and their rates, eq. (1)
  (:func:`sitl.rigid_body.omega_B_from_euler_rates`);
* :func:`subset` - at most m evenly spaced horizons;
* :func:`fit_initial_states` - Levenberg-Marquardt on every horizon's initial state at once, with fixed output
  sensitivities ``Sx`` (h, n, m, s), each horizon with its own damping;
* :func:`vp_step` - the variable-projection Gauss-Newton step for ``theta`` with the initial states eliminated
  (each horizon's residual and parameter sensitivities ``St`` (h, n, m, p) projected off its ``Sx`` directions);
* :func:`parameter_covariance` - the Gauss-Newton and the horizon-clustered sandwich covariances of ``theta``.

An output left out of a fit (the gray-box fit on a stand sees one angle) has weight zero in ``w``; a weight
applies to the residual ``measured - replayed`` in each output's units.
"""

from __future__ import annotations

import numpy as np

from sitl.rigid_body import omega_B_from_euler_rates
from sitl.sensors import FRAME_S

__all__ = ["HALF_WIDTH", "body_rates", "fit_initial_states", "local_fit", "parameter_covariance", "subset",
           "vp_step"]

#: Samples each side of a start used by :func:`local_fit` (0.12 s at 50 Hz).
HALF_WIDTH = 6


def local_fit(Y: np.ndarray, starts, half_width: int = HALF_WIDTH, dt_s: float = FRAME_S):
    """``(value, derivative)``, each ``(len(starts), m)``: a quadratic in time fitted by least squares to
    ``Y[k - half_width : k + half_width + 1]`` (``Y`` is ``(n, m)`` or ``(n,)``) around each start ``k``,
    evaluated at ``k``. Starts closer than ``half_width`` to either end are an error."""
    Y = np.asarray(Y, float)
    flat = Y.ndim == 1
    Y = Y[:, None] if flat else Y
    starts = np.asarray(starts, int)
    if starts.size and (starts.min() < half_width or starts.max() + half_width >= Y.shape[0]):
        raise ValueError(f"shooting starts must lie {half_width} samples inside the record of {Y.shape[0]}")
    tt = np.arange(-half_width, half_width + 1) * dt_s
    pinv = np.linalg.pinv(np.vander(tt, 3, increasing=True))  # rows: value, slope, curvature / 2
    segs = np.stack([Y[k - half_width:k + half_width + 1] for k in starts]) if starts.size \
        else np.zeros((0, 2 * half_width + 1, Y.shape[1]))
    c = np.einsum("ij,hjm->him", pinv, segs)
    value, slope = c[:, 0], c[:, 1]
    return (value[:, 0], slope[:, 0]) if flat else (value, slope)


def body_rates(euler_rad: np.ndarray, euler_dot_rad_s: np.ndarray) -> np.ndarray:
    """omega_B (rad/s), ``(h, 3)``, from Euler angles and their rates ``(h, 3)``: eq. (1)."""
    euler_rad = np.atleast_2d(np.asarray(euler_rad, float))
    euler_dot_rad_s = np.atleast_2d(np.asarray(euler_dot_rad_s, float))
    out = np.empty((euler_rad.shape[0], 3))
    for i in range(euler_rad.shape[0]):
        out[i] = omega_B_from_euler_rates(euler_rad[i, 0], euler_rad[i, 1], euler_dot_rad_s[i])  # eq. (1)
    return out


def subset(idx, m):
    """At most m evenly spaced entries of idx."""
    if idx.size <= m:
        return idx
    return idx[np.unique(np.linspace(0, idx.size - 1, m).round().astype(int))]


def fit_initial_states(simulate, residual, w, X0, Sx, iterations, min_decrease=None):
    """Levenberg-Marquardt on the horizon initial states with fixed sensitivities.

    ``simulate(X0) -> (Y, ok)`` replays every horizon from its initial state (``X0`` (h, s); ``Y`` (h, n, m),
    ``ok`` (h,) bool), ``residual(Y)`` is measured minus replayed (h, n, m), ``w`` (m,) the weights, ``Sx``
    (h, n, m, s) the output sensitivities to the initial states. Each horizon keeps its own damping and
    accepts a step only if its weighted residual sum of squares decreases (the model is unstable open loop:
    a full Gauss-Newton step from a poor start can diverge). Returns ``(X0, Y, ok)``.

    ``min_decrease``: a horizon whose next step would lower its weighted cost by less than this (linearised)
    has converged and is not replayed again; the iterations end when every horizon has. Then ``simulate`` and
    ``residual`` are called with a second argument, the rows (indices into the horizons) of ``X0`` and ``Y``:
    ``simulate(X0[rows], rows)``, ``residual(Y[rows], rows)``. None (the default): every horizon is replayed
    on every iteration.
    """
    h, ns = X0.shape
    rows_arg = () if min_decrease is None else (np.arange(h),)
    J = (Sx * w[None, None, :, None]).reshape(Sx.shape[0], -1, ns)
    JtJ = np.einsum("hij,hik->hjk", J, J)
    diag = np.einsum("hii->hi", JtJ)
    lam = np.full(h, 1e-6)
    X0 = np.array(X0, float)   # updated in place below
    Y, ok = simulate(X0, *rows_arg)

    def hcost(Y, ok, *rows):
        r = residual(Y, *rows) * w[None, None, :]
        c = np.sum(np.nan_to_num(r, nan=1e6) ** 2, axis=(1, 2))
        return np.where(ok, c, np.inf)

    c = hcost(Y, ok, *rows_arg)
    for _ in range(iterations):
        r = np.nan_to_num(residual(Y, *rows_arg) * w[None, None, :], nan=0.0).reshape(h, -1)
        g = np.einsum("hij,hi->hj", J, r)
        A = JtJ + (lam[:, None] * diag + 1e-12 * diag.sum(axis=1, keepdims=True))[:, :, None] * np.eye(ns)[None]
        delta = np.linalg.solve(A, g[..., None])[..., 0]
        if min_decrease is None:
            a = np.arange(h)
        else:
            # the linearised decrease of the cost by the step; below min_decrease the horizon has converged
            pred = 2.0 * np.einsum("hj,hj->h", g, delta) - np.einsum("hj,hjk,hk->h", delta, JtJ, delta)
            a = np.flatnonzero((pred >= min_decrease) | ~np.isfinite(c))
            if a.size == 0:
                break
        Xn = X0[a] + delta[a]
        Yn, okn = simulate(Xn, *(() if min_decrease is None else (a,)))
        cn = hcost(Yn, okn, *(() if min_decrease is None else (a,)))
        better = cn < c[a]
        b = a[better]
        X0[b], Y[b], ok[b], c[b] = Xn[better], Yn[better], okn[better], cn[better]
        lam[a] = np.where(better, np.maximum(lam[a] * 0.1, 1e-9), np.minimum(lam[a] * 100.0, 1e6))
    ok = ok & np.all(np.isfinite(Y), axis=(1, 2))
    return X0, Y, ok


def vp_step(Sx, r, St, w, lam):
    """Variable-projection Gauss-Newton step for theta with the initial states eliminated.

    ``Sx`` (h, n, m, s) and ``St`` (h, n, m, p): output sensitivities to each horizon's initial state and to
    theta; ``r`` (h, n, m) the residual (measured - replayed), ``w`` (m,) the weights, ``lam`` the
    Levenberg-Marquardt damping (0: the Gauss-Newton step). Returns the step of theta, the steps of the initial
    states (h, s), the projected Gauss-Newton matrix H (the information on theta with the initial states
    profiled out) and the per-horizon projected gradients g_j (h, p) whose sum is H's right-hand side (the
    sandwich's meat)."""
    p = St.shape[-1]
    ns = Sx.shape[-1]
    H = np.zeros((p, p))
    gj = np.zeros((Sx.shape[0], p))
    proj = []
    for j in range(Sx.shape[0]):
        Jx = (Sx[j] * w[None, :, None]).reshape(-1, ns)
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
    for _Q, Jx, Jt, rr in proj:
        dX.append(np.linalg.lstsq(Jx, rr - Jt @ dtheta, rcond=None)[0])
    return dtheta, np.array(dX), H, gj


def parameter_covariance(H, gj, s2) -> dict:
    """Standard deviations of a fit's parameters from its projected Gauss-Newton matrix ``H`` and per-horizon
    gradients ``gj`` at the optimum (weighted units; ``s2`` the residual variance per observation).

    ``gauss_newton``: sqrt(diag(s2 H^-1)), which holds when the residual is white noise of variance s2
    (``covariance``: the whole s2 H^-1).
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
    return {"gauss_newton": gn, "sandwich": sw, "std": np.maximum(gn, sw), "covariance": Hi * s2}
