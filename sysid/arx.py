"""Direct least-squares ARX identification (paper section 4, first step).

The model, in the shift operator ``q`` (``q^-1 y[k] = y[k-1]``), is

    y[k] + a_1 y[k-1] + ... + a_na y[k-na]
        = b_0 u[k-nk] + b_1 u[k-nk-1] + ... + b_{nb-1} u[k-nk-nb+1] + c + e[k]

with ``na`` poles, ``nb`` numerator coefficients, an input delay of ``nk``
samples (``nk = 0`` is a direct feed-through, the form the paper prints,
``H(z) = 0.559 z^2 / (z^2 - 1.81 z + 0.816)``) and an optional constant ``c``
that absorbs an input trim offset. The coefficients are the ordinary
least-squares solution of the stacked equation-error regression; the paper
calls this "direct least squares".

After the fit, :meth:`ARX.simulate` runs the identified *discrete* model on
an input record (a pure simulation, no measured output fed back) and, as the
paper does for Fig. 12, estimates the model's initial state by least squares
on the first ``n_init`` (default 50) samples of the measured output.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> u = rng.standard_normal(500)
>>> y = np.zeros(500)
>>> for k in range(2, 500):
...     y[k] = 1.5 * y[k - 1] - 0.7 * y[k - 2] + 0.5 * u[k - 1]
>>> m = ARX(na=2, nb=1, nk=1, fit_offset=False).fit(u, y)
>>> np.round(m.a_, 6).tolist(), np.round(m.b_, 6).tolist()
([-1.5, 0.7], [0.5])
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from sitl.sensors import FRAME_S
from sysid.errors import IdentificationError


def _as_1d(x, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise IdentificationError(f"{name} must be a 1-D array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise IdentificationError(f"{name} contains non-finite samples")
    return x


class ARX:
    """Least-squares ARX estimator (scikit-learn conventions).

    Parameters
    ----------
    na : int
        Number of poles (order of ``A(q)``), >= 1.
    nb : int
        Number of numerator coefficients ``b_0 .. b_{nb-1}``, >= 1.
    nk : int
        Input delay in samples, >= 0.
    fit_offset : bool
        Estimate the constant ``c`` (equation-error offset; equals
        ``B(1) * u_0`` for an input trim offset ``u_0``).
    dt_s : float
        Sample period of the data, s. Only stored with the result.

    Attributes
    ----------
    a_ : ndarray, shape (na,)
        ``a_1 .. a_na``.
    b_ : ndarray, shape (nb,)
        ``b_0 .. b_{nb-1}``.
    offset_ : float
        ``c`` (0 when ``fit_offset`` is False).
    num_, den_ : ndarray
        ``H(z)`` in descending powers of ``z``, padded to the same length
        ``n + 1`` with ``n = max(na, nk + nb - 1)``.
    covariance_ : ndarray
        Covariance of ``[a_, b_, offset_]`` from the least-squares residual
        (valid for white equation error only).
    residual_std_ : float
        Standard deviation of the equation error.
    """

    def __init__(self, na: int = 2, nb: int = 2, nk: int = 1, fit_offset: bool = True, dt_s: float = FRAME_S):
        self.na = na
        self.nb = nb
        self.nk = nk
        self.fit_offset = fit_offset
        self.dt_s = dt_s

    # -- fitting -------------------------------------------------------
    def _check_orders(self):
        if int(self.na) != self.na or self.na < 1:
            raise IdentificationError(f"na must be an integer >= 1, got {self.na}")
        if int(self.nb) != self.nb or self.nb < 1:
            raise IdentificationError(f"nb must be an integer >= 1, got {self.nb}")
        if int(self.nk) != self.nk or self.nk < 0:
            raise IdentificationError(f"nk must be an integer >= 0, got {self.nk}")

    def regressors(self, u, y):
        """Regression matrix ``Phi`` and target ``Y`` of the equation error.

        Rows run over ``k = p .. N-1`` with ``p = max(na, nk + nb - 1)``.
        """
        na, nb, nk = int(self.na), int(self.nb), int(self.nk)
        n = len(y)
        p = max(na, nk + nb - 1)
        rows = np.arange(p, n)
        cols = [-y[rows - i] for i in range(1, na + 1)]
        cols += [u[rows - nk - j] for j in range(nb)]
        if self.fit_offset:
            cols.append(np.ones(rows.size))
        return np.column_stack(cols), y[rows]

    def fit(self, u, y):
        """Estimate the coefficients from input ``u`` and output ``y`` (same length)."""
        self._check_orders()
        u = _as_1d(u, "input")
        y = _as_1d(y, "output")
        if u.size != y.size:
            raise IdentificationError(f"input and output lengths differ ({u.size} vs {y.size})")
        nparam = self.na + self.nb + int(self.fit_offset)
        p = max(self.na, self.nk + self.nb - 1)
        if y.size - p < 3 * nparam:
            raise IdentificationError(
                f"record too short: {y.size} samples for an ARX({self.na},{self.nb}) fit "
                f"(need at least {p + 3 * nparam})"
            )
        if np.ptp(u) == 0.0:
            raise IdentificationError("the input is constant: nothing excites the dynamics")
        phi, target = self.regressors(u, y)
        # Column scaling keeps the solve well conditioned when u and y differ
        # by orders of magnitude (metres of swashplate against radians).
        scale = np.sqrt(np.mean(phi**2, axis=0))
        scale[scale == 0] = 1.0
        theta_s, *_ = np.linalg.lstsq(phi / scale, target, rcond=None)
        theta = theta_s / scale
        resid = target - phi @ theta
        dof = max(target.size - theta.size, 1)
        s2 = float(resid @ resid) / dof
        g = (phi / scale).T @ (phi / scale)
        try:
            cov_s = s2 * np.linalg.inv(g)
        except np.linalg.LinAlgError:
            cov_s = np.full_like(g, np.nan)
        self.covariance_ = cov_s / np.outer(scale, scale)
        self.a_ = theta[: self.na].copy()
        self.b_ = theta[self.na : self.na + self.nb].copy()
        self.offset_ = float(theta[-1]) if self.fit_offset else 0.0
        self.residual_std_ = float(np.sqrt(s2))
        self.num_, self.den_ = arx_to_tf(self.a_, self.b_, self.nk)
        return self

    # -- use -----------------------------------------------------------
    def predict(self, u, y):
        """One-step-ahead prediction (uses the measured past outputs)."""
        u = _as_1d(u, "input")
        y = _as_1d(y, "output")
        phi, _ = self.regressors(u, y)
        theta = np.concatenate([self.a_, self.b_, [self.offset_] if self.fit_offset else []])
        p = y.size - phi.shape[0]
        out = np.full(y.size, np.nan)
        out[p:] = phi @ theta
        return out

    def simulate(self, u, y_measured=None, n_init: int = 50, x0=None):
        """Simulate the identified discrete model on ``u``.

        Parameters
        ----------
        u : array_like, shape (N,)
        y_measured : array_like, shape (N,), optional
            If given (and ``x0`` is not), the initial state is the
            least-squares fit of the model's free response to the first
            ``n_init`` samples of it (the paper's initial condition).
        n_init : int
            Samples used for the initial-state estimate (paper: 50).
        x0 : array_like, optional
            Initial filter state (``scipy.signal.lfilter`` ``zi`` layout).

        Returns
        -------
        ndarray, shape (N,)
            Simulated output. The initial state used is stored in
            ``self.x0_``.
        """
        u = _as_1d(u, "input")
        return simulate_discrete(self.num_, self.den_, u, offset=self.offset_, y_measured=y_measured,
                                 n_init=n_init, x0=x0, store=self)

    def describe(self) -> str:
        """The identified difference equation, one term per line."""
        lines = [f"ARX(na={self.na}, nb={self.nb}, nk={self.nk}) at dt = {self.dt_s:g} s"]
        for i, a in enumerate(self.a_, 1):
            lines.append(f"  a_{i} (y[k-{i}]) = {a:+.6g}")
        for j, b in enumerate(self.b_):
            lines.append(f"  b_{j} (u[k-{self.nk + j}]) = {b:+.6g}")
        if self.fit_offset:
            lines.append(f"  c (offset)  = {self.offset_:+.6g}")
        return "\n".join(lines)


def arx_to_tf(a, b, nk: int):
    """Discrete ``H(z)`` (descending powers, equal lengths) of ARX coefficients."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    na, nb = a.size, b.size
    n = max(na, nk + nb - 1)
    den = np.zeros(n + 1)
    den[0] = 1.0
    den[1 : na + 1] = a
    num = np.zeros(n + 1)
    num[nk : nk + nb] = b
    return num, den


def free_response_basis(num, den, n: int) -> np.ndarray:
    """Columns spanning the free responses of ``num/den`` over ``n`` samples.

    Column ``j`` is the output for zero input started from the ``j``-th unit
    vector of ``lfilter``'s state (transposed direct form II).
    """
    num = np.asarray(num, float)
    den = np.asarray(den, float)
    order = max(num.size, den.size) - 1
    zeros = np.zeros(n)
    cols = []
    for j in range(order):
        zi = np.zeros(order)
        zi[j] = 1.0
        cols.append(signal.lfilter(num, den, zeros, zi=zi)[0])
    return np.column_stack(cols) if cols else np.zeros((n, 0))


def simulate_discrete(num, den, u, offset: float = 0.0, y_measured=None, n_init: int = 50, x0=None, store=None):
    """Simulate ``A(q) y = B(q) u + offset`` with an optional least-squares initial state.

    See :meth:`ARX.simulate`. ``store``, if given, receives ``x0_``.
    """
    u = np.asarray(u, float)
    num = np.asarray(num, float)
    den = np.asarray(den, float)
    n = u.size
    forced = signal.lfilter(num, den, u)
    if offset:
        forced = forced + signal.lfilter([offset], den, np.ones(n))
    order = max(num.size, den.size) - 1
    if x0 is None and y_measured is not None and order > 0:
        y_measured = np.asarray(y_measured, float)
        m = int(min(max(n_init, order + 1), n))
        basis = free_response_basis(num, den, m)
        x0, *_ = np.linalg.lstsq(basis, y_measured[:m] - forced[:m], rcond=None)
    if x0 is None:
        x0 = np.zeros(order)
    x0 = np.asarray(x0, float)
    y = forced + (free_response_basis(num, den, n) @ x0 if order else 0.0)
    if store is not None:
        store.x0_ = x0
    return y


def rms(a, b) -> float:
    """Root-mean-square difference (paper's "RMS error", section 4.1)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    return float(np.sqrt(np.mean(d**2)))


def fit_percent(y_measured, y_model) -> float:
    """``100 (1 - ||y - y_model|| / ||y - mean(y)||)`` (NRMSE fit)."""
    y = np.asarray(y_measured, float)
    den = np.linalg.norm(y - y.mean())
    if den == 0:
        return float("nan")
    return float(100.0 * (1.0 - np.linalg.norm(y - np.asarray(y_model, float)) / den))
