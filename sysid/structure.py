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
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import optimize, signal

from sysid.arx import IdentificationError, free_response_basis

KINDS = ("integrator_pole", "two_second_order", "second_order")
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
        return np.array([1.0]), np.polymul([1.0, k1, k2], [1.0, k5, k6])
    if kind == "second_order":
        k1, k2 = theta
        return np.array([1.0]), np.array([1.0, k1, k2])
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
    """Exact zero-order-hold ``H(z)`` of a strictly proper ``num/den`` (equal-length num/den)."""
    with warnings.catch_warnings():
        # ss2tf warns about the (exactly zero) leading numerator coefficient
        warnings.simplefilter("ignore", signal.BadCoefficients)
        A, B, C, D = signal.tf2ss(num, den)
        n = A.shape[0]
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = A * dt_s
        M[:n, n:] = B * dt_s
        E = expm_small(M)
        numd, dend = signal.ss2tf(E[:n, :n], E[:n, n:], C, D)
    return np.atleast_2d(numd)[0], dend


def _lstsq(X: np.ndarray, y: np.ndarray) -> np.ndarray:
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

    def __init__(self, kind: str = "integrator_pole", dt_s: float = 0.02, nk="auto", theta0=None):
        self.kind = kind
        self.dt_s = dt_s
        self.nk = nk
        self.theta0 = theta0

    # variable projection: eliminate the linear coefficients
    def _solve_linear(self, theta, u, y, nk):
        cols, names = structure_columns(self.kind, theta, u, self.dt_s, nk)
        return _lstsq(cols, y), cols, names

    def _resid(self, theta, u, y, nk):
        with np.errstate(over="ignore", invalid="ignore"):
            cols, _ = structure_columns(self.kind, theta, u, self.dt_s, nk)
            if not np.all(np.isfinite(cols)) or np.abs(cols).max() > 1e150:
                # an unstable trial pole over a long record: a large, finite penalty
                return 1e3 * (y - y.mean()) + 1e3 * np.std(y) + 1.0
        r = y - cols @ _lstsq(cols, y)
        return r if np.all(np.isfinite(r)) else 1e3 * (y - y.mean()) + 1e3 * np.std(y) + 1.0

    def _start_grid(self, duration_s: float):
        if self.kind == "integrator_pole":
            # unstable trial poles only as far as e^(-a T) stays representable
            neg = [v for v in (-2.0, -0.5) if -v * duration_s < 200]
            return [np.array([v]) for v in np.concatenate([neg, [0.0], np.geomspace(0.2, 150, 40)])]
        if self.kind == "second_order":
            return [np.array([2 * z * w, w * w]) for w in (0.3, 1.0, 3.0, 10.0) for z in (0.2, 0.5, 1.0)]
        # heave: slow pair near the origin, fast pair in the actuator band
        grid = []
        for w_slow in (0.3, 1.0, 3.0):
            for w_fast in (20.0, 50.0, 100.0):
                for z_fast in (0.2, 0.5):
                    grid.append(np.array([w_slow, w_slow**2, 2 * z_fast * w_fast, w_fast**2]))
        return grid

    def _fit_one(self, u, y, nk):
        starts = []
        if self.theta0 is not None:
            t0 = np.asarray(self.theta0, float)
            if self.kind != "integrator_pole":
                t0 = np.maximum(t0, 1e-6)
            starts.append(t0)
        # always also start from the best points of a coarse grid: the heave cost surface is flat
        # along the compliance pair and a single start can stop on its edge
        grid = self._start_grid(u.size * self.dt_s)
        costs = [float(np.sum(self._resid(t, u, y, nk) ** 2)) for t in grid]
        starts += [grid[i] for i in np.argsort(costs)[: (1 if self.kind == "integrator_pole" else 2)]]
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
        if u.shape != y.shape or u.ndim != 1:
            raise IdentificationError("input and output must be 1-D arrays of equal length")
        if u.size < 50:
            raise IdentificationError(f"record too short for an output-error fit: {u.size} samples (need >= 50)")
        if np.ptp(u) == 0:
            raise IdentificationError("the input is constant: nothing excites the dynamics")
        if self.nk == "auto":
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
        if self.kind == "two_second_order":
            # keep the slow pair as (K1, K2): swap if the optimiser exchanged them
            if theta[1] > theta[3]:
                theta = theta[[2, 3, 0, 1]]
        c, cols, names = self._solve_linear(theta, u, y, nk)
        y_fit = cols @ c
        r = y - y_fit
        self.nk_ = nk
        self.theta_ = theta
        self.linear_ = dict(zip(names, (float(v) for v in c)))
        self.gain_ = float(c[0])
        self.y_fit_ = y_fit
        self.residual_std_ = float(np.sqrt(np.mean(r**2)))
        self.params_ = self._params(self.gain_, theta)
        self.cov_ = self._covariance(theta, c, u, y, nk, r)
        sd = np.sqrt(np.clip(np.diag(self.cov_), 0, None))
        if self.kind != "integrator_pole":
            # a parameter stopped at its bound (0) has no meaningful local standard deviation
            at_bound = np.concatenate([[False], theta <= 1e-6 * np.maximum(1.0, np.abs(theta).max())])
            sd = np.where(at_bound, np.inf, sd)
        self.std_ = dict(zip(self.params_.keys(), (float(v) for v in sd)))
        self.success_ = bool(sol.success)
        return self

    def _params(self, K, theta):
        if self.kind == "integrator_pole":
            return {"K": float(K), "a": float(theta[0])}
        if self.kind == "second_order":
            return {"K": float(K), "K1": float(theta[0]), "K2": float(theta[1])}
        return {"K": float(K), "K1": float(theta[0]), "K2": float(theta[1]),
                "K5": float(theta[2]), "K6": float(theta[3])}

    def _covariance(self, theta, c, u, y, nk, r):
        """Covariance of [K, theta] (all linear coefficients estimated jointly)."""
        _, cols, _ = self._solve_linear(theta, u, y, nk)
        jac = [cols]
        for i in range(theta.size):
            h = 1e-6 * max(abs(theta[i]), 1e-2)
            tp = theta.copy()
            tp[i] += h
            cp, _ = structure_columns(self.kind, tp, u, self.dt_s, nk)
            tm = theta.copy()
            tm[i] -= h
            cm, _ = structure_columns(self.kind, tm, u, self.dt_s, nk)
            jac.append(((cp - cm) @ c / (2 * h))[:, None])
        J = np.hstack(jac)
        dof = max(y.size - J.shape[1], 1)
        s2 = float(r @ r) / dof
        scale = np.sqrt(np.mean(J**2, axis=0))
        scale[scale == 0] = 1.0
        Js = J / scale
        try:
            cov_full = s2 * np.linalg.pinv(Js.T @ Js) / np.outer(scale, scale)
        except np.linalg.LinAlgError:
            cov_full = np.full((J.shape[1], J.shape[1]), np.nan)
        idx = [0] + list(range(cols.shape[1], J.shape[1]))
        return cov_full[np.ix_(idx, idx)]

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
        full = float(np.sum((y - cols @ _lstsq(cols, y)) ** 2))
        groups = {"dynamics (gain)": [0], "trim offset": [1], "initial state": list(range(2, cols.shape[1]))}
        drop = {}
        for g, idx in groups.items():
            keep = [i for i in range(cols.shape[1]) if i not in idx]
            sub = cols[:, keep]
            drop[g] = max(float(np.sum((y - sub @ _lstsq(sub, y)) ** 2)) - full, 0.0)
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
