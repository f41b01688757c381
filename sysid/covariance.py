"""Covariances of the output-error fits: Gauss-Newton, the residual-coloured sandwich, the delta method.

:func:`oe_covariance` is the covariance of a variable-projection fit's ``[gain, theta...]``
(:class:`sysid.structured_oe.StructuredOE`, :class:`sysid.heave_oe.HeaveJointOE`); which form
it takes is the switch :data:`sysid.structure.COVARIANCE`.
"""

from __future__ import annotations

import numpy as np
from scipy import signal


def oe_covariance(design, theta: np.ndarray, c: np.ndarray, r: np.ndarray, segments=None) -> np.ndarray:
    """Covariance of ``[gain, theta...]`` of a variable-projection fit.

    ``design(theta)`` gives the columns (gain first); the Jacobian is the columns
    (all linear coefficients estimated jointly) beside central differences of the
    fitted output in each nonlinear parameter; the residual variance is that of
    ``r`` over its degrees of freedom. Unless :data:`sysid.structure.COVARIANCE` says otherwise the
    Gauss-Newton covariance is widened to the residual-autocorrelation-robust sandwich
    (:func:`sandwich_covariance`; ``segments``: boundaries of stacked channels).
    """
    X = design(theta)
    jac = [X]
    for i in range(theta.size):
        h = 1e-6 * max(abs(theta[i]), 1e-2)
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        jac.append(((design(tp) - design(tm)) @ c / (2 * h))[:, None])
    J = np.hstack(jac)
    s2 = float(r @ r) / max(r.size - J.shape[1], 1)
    cov_full = gauss_newton_covariance(J, s2)
    # the switch is read where callers set it (scripts/std_coverage.py, tests/sysid/test_honest.py)
    from sysid import structure  # noqa: PLC0415 (sysid.structure imports this module)

    if structure.COVARIANCE == "sandwich":
        cov_full = widen(cov_full, sandwich_covariance(J, r, segments))
    idx = [0] + list(range(X.shape[1], J.shape[1]))
    return cov_full[np.ix_(idx, idx)]


#: Highest order of the residual's autoregressive model in :func:`sandwich_covariance`.
AR_MAX_ORDER = 12


def residual_ar(r: np.ndarray, max_order: int = AR_MAX_ORDER) -> tuple[np.ndarray, float]:
    """``(A, sigma_w^2)``: the autoregressive model ``A(q) r = w`` of a residual (least squares; the order,
    0..max_order, by BIC). A white residual gives ``A = [1]`` and its variance."""
    r = np.asarray(r, float) - np.mean(r)
    n = r.size
    best = (np.log(max(float(r @ r) / n, 1e-300)), np.array([1.0]), float(r @ r) / n)
    if n < 10 * (max_order + 1):
        return best[1], best[2]
    # every order is fitted on the same samples (max_order on), so the BICs compare like with like; one
    # Gram matrix of the lags serves all orders (the least-squares normal equations, solved per order)
    m = max_order
    X = np.column_stack([r[m - i:n - i] for i in range(1, m + 1)])
    y = r[m:]
    G, b, yy = X.T @ X, X.T @ y, float(y @ y)
    n_eff = y.size
    best = (np.log(max(yy / n_eff, 1e-300)), np.array([1.0]), yy / n_eff)
    for p in range(1, m + 1):
        try:
            c = np.linalg.solve(G[:p, :p], b[:p])
        except np.linalg.LinAlgError:
            break
        s2 = max(yy - float(b[:p] @ c), 0.0) / n_eff  # residual sum of squares of the least-squares fit
        bic = np.log(max(s2, 1e-300)) + p * np.log(n_eff) / n_eff
        if bic < best[0]:
            best = (bic, np.concatenate([[1.0], -c]), s2)
    return best[1], best[2]


def _scaled_inverse(J: np.ndarray):
    """``(B, scale, Js, Vt, good)``: the pseudo-inverse ``B = (Js^T Js)^+`` of the column-scaled
    Jacobian ``Js = J / scale`` from its SVD, dropping only directions singular to machine precision
    (``good`` marks the kept singular values, ``Vt`` their directions). None when ``J`` is not finite
    or the SVD fails. Shared by :func:`gauss_newton_covariance` and :func:`sandwich_covariance`."""
    if not np.all(np.isfinite(J)):
        return None
    scale = np.sqrt(np.mean(J**2, axis=0))
    scale[scale == 0] = 1.0
    Js = J / scale
    try:
        _, S, Vt = np.linalg.svd(Js, full_matrices=False)
    except np.linalg.LinAlgError:
        return None
    good = S > S[0] * max(Js.shape) * np.finfo(float).eps if S.size and S[0] > 0 else np.zeros(S.size, bool)
    return (Vt[good].T / S[good] ** 2) @ Vt[good], scale, Js, Vt, good


