"""The heave structure beyond one output: the joint height and acceleration fit, the nested-mode test.

:class:`HeaveJointOE` fits the heave structure to the height and the vertical acceleration
at once (one set of K1, K2, K5, K6, K3K4), each channel weighted by its own noise level;
:func:`nested_mode_test` asks whether a record resolves the collective compliance pair at all
(a likelihood-ratio test of ``two_second_order`` against the nested ``second_order``).
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from sitl.sensors import FRAME_S
from sysid.arx import IdentificationError
from sysid.covariance import oe_covariance, standard_errors
from sysid.structure_model import lstsq, structure_columns
from sysid.structured_oe import GRID_SAMPLES, StructuredOE, check_record, projected_residual, slow_pair_first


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
        return projected_residual(lambda: self._design(theta, u)[0], ys)

    def fit(self, u, h, a):
        u, h, a = (np.asarray(v, float) for v in (u, h, a))
        check_record(u, (h, a), what="input, height and acceleration")
        ys = self._stacked(h, a)
        if self.theta0 is not None:
            # the acceleration-only optimum: in the right valley (the acceleration fixes the fast pair)
            starts = [np.maximum(np.asarray(self.theta0, float), 1e-6)]
        else:
            grid = StructuredOE(kind=self.KIND_A, dt_s=self.dt_s).start_grid(u.size * self.dt_s)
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
        theta = slow_pair_first(np.asarray(best.x, float))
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
        self.cov_ = oe_covariance(lambda th: self._design(th, u)[0], theta, c, r, segments=(n,))
        sd = standard_errors(self.cov_, theta, bounded=True)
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
