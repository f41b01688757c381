"""The structured output-error fit (:class:`StructuredOE`): one structure, one measured output.

Variable projection: the gain, the trim offset and the initial state are eliminated by
linear least squares for every trial of the nonlinear pole parameters, which are searched
from a coarse start grid (and ``theta0``) by bounded least squares; the input delay by
trial of :data:`DELAYS`. The structures and their simulation are :mod:`sysid.structure_model`,
the covariances :mod:`sysid.covariance`; the overview is :mod:`sysid.structure`.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from sitl.sensors import FRAME_S
from sysid.arx import IdentificationError
from sysid.covariance import oe_covariance, standard_errors
from sysid.structure_model import lstsq, structure_columns, structure_tf

#: Samples on which the acceleration structure's start grid is ranked and its delay chosen.
GRID_SAMPLES = 1000
#: Input delays (samples) tried by ``nk="auto"``. (Allowing -1 as well made the choice between
#: 0 and -1 fragile on noisy roll and heave records: one sample trades against the pole.)
DELAYS = (0, 1, 2, 3)


def check_record(u, outputs, what: str = "input and output"):
    """The checks every output-error fit makes on its record; ``outputs`` are arrays like ``u``."""
    if any(y.shape != u.shape for y in outputs) or u.ndim != 1:
        raise IdentificationError(f"{what} must be 1-D arrays of equal length")
    if u.size < 50:
        raise IdentificationError(f"record too short for an output-error fit: {u.size} samples (need >= 50)")
    if np.ptp(u) == 0:
        raise IdentificationError("the input is constant: nothing excites the dynamics")


def projected_residual(design, y: np.ndarray) -> np.ndarray:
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


def slow_pair_first(theta: np.ndarray) -> np.ndarray:
    """Heave ``[K1, K2, K5, K6]`` with the slow pair first (the optimiser may exchange them)."""
    return theta[[2, 3, 0, 1]] if theta[1] > theta[3] else theta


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
        return projected_residual(lambda: structure_columns(self.kind, theta, u, self.dt_s, nk)[0], y)

    def start_grid(self, duration_s: float):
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
        grid = self.start_grid(u.size * self.dt_s)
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
        check_record(u, (y,))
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
            theta = slow_pair_first(theta)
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
        self.cov_ = oe_covariance(lambda th: structure_columns(self.kind, th, u, self.dt_s, nk)[0], theta, c, r)
        sd = standard_errors(self.cov_, theta, bounded=self.kind != "integrator_pole")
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
        grid = self.start_grid(m * self.dt_s)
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
    check_record(u, (y,))
    return StructuredOE(kind="two_second_order_accel", dt_s=dt_s)._accel_delay_search(u, y)[0]
