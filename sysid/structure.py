"""Simplification to the physical structure (paper sections 4.1-4.3).

Two ways from data to the physical transfer function are provided, and the
pipeline reports both:

1. **The paper's way** (:func:`simplify_tf`): take the continuous transfer
   function converted from the ARX fit, drop the numerator's small
   coefficients (keep only the constant term) and move the pole nearest
   the origin to the origin (roll, pitch, yaw), or factor the denominator
   into a slow and a fast quadratic (heave).

2. **The constrained fit** (:class:`StructuredOE`): fit the physical
   structure itself to the measured output by output error, i.e. minimise
   ``sum (y_measured - y_simulated)^2`` where the simulation is the exact
   zero-order-hold response of the structure to the measured input. Output
   error is the maximum-likelihood estimate when the only noise is white
   sensor noise (the tracker), and it is unbiased where direct least
   squares on the equation error is not. It is solved by variable
   projection: the gain, an input (or output) trim offset and the initial
   state enter the simulated output linearly and are eliminated by linear
   least squares for every trial of the nonlinear pole parameters, which
   is one number for roll, pitch and yaw and four for heave.

Structures (``kind``):

``"integrator_pole"``
    ``K / (s (s + a))``; eq. (30) for roll and pitch, and the yaw model
    ``(1/I_zz) / (s (s + K_g/I_zz))`` of section 4.2.
``"two_second_order"``
    ``K3K4 / ((s^2 + K1 s + K2)(s^2 + K5 s + K6))``; section 4.3.
``"second_order"``
    ``K / (s^2 + K1 s + K2)``: eq. (31) alone, heave without the collective
    compliance (for data in which the compliance mode is below the noise).
``"two_second_order_accel"``
    ``s^2 K3K4 / ((s^2 + K1 s + K2)(s^2 + K5 s + K6))``: the same heave
    structure seen by an accelerometer (vertical acceleration = s^2 height).

:class:`HeaveJointOE` fits the heave structure to the height and the vertical
acceleration at once (one set of K1, K2, K5, K6, K3K4), each channel weighted by
its own noise level: beyond the paper, which had the tracker only.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize, signal

from sitl.sensors import FRAME_S
from sysid.arx import IdentificationError, free_response_basis

KINDS = ("integrator_pole", "two_second_order", "second_order", "two_second_order_accel")
#: Samples on which the acceleration structure's start grid is ranked and its delay chosen.
GRID_SAMPLES = 1000
#: Input delays (samples) tried by ``nk="auto"``. (Allowing -1 as well made the choice between
#: 0 and -1 fragile on noisy roll and heave records: one sample trades against the pole.)
DELAYS = (0, 1, 2, 3)


# ----------------------------------------------------------------------
# The paper's simplification of an identified continuous H(s)
# ----------------------------------------------------------------------
def simplify_tf(num_s, den_s, kind: str) -> dict:
    """Simplify an identified continuous ``H(s)`` to the physical structure, as the paper does.

    Returns a dict with the structure's coefficients (``K``, ``a`` or
    ``K``, ``K1``, ``K2``, ``K5``, ``K6``), ``num``, ``den`` of the
    simplified form, and what was dropped.
    """
    num_s = np.trim_zeros(np.asarray(num_s, float), "f")
    den_s = np.asarray(den_s, float)
    den_s = den_s / den_s[0]
    poles = np.roots(den_s)
    if kind == "integrator_pole":
        if poles.size < 2:
            raise IdentificationError("integrator+pole needs a continuous model with at least two poles")
        real = poles[np.abs(poles.imag) < 1e-9 * np.maximum(1, np.abs(poles))].real
        if real.size < 2:
            raise IdentificationError(
                f"identified poles {np.round(poles, 4).tolist()} are complex: no integrator+pole structure"
            )
        order = np.argsort(np.abs(real))
        p0, p1 = real[order[0]], real[order[1]]
        K = float(num_s[-1]) if num_s.size else 0.0
        a = float(-p1)
        return {
            "form": "K/(s*(s+a))",
            "K": K,
            "a": a,
            "num": [K],
            "den": [1.0, a, 0.0],
            "pole_moved_to_origin": float(p0),
            "numerator_dropped": [float(v) for v in num_s[:-1]],
            "poles_dropped": [complex(p).real if abs(complex(p).imag) < 1e-12 else str(complex(p))
                              for p in np.delete(poles, np.where(np.isin(poles.real, [p0, p1]))[0])],
        }
    if kind == "two_second_order":
        if poles.size != 4:
            raise IdentificationError(f"heave structure needs 4 continuous poles, the model has {poles.size}")
        q_slow, q_fast = _pair_quadratics(poles)
        K = float(num_s[-1]) if num_s.size else 0.0
        return {
            "form": "K3K4/((s^2+K1*s+K2)*(s^2+K5*s+K6))",
            "K": K,
            "K1": q_slow[1],
            "K2": q_slow[2],
            "K5": q_fast[1],
            "K6": q_fast[2],
            "num": [K],
            "den": np.polymul(q_slow, q_fast).tolist(),
            "numerator_dropped": [float(v) for v in num_s[:-1]],
        }
    raise IdentificationError(f"unknown structure {kind!r}; one of {KINDS}")


def _pair_quadratics(poles):
    """Split four poles into a slow and a fast real quadratic (complex pairs kept together)."""
    poles = np.asarray(poles, complex)
    cplx = [p for p in poles if p.imag > 1e-9 * max(1, abs(p))]
    real = sorted([p.real for p in poles if abs(p.imag) <= 1e-9 * max(1, abs(p))], key=abs)
    quads = [np.real(np.poly([p, np.conj(p)])) for p in cplx]
    # Real poles pair up by magnitude: the two slowest together, the rest together.
    while len(real) >= 2:
        quads.append(np.real(np.poly([real.pop(0), real.pop(0)])))
    quads.sort(key=lambda q: abs(q[2]))
    return [float(v) for v in quads[0]], [float(v) for v in quads[1]]


# ----------------------------------------------------------------------
# Constrained output-error fit
# ----------------------------------------------------------------------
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


def _zoh(num, den, dt_s):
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


def _check_record(u, outputs, what: str = "input and output"):
    """The checks every output-error fit makes on its record; ``outputs`` are arrays like ``u``."""
    if any(y.shape != u.shape for y in outputs) or u.ndim != 1:
        raise IdentificationError(f"{what} must be 1-D arrays of equal length")
    if u.size < 50:
        raise IdentificationError(f"record too short for an output-error fit: {u.size} samples (need >= 50)")
    if np.ptp(u) == 0:
        raise IdentificationError("the input is constant: nothing excites the dynamics")


def _projected_residual(design, y: np.ndarray) -> np.ndarray:
    """Output error left after the linear coefficients are eliminated (variable projection).

    ``design()`` builds the columns for one trial of the nonlinear parameters; an
    unstable trial pole over a long record overflows them, and gets a large, finite
    penalty instead.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        X = design()
        if not np.all(np.isfinite(X)) or np.abs(X).max() > 1e150:
            return 1e3 * (y - y.mean()) + 1e3 * np.std(y) + 1.0
        r = y - X @ lstsq(X, y)
    return r if np.all(np.isfinite(r)) else 1e3 * (y - y.mean()) + 1e3 * np.std(y) + 1.0


