"""Discrete to continuous time by the matrix logarithm with zero-order hold.

The exact zero-order-hold discretisation of ``x' = A x + B u`` over a step
``dt`` is the matrix exponential of an augmented matrix::

    expm([[A, B], [0, 0]] * dt) = [[Ad, Bd], [0, I]]

so the inverse is its principal matrix logarithm (paper section 4: "the
matrix logarithm method with zero-order hold")::

    logm([[Ad, Bd], [0, I]]) / dt = [[A, B], [0, 0]]

``C`` and ``D`` are unchanged. The principal logarithm is real only if no
eigenvalue of ``Ad`` lies on the closed negative real axis; a real negative
discrete pole (typical of an over-parameterised ARX fit to noisy data, where
the extra pole chases the noise at the Nyquist frequency) has no real
continuous equivalent, and :class:`D2CError` says so. Continuous poles
with ``|Im s| >= pi / dt`` alias and cannot be recovered either.

Examples
--------
>>> import numpy as np
>>> from scipy import signal
>>> A = np.array([[0.0, 1.0], [0.0, -9.65]]); B = np.array([[0.0], [1540.0]])
>>> C = np.array([[1.0, 0.0]]); D = np.zeros((1, 1))
>>> Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), 0.02, method="zoh")
>>> A2, B2, C2, D2 = d2c_ss(Ad, Bd, Cd, Dd, 0.02)
>>> bool(np.allclose(A2, A, atol=1e-9) and np.allclose(B2, B, rtol=1e-9))
True
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import linalg, signal

from sysid.arx import IdentificationError


class D2CError(IdentificationError):
    """The discrete model has no real continuous zero-order-hold equivalent."""


def _check_poles(Ad: np.ndarray, tol: float = 1e-12) -> None:
    if Ad.size == 0:
        return
    eig = np.linalg.eigvals(Ad)
    for p in eig:
        if abs(p) <= tol:
            raise D2CError(
                f"discrete pole at z = {p.real:.4g} (zero): the log of 0 is undefined, so this model "
                "(a pure delay or an over-parameterised fit) has no continuous ZOH equivalent; lower na"
            )
        if abs(p.imag) <= 1e-9 * max(1.0, abs(p)) and p.real < 0:
            raise D2CError(
                f"discrete pole at z = {p.real:.4g} on the negative real axis has no real continuous "
                "zero-order-hold equivalent (it oscillates at the Nyquist frequency); lower the model "
                "order, low-pass pre-filter the data, or check the sample period"
            )


def d2c_ss(Ad, Bd, Cd, Dd, dt_s: float):
    """Continuous ``(A, B, C, D)`` whose ZOH discretisation at ``dt_s`` is the given one.

    Parameters
    ----------
    Ad : array_like, shape (n, n)
    Bd : array_like, shape (n, m)
    Cd : array_like, shape (p, n)
    Dd : array_like, shape (p, m)
    dt_s : float
        Sample period, s.

    Raises
    ------
    D2CError
        If a discrete pole is zero or real negative.
    """
    Ad = np.atleast_2d(np.asarray(Ad, float))
    Bd = np.asarray(Bd, float).reshape(Ad.shape[0], -1)
    Cd = np.asarray(Cd, float).reshape(-1, Ad.shape[0])
    Dd = np.asarray(Dd, float).reshape(Cd.shape[0], Bd.shape[1])
    if not dt_s > 0:
        raise IdentificationError(f"sample period must be positive, got {dt_s}")
    n, m = Bd.shape
    _check_poles(Ad)
    M = np.zeros((n + m, n + m))
    M[:n, :n] = Ad
    M[:n, n:] = Bd
    M[n:, n:] = np.eye(m)
    with warnings.catch_warnings():
        # scipy warns when its own error estimate is above ~1e-12; the round trip is checked below
        warnings.simplefilter("ignore", RuntimeWarning)
        L = linalg.logm(M)
    if np.iscomplexobj(L):
        if np.max(np.abs(L.imag)) > 1e-8 * max(1.0, np.max(np.abs(L.real))):
            raise D2CError("the matrix logarithm is not real: the discrete model has no real ZOH equivalent")
        L = L.real
    back = linalg.expm(L)
    if np.max(np.abs(back - M)) > 1e-8 * max(1.0, np.max(np.abs(M))):
        raise D2CError("the matrix logarithm did not converge (expm(logm(M)) != M): ill-conditioned model")
    L = L / dt_s
    return L[:n, :n], L[:n, n:], Cd.copy(), Dd.copy()


def d2c_tf(num, den, dt_s: float):
    """Continuous transfer function of a discrete ``H(z)`` by the ZOH matrix logarithm.

    Parameters
    ----------
    num, den : array_like
        ``H(z)`` in descending powers of ``z`` (``den`` monic after
        normalisation; ``num`` no longer than ``den``).
    dt_s : float
        Sample period, s.

    Returns
    -------
    num_s, den_s : ndarray
        ``H(s)`` in descending powers of ``s``; ``den_s`` monic, both of
        length ``n + 1``.
    """
    num = np.atleast_1d(np.asarray(num, float))
    den = np.atleast_1d(np.asarray(den, float))
    den = np.trim_zeros(den, "f")
    if den.size == 0:
        raise IdentificationError("denominator is zero")
    if num.size > den.size:
        lead = num[: num.size - den.size]
        if np.any(lead != 0):
            raise IdentificationError("H(z) is not proper (numerator degree above denominator)")
        num = num[num.size - den.size :]
    num = num / den[0]
    den = den / den[0]
    if den.size == 1:
        return num.copy(), den.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", signal.BadCoefficients)  # exact-zero leading numerator terms
        A, B, C, D = signal.tf2ss(num, den)
        Ac, Bc, Cc, Dc = d2c_ss(A, B, C, D, dt_s)
        num_s, den_s = signal.ss2tf(Ac, Bc, Cc, Dc)
    num_s = np.atleast_2d(num_s)[0]
    pad = den_s.size - num_s.size
    if pad > 0:
        num_s = np.concatenate([np.zeros(pad), num_s])
    return num_s, den_s


def c2d_tf(num, den, dt_s: float):
    """Exact ZOH discretisation of ``H(s)`` (the inverse of :func:`d2c_tf`), equal-length num/den."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", signal.BadCoefficients)
        numd, dend, _ = signal.cont2discrete((np.asarray(num, float), np.asarray(den, float)), dt_s, method="zoh")
    numd = np.atleast_2d(numd)[0]
    pad = dend.size - numd.size
    if pad > 0:
        numd = np.concatenate([np.zeros(pad), numd])
    return numd, dend
