"""The physical structures as simulated: their transfer functions and exact zero-order-hold responses.

``structure_tf`` gives a structure's unit-gain continuous transfer function for its
nonlinear parameters (the kinds in :data:`KINDS`, described in :mod:`sysid.structure`);
:func:`zoh` its exact zero-order-hold discretisation; :func:`structure_columns` the columns
whose linear combination (gain, trim offset, initial state) is its simulated output, the
design of the variable-projection fits in :mod:`sysid.structured_oe` and :mod:`sysid.heave_oe`.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from sysid.arx import IdentificationError, free_response_basis

KINDS = ("integrator_pole", "two_second_order", "second_order", "two_second_order_accel")


def structure_tf(kind: str, theta) -> tuple[np.ndarray, np.ndarray]:
    """Unit-gain continuous ``(num, den)`` of the structure for nonlinear parameters ``theta``."""
    theta = np.asarray(theta, float)
    if kind == "integrator_pole":
        (a,) = theta
        return np.array([1.0]), np.array([1.0, a, 0.0])
    if kind == "two_second_order":
        k1, k2, k5, k6 = theta
        return np.array([1.0]), np.convolve([1.0, k1, k2], [1.0, k5, k6])
    if kind == "second_order":
        k1, k2 = theta
        return np.array([1.0]), np.array([1.0, k1, k2])
    if kind == "two_second_order_accel":
        k1, k2, k5, k6 = theta
        return np.array([1.0, 0.0, 0.0]), np.convolve([1.0, k1, k2], [1.0, k5, k6])
    raise IdentificationError(f"unknown structure {kind!r}; one of {KINDS}")


def expm_small(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring with a degree-18 Taylor sum.

    Plain numpy products; for the 3x3..5x5 matrices here it is ~15x faster than
    :func:`scipy.linalg.expm` (whose LAPACK calls pay a thread start-up on a
    loaded machine) and agrees with it to ~1e-14 relative.
    """
    n1 = float(np.abs(M).sum(axis=0).max()) if M.size else 0.0
    s = max(0, int(np.ceil(np.log2(n1))) + 1) if n1 > 0 else 0
    X = M / 2.0**s
    E = np.eye(M.shape[0])
    T = np.eye(M.shape[0])
    for k in range(1, 19):
        T = T @ X / k
        E = E + T
    for _ in range(s):
        E = E @ E
    return E


def zoh(num, den, dt_s):
    """Exact zero-order-hold ``H(z)`` of a strictly proper ``num/den``.

    Controller canonical form and ``expm_small`` of the augmented matrix give
    (Ad, Bd); the denominator is the characteristic polynomial of Ad, the
    numerator comes from the Markov parameters h_i = C Ad^(i-1) Bd as
    ``num_d[k] = sum_j den_d[j] h[k-j]``. (The textbook ``poly(Ad - Bd C) - poly(Ad)``,
    which :func:`scipy.signal.ss2tf` uses, cancels: on the heave structure, whose
    numerator is ~1e-8 of its denominator, it kept only 8 digits, and the
    finite-difference Jacobians of the fits then saw that rounding instead of the
    compliance pair. This form is exact to ~1e-13 against a 60-digit reference.)
    """
    den = np.asarray(den, float)
    num = np.atleast_1d(np.asarray(num, float))
    a = den[1:] / den[0]
    n = a.size
    c = np.zeros(n)
    c[n - num.size:] = num / den[0]   # strictly proper: num has at most n coefficients
    M = np.zeros((n + 1, n + 1))
    M[0, :n] = -a * dt_s
    M[np.arange(1, n), np.arange(0, n - 1)] = dt_s
    M[0, n] = dt_s
    E = expm_small(M)
    Ad, Bd = E[:n, :n], E[:n, n]
    dend = _charpoly(Ad)
    h = np.zeros(n + 1)      # Markov parameters, h[0] = D = 0
    v = Bd.copy()
    for i in range(1, n + 1):
        h[i] = c @ v
        v = Ad @ v
    numd = np.zeros(n + 1)
    for k in range(1, n + 1):
        numd[k] = dend[:k] @ h[k:0:-1]
    return numd, dend


def _charpoly(A: np.ndarray) -> np.ndarray:
    """Characteristic polynomial of a small matrix (Faddeev-LeVerrier; matrix products only)."""
    n = A.shape[0]
    coeffs = np.zeros(n + 1)
    coeffs[0] = 1.0
    Mk = np.zeros_like(A)
    eye = np.eye(n)
    for k in range(1, n + 1):
        Mk = A @ Mk + coeffs[k - 1] * eye
        coeffs[k] = -np.trace(A @ Mk) / k
    return coeffs


def lstsq(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares by column-scaled normal equations (fast for the few columns here);

    falls back to :func:`numpy.linalg.lstsq` when the scaled Gram matrix is ill-conditioned.
    """
    scale = np.sqrt(np.mean(X**2, axis=0))
    scale[scale == 0] = 1.0
    Xs = X / scale
    G = Xs.T @ Xs
    try:
        if np.linalg.cond(G) < 1e10:
            return np.linalg.solve(G, Xs.T @ y) / scale
    except np.linalg.LinAlgError:
        pass
    c, *_ = np.linalg.lstsq(Xs, y, rcond=None)
    return c / scale


def _delay(u: np.ndarray, nk: int) -> np.ndarray:
    """``u`` delayed by ``nk`` samples (negative: advanced, for an input stamped late, e.g. a
    reported "PWM in use" that describes the previous frame); ends held."""
    if nk == 0:
        return u
    if nk > 0:
        return np.concatenate([np.full(nk, u[0]), u[:-nk]])
    return np.concatenate([u[-nk:], np.full(-nk, u[-1])])


def structure_columns(kind: str, theta, u, dt_s: float, nk: int = 0) -> tuple[np.ndarray, list[str]]:
    """Columns whose linear combination is the structure's simulated output.

    Column 0 is the response to ``u`` of the unit-gain structure (so its
    coefficient is the gain ``K``); column 1 is the trim-offset column (the
    response to a constant input for an integrating structure, a constant
    output otherwise); the rest span the free responses (initial state).
    """
    num, den = structure_tf(kind, theta)
    numd, dend = zoh(num, den, dt_s)
    ud = _delay(np.asarray(u, float), nk)
    n = ud.size
    cols = [signal.lfilter(numd, dend, ud)]
    integrating = kind == "integrator_pole"
    cols.append(signal.lfilter(numd, dend, np.ones(n)) if integrating else np.ones(n))
    basis = free_response_basis(numd, dend, n)
    names = ["gain", "input_offset" if integrating else "output_offset"]
    names += [f"x0_{j}" for j in range(basis.shape[1])]
    return np.column_stack(cols + [basis]), names