#: How the output-error fits' covariance is computed: ``"sandwich"`` (default; the Gauss-Newton
#: covariance widened where the residual is not white, :func:`sandwich_covariance`, with the
#: residual's autoregressive noise model) or
#: ``"gauss-newton"`` (white residual assumed; kept for the coverage study, scripts/std_coverage.py).
COVARIANCE = "sandwich"


def _oe_covariance(design, theta: np.ndarray, c: np.ndarray, r: np.ndarray, segments=None) -> np.ndarray:
    """Covariance of ``[gain, theta...]`` of a variable-projection fit.

    ``design(theta)`` gives the columns (gain first); the Jacobian is the columns
    (all linear coefficients estimated jointly) beside central differences of the
    fitted output in each nonlinear parameter; the residual variance is that of
    ``r`` over its degrees of freedom. Unless :data:`COVARIANCE` says otherwise the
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
    if COVARIANCE == "sandwich":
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


def _slow_pair_first(theta: np.ndarray) -> np.ndarray:
    """Heave ``[K1, K2, K5, K6]`` with the slow pair first (the optimiser may exchange them)."""
    return theta[[2, 3, 0, 1]] if theta[1] > theta[3] else theta


def _stds(cov: np.ndarray, theta: np.ndarray, bounded: bool) -> np.ndarray:
    """Standard errors of ``[gain, theta...]``; a bounded parameter stopped at its bound (0) has none."""
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    if bounded:
        at_bound = np.concatenate([[False], theta <= 1e-6 * max(1.0, float(np.abs(theta).max()))])
        sd = np.where(at_bound, np.inf, sd)
    return sd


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
    numd, dend = _zoh(num, den, dt_s)
    ud = _delay(np.asarray(u, float), nk)
    n = ud.size
    cols = [signal.lfilter(numd, dend, ud)]
    integrating = kind == "integrator_pole"
    cols.append(signal.lfilter(numd, dend, np.ones(n)) if integrating else np.ones(n))
    basis = free_response_basis(numd, dend, n)
    names = ["gain", "input_offset" if integrating else "output_offset"]
    names += [f"x0_{j}" for j in range(basis.shape[1])]
    return np.column_stack(cols + [basis]), names


class StructuredOE:
    """Output-error fit of a physical transfer-function structure (variable projection).

    Parameters
    ----------
    kind : {"integrator_pole", "two_second_order"}
    dt_s : float
        Sample period, s (the input is treated as zero-order held).
    nk : int or "auto"
        Input delay in samples; ``"auto"`` tries :data:`DELAYS` (0..3) and keeps the best.
    theta0 : array_like, optional
        Start for the nonlinear parameters (``[a]`` or ``[K1, K2, K5, K6]``),
        e.g. from the ARX model. Without it a coarse grid is searched.
    local : bool
        With ``theta0``: refine from it alone, without the grid's starts (a re-fit
        of part of a record whose optimum is known, e.g. the held-out validation's).

    Attributes
    ----------
    theta_ : ndarray
        Nonlinear parameters at the optimum.
    gain_ : float
        ``K`` (roll/pitch/yaw) or ``K3K4`` (heave).
    linear_ : dict
        All linear coefficients by name (gain, offset, initial state).
    params_ : dict
        ``{"K": .., "a": ..}`` or ``{"K": .., "K1": .., "K2": .., "K5": .., "K6": ..}``.
    cov_ : ndarray
        Covariance of ``[K, theta...]`` from the Gauss-Newton Hessian and the
        residual variance.
    std_ : dict
        Standard errors of ``params_``.
    residual_std_ : float
        RMS of the output error at the optimum.
    nk_ : int
        Delay used.
    y_fit_ : ndarray
        Simulated output on the fitted record.
    """

    def __init__(self, kind: str = "integrator_pole", dt_s: float = FRAME_S, nk="auto", theta0=None,
                 local: bool = False):
        self.kind = kind
        self.dt_s = dt_s
        self.nk = nk
        self.theta0 = theta0
        self.local = local

    # variable projection: eliminate the linear coefficients
    def _solve_linear(self, theta, u, y, nk):
        cols, names = structure_columns(self.kind, theta, u, self.dt_s, nk)
        return lstsq(cols, y), cols, names

    def _resid(self, theta, u, y, nk):
        return _projected_residual(lambda: structure_columns(self.kind, theta, u, self.dt_s, nk)[0], y)

    def _start_grid(self, duration_s: float):
        if self.kind == "integrator_pole":
            # unstable trial poles only as far as e^(-a T) stays representable
            neg = [v for v in (-2.0, -0.5) if -v * duration_s < 200]
            return [np.array([v]) for v in np.concatenate([neg, [0.0], np.geomspace(0.2, 150, 40)])]
        if self.kind == "second_order":
            return [np.array([2 * z * w, w * w]) for w in (0.3, 1.0, 3.0, 10.0) for z in (0.2, 0.5, 1.0)]
        if self.kind == "two_second_order_accel":
            # the acceleration is dominated by the lightly damped compliance mode, whose cost valleys
            # are narrow (width ~ damping ratio x frequency): a dense grid of the fast pair, the slow
            # pair from theta0 (the height fit) when given
            k1, k2 = (float(self.theta0[0]), float(self.theta0[1])) if self.theta0 is not None else (1.0, 1.0)
            return [np.array([max(k1, 1e-3), max(k2, 1e-3), 2 * z * w, w * w])
                    for w in np.geomspace(10.0, 250.0, 48) for z in (0.1, 0.3, 0.7)]
        # heave: slow pair near the origin, fast pair in the actuator band
        grid = []
        for w_slow in (0.3, 1.0, 3.0):
            for w_fast in (20.0, 50.0, 100.0):
                for z_fast in (0.2, 0.5):
                    grid.append(np.array([w_slow, w_slow**2, 2 * z_fast * w_fast, w_fast**2]))
        return grid

    def _fit_one(self, u, y, nk, grid_costs=None, use_theta0=True):
        starts = []
        if self.theta0 is not None and use_theta0:
            t0 = np.asarray(self.theta0, float)
            if self.kind != "integrator_pole":
                t0 = np.maximum(t0, 1e-6)
            starts.append(t0)
            if self.local:
                return self._refine(u, y, nk, t0)
        # always also start from the best points of a coarse grid: the heave cost surface is flat
        # along the compliance pair and a single start can stop on its edge
        grid = self._start_grid(u.size * self.dt_s)
        if grid_costs is None:
            # the acceleration's grid is ranked on the first GRID_SAMPLES only: the valleys do not move
            m = u.size if self.kind != "two_second_order_accel" else min(u.size, GRID_SAMPLES)
            grid_costs = [float(np.sum(self._resid(t, u[:m], y[:m], nk) ** 2)) for t in grid]
        n_best = 1 if self.kind == "integrator_pole" else 2
        starts += [grid[i] for i in np.argsort(grid_costs)[:n_best]]
        best = None
        for t0 in starts:
            sol = self._refine(u, y, nk, t0)
            if best is None or sol.cost < best.cost:
                best = sol
        return best

    def _refine(self, u, y, nk, t0):
        t0 = np.asarray(t0, float)
        bounds = (-np.inf, np.inf) if self.kind == "integrator_pole" else (np.zeros(t0.size), np.full(t0.size, np.inf))
        return optimize.least_squares(self._resid, t0, args=(u, y, nk), bounds=bounds,
                                      x_scale=np.maximum(np.abs(t0), 1.0), xtol=1e-10, ftol=1e-12)

    def fit(self, u, y):
        """Fit to input ``u`` (pilot-command units) and measured output ``y``."""
        u = np.asarray(u, float)
        y = np.asarray(y, float)
        _check_record(u, (y,))
        if self.nk == "auto" and self.kind == "two_second_order_accel":
            nk, costs = self._accel_delay_search(u, y)
            sol = self._fit_one(u, y, nk, grid_costs=costs, use_theta0=False)
        elif self.nk == "auto":
            # Fit at one sample of delay (with the full start search), then re-fit at the
            # other delays from that optimum; keep the delay of least output error.
            sol, nk = self._fit_one(u, y, 1), 1
            for d in DELAYS:
                if d == 1:
                    continue
                cand = self._refine(u, y, d, sol.x)
                if cand.cost < sol.cost:
                    sol, nk = cand, d
        else:
            nk = int(self.nk)
            sol = self._fit_one(u, y, nk)
        theta = np.asarray(sol.x, float)
        if self.kind in ("two_second_order", "two_second_order_accel"):
            theta = _slow_pair_first(theta)
        c, cols, names = self._solve_linear(theta, u, y, nk)
        y_fit = cols @ c
        r = y - y_fit
        self.nk_ = nk
        self.theta_ = theta
        self.linear_ = dict(zip(names, (float(v) for v in c), strict=True))
        self.gain_ = float(c[0])
        self.y_fit_ = y_fit
        self.residual_std_ = float(np.sqrt(np.mean(r**2)))
        self.params_ = self._params(self.gain_, theta)
        self.cov_ = _oe_covariance(lambda th: structure_columns(self.kind, th, u, self.dt_s, nk)[0], theta, c, r)
        sd = _stds(self.cov_, theta, bounded=self.kind != "integrator_pole")
        self.std_ = dict(zip(self.params_.keys(), (float(v) for v in sd), strict=True))
        self.success_ = bool(sol.success)
        return self

    def _params(self, K, theta):
        if self.kind == "integrator_pole":
            return {"K": float(K), "a": float(theta[0])}
        if self.kind == "second_order":
            return {"K": float(K), "K1": float(theta[0]), "K2": float(theta[1])}
        return {"K": float(K), "K1": float(theta[0]), "K2": float(theta[1]),
                "K5": float(theta[2]), "K6": float(theta[3])}

    def _accel_delay_search(self, u, y):
        """``(delay, grid costs at it)`` for the acceleration structure, on the first GRID_SAMPLES.

        The compliance mode's phase moves ~90 deg per sample of delay at 12 Hz: an
        optimum found at a wrong delay lies in another valley, so every delay gets its
        own dense start grid, and the delay whose best grid point is best wins (at a
        wrong delay no point of the grid comes close).
        """
        m = min(u.size, GRID_SAMPLES)
        grid = self._start_grid(m * self.dt_s)
        best = None
        for d in DELAYS:
            costs = [float(np.sum(self._resid(t, u[:m], y[:m], d) ** 2)) for t in grid]
            if best is None or min(costs) < min(best[1]):
                best = (d, costs)
        return best

    def simulate(self, u, y_measured=None, n_init: int = 50):
        """Simulate the fitted structure on an input record.

        The trim offset (input offset of an integrating structure, output
        offset otherwise) is the fitted one; the initial state is re-estimated
        by least squares on the first ``n_init`` samples of ``y_measured``
        (the paper's procedure, Fig. 12) if it is given, else zero.
        """
        u = np.asarray(u, float)
        cols, names = structure_columns(self.kind, self.theta_, u, self.dt_s, self.nk_)
        forced = self.gain_ * cols[:, 0] + getattr(self, "linear_", {}).get(names[1], 0.0) * cols[:, 1]
        rest = cols[:, 2:]
        if y_measured is None:
            return forced
        m = min(max(n_init, rest.shape[1] + 1), u.size)
        c, *_ = np.linalg.lstsq(rest[:m], np.asarray(y_measured, float)[:m] - forced[:m], rcond=None)
        return forced + rest @ c

    def term_shares(self, u, y) -> dict:
        """Each linear term's share of the explained output (SysIdentPy-style), by name.

        The share of a term is the drop in explained sum of squares when it is
        left out (the rest re-fitted), normalised over the terms: it shows how
        much of the fit the dynamics carry against the trim offset and the
        initial state.
        """
        u = np.asarray(u, float)
        y = np.asarray(y, float)
        cols, names = structure_columns(self.kind, self.theta_, u, self.dt_s, self.nk_)
        full = float(np.sum((y - cols @ lstsq(cols, y)) ** 2))
        groups = {"dynamics (gain)": [0], "trim offset": [1], "initial state": list(range(2, cols.shape[1]))}
        drop = {}
        for g, idx in groups.items():
            keep = [i for i in range(cols.shape[1]) if i not in idx]
            sub = cols[:, keep]
            drop[g] = max(float(np.sum((y - sub @ lstsq(sub, y)) ** 2)) - full, 0.0)
        tot = sum(drop.values()) or 1.0
        return {g: v / tot for g, v in drop.items()}

    def describe(self, u=None, y=None, output_unit: str = "rad") -> str:
        """The fitted structure, each coefficient named physically (with its share if data are given)."""
        p, sd = self.params_, self.std_
        if self.kind == "integrator_pole":
            lines = ["K/(s (s + a)), eq. (30) / section 4.2 (output error)",
                     f"  control gain K (M_delta / I, or 1 / I_zz) = {p['K']:.5g} +- {sd['K']:.2g}",
                     f"  rate-damping pole a (M_rate / I, or K_g / I_zz) = {p['a']:.5g} +- {sd['a']:.2g} 1/s"]
        elif self.kind == "second_order":
            lines = ["K / (s^2 + K1 s + K2), eq. (31) without the compliance (output error)",
                     f"  thrust gain K = {p['K']:.5g} +- {sd['K']:.2g}",
                     f"  inflow damping K1 = {p['K1']:.5g} +- {sd['K1']:.2g} 1/s",
                     f"  ground effect K2 = {p['K2']:.5g} +- {sd['K2']:.2g} 1/s^2"]
        else:
            lines = ["K3K4 / ((s^2 + K1 s + K2)(s^2 + K5 s + K6)), section 4.3 (output error)",
                     f"  thrust gain x compliance gain K3K4 = {p['K']:.5g} +- {sd['K']:.2g}",
                     f"  inflow damping K1 = {p['K1']:.5g} +- {sd['K1']:.2g} 1/s",
                     f"  ground effect K2 = {p['K2']:.5g} +- {sd['K2']:.2g} 1/s^2",
                     f"  collective compliance damping K5 = {p['K5']:.5g} +- {sd['K5']:.2g} 1/s",
                     f"  collective compliance stiffness K6 = {p['K6']:.5g} +- {sd['K6']:.2g} 1/s^2"]
        lines.append(f"  input delay {self.nk_} samples; output error RMS {self.residual_std_:.4g} {output_unit}")
        if u is not None and y is not None:
            for g, share in self.term_shares(u, y).items():
                lines.append(f"  share of the explained output: {g} {100 * share:.1f} %")
        return "\n".join(lines)

    def tf(self):
        """``(num, den)`` of the fitted continuous structure, with its gain."""
        num, den = structure_tf(self.kind, self.theta_)
        return num * self.gain_, den


def choose_accel_delay(u, y, dt_s: float = FRAME_S) -> int:
    """The input delay (samples, of :data:`DELAYS`) of a vertical-acceleration record, as the
    acceleration structure's ``nk="auto"`` fit chooses it, without the fit."""
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    _check_record(u, (y,))
    return StructuredOE(kind="two_second_order_accel", dt_s=dt_s)._accel_delay_search(u, y)[0]


def nested_mode_test(u, y, nk: int, full: "StructuredOE | None" = None, dt_s: float = FRAME_S,
                     alpha: float = 0.01) -> dict:
    """Do the data resolve the heave structure's compliance pair? A likelihood-ratio test.

    Compares the output error of ``two_second_order`` with the nested
    ``second_order`` (the compliance infinitely stiff, its static gain kept):
    ``statistic = (SSE_reduced - SSE_full) / sigma^2`` with sigma^2 from the full
    fit. The full structure has four more free numbers (K5, K6 and two initial
    states), so the statistic is compared with the chi-square tail of 4 degrees
    of freedom; and since a lightly damped pair can always be placed on the
    largest noise peak of the record, at ``alpha / n_freq`` (Bonferroni over the
    ``n_freq = N / 2`` periodogram bins, the look-elsewhere effect): a false
    "resolved" in at most about ``alpha`` of records without a visible mode. When the pair is not resolved, its local
    Gauss-Newton standard deviations mean nothing (the fit sits on a noise peak)
    and must not be reported.
    """
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    full = full if full is not None else StructuredOE("two_second_order", dt_s=dt_s, nk=nk).fit(u, y)
    red = StructuredOE("second_order", dt_s=dt_s, nk=nk).fit(u, y)
    sse_full = float(np.sum((y - full.y_fit_) ** 2))
    sse_red = float(np.sum((y - red.y_fit_) ** 2))
    dof = max(u.size - len(full.linear_) - full.theta_.size, 1)
    stat = (sse_red - sse_full) / (sse_full / dof) if sse_full > 0 else float("inf")
    from scipy.stats import chi2  # noqa: PLC0415

    threshold = float(chi2.isf(alpha / max(u.size / 2.0, 1.0), df=4))
    return {"statistic": float(stat), "threshold": threshold, "resolved": bool(stat > threshold),
            "alpha": alpha, "reduced": red.params_, "reduced_std": red.std_}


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


class HeaveJointOE:
    """Output-error fit of the heave structure to height *and* vertical acceleration.

    Maximum likelihood for white noise of RMS ``sigma_h_m`` on the height and
    ``sigma_a_m_s2`` on the acceleration: the residuals are stacked, each
    divided by its channel's noise level. The nonlinear parameters
    ``[K1, K2, K5, K6]`` and the gain ``K3K4`` are shared (the acceleration is
    the second derivative of the height); each channel keeps its own output
    offset (the accelerometer reads -g and its bias) and initial state, and its
    own input delay (``nk_h``, ``nk_a``: the sensors' latencies may differ).

    Attributes after :meth:`fit`: ``theta_``, ``gain_``, ``params_``, ``std_``,
    ``cov_`` (of ``[K, theta...]``), ``residual_std_h_``, ``residual_std_a_``,
    ``chi2_per_dof_`` (about 1 when the noise levels are right), and
    :meth:`height_model` / :meth:`accel_model`, fitted :class:`StructuredOE`
    objects for simulation and plotting.
    """

    KIND_H, KIND_A = "two_second_order", "two_second_order_accel"

    def __init__(self, dt_s: float = FRAME_S, nk_h: int = 0, nk_a: int = 0, sigma_h_m: float = 0.0127,
                 sigma_a_m_s2: float = 0.05, theta0=None):
        for name, v in (("sigma_h_m", sigma_h_m), ("sigma_a_m_s2", sigma_a_m_s2)):
            if not (np.isfinite(v) and v > 0):
                raise IdentificationError(f"{name} must be a positive noise level, got {v!r}")
        self.dt_s = dt_s
        self.nk_h, self.nk_a = int(nk_h), int(nk_a)
        self.sigma_h, self.sigma_a = float(sigma_h_m), float(sigma_a_m_s2)
        self.theta0 = theta0

    def _design(self, theta, u):
        ch, names_h = structure_columns(self.KIND_H, theta, u, self.dt_s, self.nk_h)
        ca, names_a = structure_columns(self.KIND_A, theta, u, self.dt_s, self.nk_a)
        n = u.size
        gain = np.concatenate([ch[:, 0] / self.sigma_h, ca[:, 0] / self.sigma_a])
        rest_h = np.vstack([ch[:, 1:] / self.sigma_h, np.zeros((n, ch.shape[1] - 1))])
        rest_a = np.vstack([np.zeros((n, ca.shape[1] - 1)), ca[:, 1:] / self.sigma_a])
        names = ["gain"] + [f"h.{v}" for v in names_h[1:]] + [f"a.{v}" for v in names_a[1:]]
        return np.column_stack([gain, rest_h, rest_a]), names

    def _stacked(self, h, a):
        return np.concatenate([h / self.sigma_h, a / self.sigma_a])

    def _resid(self, theta, u, ys):
        return _projected_residual(lambda: self._design(theta, u)[0], ys)

    def fit(self, u, h, a):
        u, h, a = (np.asarray(v, float) for v in (u, h, a))
        _check_record(u, (h, a), what="input, height and acceleration")
        ys = self._stacked(h, a)
        if self.theta0 is not None:
            # the acceleration-only optimum: in the right valley (the acceleration fixes the fast pair)
            starts = [np.maximum(np.asarray(self.theta0, float), 1e-6)]
        else:
            grid = StructuredOE(kind=self.KIND_A, dt_s=self.dt_s)._start_grid(u.size * self.dt_s)
            m = min(u.size, GRID_SAMPLES)
            ys_m = np.concatenate([h[:m] / self.sigma_h, a[:m] / self.sigma_a])
            costs = [float(np.sum(self._resid(t, u[:m], ys_m) ** 2)) for t in grid]
            starts = [grid[i] for i in np.argsort(costs)[:3]]
        best = None
        for t0 in starts:
            sol = optimize.least_squares(self._resid, t0, args=(u, ys), bounds=(np.zeros(4), np.full(4, np.inf)),
                                         x_scale=np.maximum(np.abs(t0), 1.0), xtol=1e-10, ftol=1e-12)
            if best is None or sol.cost < best.cost:
                best = sol
        theta = _slow_pair_first(np.asarray(best.x, float))
        X, names = self._design(theta, u)
        c = lstsq(X, ys)
        r = ys - X @ c
        n = u.size
        self.theta_ = theta
        self.gain_ = float(c[0])
        self.linear_ = dict(zip(names, (float(v) for v in c), strict=True))
        fit = X @ c
        self.y_fit_h_, self.y_fit_a_ = fit[:n] * self.sigma_h, fit[n:] * self.sigma_a
        self.residual_std_h_ = float(np.sqrt(np.mean(r[:n] ** 2))) * self.sigma_h
        self.residual_std_a_ = float(np.sqrt(np.mean(r[n:] ** 2))) * self.sigma_a
        dof = max(r.size - X.shape[1] - theta.size, 1)
        self.chi2_per_dof_ = float(r @ r) / dof
        self.params_ = {"K": self.gain_, "K1": float(theta[0]), "K2": float(theta[1]),
                        "K5": float(theta[2]), "K6": float(theta[3])}
        self.cov_ = _oe_covariance(lambda th: self._design(th, u)[0], theta, c, r, segments=(n,))
        sd = _stds(self.cov_, theta, bounded=True)
        self.std_ = dict(zip(self.params_.keys(), (float(v) for v in sd), strict=True))
        self.success_ = bool(best.success)
        return self

    def _channel_model(self, kind, nk, prefix, residual_std, y_fit):
        oe = StructuredOE(kind=kind, dt_s=self.dt_s, nk=nk)
        oe.y_fit_ = y_fit
        oe.nk_, oe.theta_, oe.gain_ = nk, self.theta_.copy(), self.gain_
        oe.linear_ = {"gain": self.gain_} | {k[len(prefix):]: v for k, v in self.linear_.items()
                                              if k.startswith(prefix)}
        oe.params_, oe.std_, oe.cov_ = dict(self.params_), dict(self.std_), self.cov_.copy()
        oe.residual_std_ = residual_std
        oe.success_ = self.success_
        return oe

    def height_model(self) -> StructuredOE:
        """The joint fit as a height model (``simulate``, ``tf``, ``describe`` as for a height-only fit)."""
        return self._channel_model(self.KIND_H, self.nk_h, "h.", self.residual_std_h_, self.y_fit_h_)

    def accel_model(self) -> StructuredOE:
        """The joint fit as a vertical-acceleration model."""
        return self._channel_model(self.KIND_A, self.nk_a, "a.", self.residual_std_a_, self.y_fit_a_)