def sandwich_covariance(J: np.ndarray, r: np.ndarray, segments=None) -> np.ndarray:
    """Covariance ``B (J^T Sigma J) B`` of a least-squares fit whose residual is coloured.

    ``B = (J^T J)^-1`` (from the SVD of the column-scaled Jacobian, as
    :func:`gauss_newton_covariance`) and ``Sigma`` the residual's covariance under its
    autoregressive model ``A(q) r = w`` (:func:`residual_ar`): ``Sigma = sigma_w^2 H H^T`` with
    ``H`` the filter ``1/A``, so ``J^T Sigma J = sigma_w^2 (H^T J)^T (H^T J)``, ``H^T J`` being
    ``J`` filtered by ``1/A`` backwards in time. For a white residual this is the Gauss-Newton
    covariance; where the residual is coloured (unmodelled dynamics, coloured sensor noise)
    the Gauss-Newton one is too small and this is not. ``segments``: sample indices where a
    new channel starts (stacked residuals; each gets its own noise model).
    """
    J = np.asarray(J, float)
    r = np.asarray(r, float)
    n_p = J.shape[1]
    inv = _scaled_inverse(J) if np.all(np.isfinite(r)) else None
    if inv is None:
        return np.full((n_p, n_p), np.nan)
    B, scale, Js, _, _ = inv
    bounds = [0] + sorted(int(v) for v in (segments or ())) + [r.size]
    M = np.zeros((n_p, n_p))
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        A, s2 = residual_ar(r[a:b])
        HtJ = signal.lfilter([1.0], A, Js[a:b][::-1], axis=0)[::-1]
        M += s2 * HtJ.T @ HtJ
    dof = r.size / max(r.size - n_p, 1)
    return dof * (B @ M @ B) / np.outer(scale, scale)


def widen(cov_gn: np.ndarray, cov_sw: np.ndarray) -> np.ndarray:
    """``cov_sw`` rescaled so that no variance is below the Gauss-Newton one (a sandwich estimated
    from one record can come out smaller by chance; it only ever widens here). Infinite (undetermined)
    entries of ``cov_gn`` stay infinite."""
    d_gn, d_sw = np.diag(cov_gn), np.diag(cov_sw)
    if not np.all(np.isfinite(d_sw)):
        return cov_gn
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.sqrt(np.where(d_sw > 0, np.maximum(d_gn / d_sw, 1.0), 1.0))
    out = cov_sw * np.outer(f, f)
    inf = ~np.isfinite(d_gn)
    out[inf, :] = cov_gn[inf, :]
    out[:, inf] = cov_gn[:, inf]
    return out


def standard_errors(cov: np.ndarray, theta: np.ndarray, bounded: bool) -> np.ndarray:
    """Standard errors of ``[gain, theta...]``; a bounded parameter stopped at its bound (0) has none."""
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    if bounded:
        at_bound = np.concatenate([[False], theta <= 1e-6 * max(1.0, float(np.abs(theta).max()))])
        sd = np.where(at_bound, np.inf, sd)
    return sd


def gauss_newton_covariance(J: np.ndarray, s2: float) -> np.ndarray:
    """``s2 (J^T J)^-1`` from the SVD of the column-scaled Jacobian.

    Not from the normal matrix: forming ``J^T J`` squares the condition number
    (1e12 -> 1e24 on a short heave record), and its pseudo-inverse then drops the
    weak directions and reports them with *zero* variance. Here only directions
    singular to machine precision are dropped, and a parameter that loads on one
    gets an infinite variance (it is not determined by the data).
    """
    J = np.asarray(J, float)
    n_p = J.shape[1]
    inv = _scaled_inverse(J)
    if inv is None:
        return np.full((n_p, n_p), np.nan)
    B, scale, _, Vt, good = inv
    cov = B * s2 / np.outer(scale, scale)
    if not good.all():
        loaded = np.any(np.abs(Vt[~good]) > 1e-3, axis=0)
        cov[loaded, loaded] = np.inf
    return cov


def delta_method(fun, x, cov, rel_step: float = 1e-6):
    """Mean and covariance of ``fun(x)`` by first-order propagation of ``cov``."""
    x = np.asarray(x, float)
    f0 = np.atleast_1d(np.asarray(fun(x), float))
    J = np.zeros((f0.size, x.size))
    for i in range(x.size):
        h = rel_step * max(abs(x[i]), 1e-8)
        xp = x.copy()
        xp[i] += h
        xm = x.copy()
        xm[i] -= h
        J[:, i] = (np.atleast_1d(fun(xp)) - np.atleast_1d(fun(xm))) / (2 * h)
    return f0, J @ np.asarray(cov, float) @ J.T
