"""Gray-box fit of the nonlinear model's parameters to a free-flight tlog, by multiple shooting.

The free-flying helicopter is open-loop unstable, so a simulation of the whole
record from one initial state diverges from the data whatever the parameters.
Multiple shooting cuts the record into short segments (default 1 s), gives each
segment its own initial attitude and body rates as free parameters, and fits
the model's physical parameters (default ``I_xx``, ``I_yy``) and all segment
initial states together, by output error on the tracker's attitude:

    minimise  sum_segments sum_k  | (euler_measured[k] - euler_model[k; theta, x0_seg]) / sigma |^2

The model is the flight model itself (:func:`sitl.dynamics.integrate`, averaged
fidelity, the parameter set of the log with ``theta`` replaced), driven by the
pilot commands read from the log's RC input through the vehicle's stick
mapping. Position and velocity at a segment start are taken from a local
quadratic fit to the tracker's position (they hardly affect the attitude over
one second); the internal states (collective compliance, flybar tilt) start at
their hover trim values.

The fit is the one multiple-shooting core of :mod:`sysid.shooting`, as the
discrepancy workflow's: Levenberg-Marquardt on ``theta`` by variable projection
(:func:`sysid.shooting.vp_step`: each segment's initial state eliminated), each
accepted step followed by Levenberg-Marquardt on the segment initial states
(:func:`sysid.shooting.fit_initial_states`). The output selection (three angles
in free flight, the stand's one angle on a stand) is a weight mask. Sensitivities
are finite differences of the model, one run per free initial-state component and
per parameter (all segments at once). Confidence intervals are the Gauss-Newton
ones, ``theta_hat +- 1.96 sigma``, from ``s^2 H^-1`` (:func:`sysid.shooting.parameter_covariance`,
``H`` the information on ``theta`` with the initial states profiled out) with the
residual variance ``s^2``; they assume white tracker noise and the right model
structure (the discrepancy workflow is for when it is not).
"""

from __future__ import annotations

import math

import numpy as np

import flightlog
from flightlog.grid import FRAME_S
from flightlog.record import EULER, POSITION, STICKS
from sitl import layout as Lay
from sitl.params import kernel_vector
from sitl.sticks import sticks_arrays_to_commands
from sysid.arx import IdentificationError
from sysid.shooting import body_rates, fit_initial_states, local_fit, parameter_covariance, subset, vp_step

DT_S = FRAME_S
EULER_KEYS = ("roll", "pitch", "yaw")
#: Forward-difference step of the sensitivities (relative, and of the log-scale parameters).
FD_STEP = 1e-7
#: Levenberg-Marquardt iterations on theta at most; converged when every log-scale step is below STEP_TOL or
#: the cost falls by less than COST_TOL of itself.
MAX_ITERATIONS = 30
STEP_TOL = 1e-6
COST_TOL = 1e-8


class GrayBoxFit:
    """Multiple-shooting output-error fit (scikit-learn conventions).

    Parameters
    ----------
    names : sequence of str
        Dotted parameter-file names to fit (floats), e.g. ``("body.I_xx_kg_m2", "body.I_yy_kg_m2")``.
    params : sitl.params.Params
        The parameter set of the log (everything not fitted), and the start values.
    segment_s : float
        Length of one shooting segment, s.
    window_s : (t0, t1), optional
        Part of the log to use (vehicle time, s): free flight, after take-off.
    max_segments : int, optional
        Use at most this many segments (evenly spread over the window).
    attitude_noise_deg : float
        Tracker attitude noise used to weight the residuals (2 deg, the paper's).
    stand : {"free", "roll", "pitch", "yaw"}
        ``free``: free flight, all three angles fitted. On a stand only that
        axis's angle is fitted, and each segment has two free initial values
        (angle and rate).

    Attributes
    ----------
    values_ : dict
        Fitted parameter values.
    std_ : dict
        Their standard deviations.
    ci95_ : dict
        ``[low, high]`` 95 % confidence intervals.
    residual_rms_deg_ : float
        RMS attitude output error over all segments, deg.
    n_segments_ : int
    success_ : bool
    """

    def __init__(self, names=("body.I_xx_kg_m2", "body.I_yy_kg_m2"), params=None, segment_s: float = 1.0,
                 window_s=None, max_segments=None, attitude_noise_deg: float = 2.0, stand: str = "free"):
        self.names = names
        self.stand = stand
        self.params = params
        self.segment_s = segment_s
        self.window_s = window_s
        self.max_segments = max_segments
        self.attitude_noise_deg = attitude_noise_deg

    # -- data ----------------------------------------------------------------
    def _signals(self, log):
        """Commands, attitude and position on the 50 Hz grid, through the log layer (longest segment)."""
        from sysid.identify import LogError, read_log

        rec = read_log(log, params=self.params)
        try:
            g = flightlog.to_grid(rec, [*STICKS, *EULER, *POSITION], dt_s=DT_S, window_s=self.window_s,
                                  anchor="roll_rad").longest_segment()
        except flightlog.LogFormatError as exc:
            raise LogError(str(exc)) from None
        cmd = sticks_arrays_to_commands(*(g[n] for n in STICKS), self.params)
        commands = np.column_stack([cmd["delta_phi_m"], cmd["delta_theta_m"], cmd["delta_o_deg"], cmd["delta_psi_deg"]])
        euler = np.column_stack([g[n] for n in EULER])
        pos = np.column_stack([g[n] for n in POSITION])
        return g.t_s, commands, euler, pos

    # -- model -----------------------------------------------------------------
    def _kernel(self, theta):
        return kernel_vector(self.params.with_values(dict(zip(self.names, (float(v) for v in theta), strict=True))))

    def _simulate(self, kp, seg_states, commands, starts, L):
        from sitl.dynamics import integrate

        n_sub = int(round(DT_S / self._dt))
        out = np.empty((len(starts), L, 3))
        events = np.zeros((16, 3))
        aux = np.zeros(Lay.N_AUX)
        dist = np.zeros(6)
        landed = np.zeros(1, dtype=np.int64)
        fid = Lay.FIDELITIES.index("averaged")
        stand = Lay.STANDS.index(self.stand)
        contact = 1 if self.stand in ("free", "heave") else 0
        for j, k0 in enumerate(starts):
            x = seg_states[j].copy()
            landed[0] = 0
            for i in range(L):
                out[j, i] = x[Lay.X_EUL:Lay.X_EUL + 3]
                u = commands[k0 + i].copy()
                n_ev = integrate(x, u, kp, fid, stand, 1, dist, self._dt, n_sub, contact, landed, events, aux)
                if n_ev and np.any(events[:n_ev, 0] == Lay.EV_BLOWUP):
                    out[j, i + 1:] = np.nan
                    break
        return out

    def _states(self, z, starts):
        """Segment initial states from the free parameters ``z`` (``self._nz`` per segment)."""
        X = np.tile(self._x_trim, (len(starts), 1))
        nz = self._nz
        for j in range(len(starts)):
            zj = z[nz * j:nz * (j + 1)]
            if self.stand == "free":
                X[j, Lay.X_POS:Lay.X_POS + 3] = self._pos0[j]
                X[j, Lay.X_VEL:Lay.X_VEL + 3] = self._vel0[j]
                X[j, Lay.X_EUL:Lay.X_EUL + 3] = zj[:3]
                X[j, Lay.X_OMG:Lay.X_OMG + 3] = zj[3:6]
            else:
                i = self._axis
                X[j, Lay.X_EUL + i] = zj[0]
                X[j, Lay.X_OMG + i] = zj[1]
        return X

    # -- fit -------------------------------------------------------------------
    def fit(self, log):
        """Fit ``names`` (and the segment initial states) to ``log`` (path, file or read dict)."""
        from sitl.trim import trim_hover

        if self.params is None:
            raise IdentificationError("GrayBoxFit needs the log's parameter set (params=)")
        for n in self.names:
            if not isinstance(self.params[n], float):
                raise IdentificationError(f"{n} is not a real-valued parameter")
        t, commands, euler, pos = self._signals(log)
        L = int(round(self.segment_s / DT_S))
        n_seg = (t.size - 12) // L
        if n_seg < 2:
            raise IdentificationError(f"free-flight record too short for multiple shooting: {t.size * DT_S:.1f} s "
                                      f"(need >= {2 * self.segment_s + 0.3:.1f} s)")
        starts = 6 + L * np.arange(n_seg)
        if self.max_segments:
            starts = subset(starts, int(self.max_segments))
        if self.stand not in ("free", "roll", "pitch", "yaw"):
            raise IdentificationError(f"gray-box stand must be free|roll|pitch|yaw, got {self.stand!r}")
        self._dt = float(self.params["sim.dt_averaged_s"])
        self._x_trim = trim_hover(self.params, stand=self.stand).state.copy()
        self._axis = {"roll": 0, "pitch": 1, "yaw": 2}.get(self.stand)
        self._nz = 6 if self.stand == "free" else 2
        # local quadratic fits (+-6 samples) give position, velocity, attitude and rates at each start
        self._pos0, self._vel0 = local_fit(pos, starts)
        e, ed = local_fit(euler, starts)
        if self.stand == "free":
            z0 = np.concatenate([e, body_rates(e, ed)], axis=1).ravel()  # eq. (1)
        else:
            z0 = np.stack([e[:, self._axis], ed[:, self._axis]], axis=1).ravel()
        theta0 = np.array([float(self.params[n]) for n in self.names])
        sigma = math.radians(self.attitude_noise_deg)
        meas = np.stack([euler[k:k + L] for k in starts])  # (segments, L, 3)
        nth = theta0.size
        nseg = len(starts)
        outs = [0, 1, 2] if self.stand == "free" else [self._axis]
        nz = self._nz
        w = np.zeros(3)
        w[outs] = 1.0 / sigma  # the fitted angles; the others weigh nothing
        runs = [0]

        def simulate(v, Z):
            """Attitude (segments, L, 3) from the log-scale parameters v and the free initial states Z."""
            runs[0] += 1
            kp = self._kernel(theta0 * np.exp(v))  # positive, relative scale
            Y = self._simulate(kp, self._states(Z.ravel(), starts), commands, starts, L)
            return Y, np.all(np.isfinite(Y[..., outs]), axis=(1, 2))

        def residual(Y):
            d = meas - Y
            d[..., 2] = np.angle(np.exp(1j * d[..., 2]))  # yaw: wrap the difference
            return d

        def cost(Y):
            return float(np.sum(np.nan_to_num(residual(Y) * w, nan=1e3) ** 2))

        def sensitivities(v, Z, Y):
            """Sx (segments, L, 3, nz) and St (segments, L, 3, nth) by forward differences."""
            Sx = np.zeros(Y.shape + (nz,))
            St = np.zeros(Y.shape + (nth,))
            for i in range(nz):
                h = FD_STEP * np.maximum(1.0, np.abs(Z[:, i]))
                Zi = Z.copy()
                Zi[:, i] += h
                Sx[..., i] = np.nan_to_num((simulate(v, Zi)[0] - Y) / h[:, None, None])
            for i in range(nth):
                vi = v.copy()
                vi[i] += FD_STEP
                St[..., i] = np.nan_to_num((simulate(vi, Z)[0] - Y) / FD_STEP)
            return Sx, St

        v = np.zeros(nth)
        Z = z0.reshape(nseg, nz)
        Y, _ = simulate(v, Z)
        c = cost(Y)
        lam = 1e-3
        converged = False
        for _ in range(MAX_ITERATIONS):
            Sx, St = sensitivities(v, Z, Y)
            r = np.nan_to_num(residual(Y))
            step = None
            for _try in range(6):
                dv, dZ, _, _ = vp_step(Sx, r, St, w, lam)
                vn = v + dv
                Zn, Yn, _ = fit_initial_states(lambda X, vn=vn: simulate(vn, X), residual, w, Z + dZ, Sx, 2)
                cn = cost(Yn)
                if cn < c:
                    step = (vn, Zn, Yn, cn)
                    lam = max(lam / 10, 1e-9)
                    break
                lam *= 10
            if step is None:
                converged = True  # no step lowers the cost: at the minimum within the model's resolution
                break
            gain = c - step[3]
            v, Z, Y, c = step
            if np.all(np.abs(dv) < STEP_TOL) or gain <= COST_TOL * c:
                converged = True
                break
        # the information on theta (initial states profiled out) and the covariance at the optimum
        Sx, St = sensitivities(v, Z, Y)
        r = np.nan_to_num(residual(Y))
        _, _, H, gj = vp_step(Sx, r, St, w, 0.0)
        n_obs = nseg * L * len(outs)
        dof = max(n_obs - (nth + nz * nseg), 1)
        s2 = c / dof
        cov_v = parameter_covariance(H, gj, s2)["covariance"]
        theta = theta0 * np.exp(v)
        # The fit is in v = log(theta / theta0): theta keeps its sign (a positive inertia stays positive).
        # The intervals are taken in v and mapped back, so they never cross zero; std is the delta-method
        # one, d theta / d v = theta.
        sd_v = np.sqrt(np.clip(np.diag(cov_v), 0, None))
        cov = cov_v * np.outer(theta, theta)
        sd = np.abs(theta) * sd_v
        self.values_ = dict(zip(self.names, (float(v) for v in theta), strict=True))
        self.std_ = dict(zip(self.names, (float(v) for v in sd), strict=True))
        self.ci95_ = {n: sorted([float(v * math.exp(-1.96 * s)), float(v * math.exp(1.96 * s))])
                      for n, v, s in zip(self.names, theta, sd_v, strict=True)}
        self.cov_ = cov
        self.residual_rms_deg_ = float(math.degrees(sigma * math.sqrt(c / n_obs)))
        self.n_segments_ = nseg
        self.nfev_ = int(runs[0])
        self.warnings_ = self._excitation_warnings(H, sd_v, nseg, L, converged)
        self.success_ = bool(converged)
        return self

    # weak excitation: fewer segments than this, a relative std above this, or an ill-conditioned
    # information matrix of the fitted parameters (after eliminating the segment initial states)
    MIN_SEGMENTS = 20
    MAX_REL_STD = 0.25
    MAX_CONDITION = 1e8

    def _excitation_warnings(self, H, sd_v, nseg, L, converged) -> list[str]:
        out = []
        dur = nseg * L * DT_S
        if nseg < self.MIN_SEGMENTS:
            out.append(f"short record: {nseg} segments ({dur:.1f} s of data; >= {self.MIN_SEGMENTS} advised): "
                       "the intervals assume a well-excited, locally linear fit and may not cover the truth")
        # H: the information on theta with the initial states profiled out (the Schur complement)
        try:
            ev = np.linalg.eigvalsh(0.5 * (H + H.T))
            cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
        except np.linalg.LinAlgError:
            ev, cond = np.array([0.0]), float("inf")
        if ev[0] <= 1e-12 * max(1.0, abs(ev[-1])) or cond > self.MAX_CONDITION:
            out.append("ill-conditioned information matrix (condition number "
                       f"{cond:.3g}): the data do not determine the parameters separately")
        for n, s in zip(self.names, sd_v, strict=True):
            if not np.isfinite(s) or s > self.MAX_REL_STD:
                out.append(f"weak excitation of {n}: relative std {s * 100:.0f} % (log scale)")
        if not converged:
            out.append(f"the optimiser stopped before converging ({MAX_ITERATIONS} iterations)")
        return out

    def describe(self) -> str:
        lines = [f"gray-box multiple-shooting fit: {self.n_segments_} segments of {self.segment_s:g} s, "
                 f"attitude RMS error {self.residual_rms_deg_:.2f} deg"]
        for n in self.names:
            lo, hi = self.ci95_[n]
            lines.append(f"  {n} = {self.values_[n]:.5g} +- {self.std_[n]:.2g}  (95 % CI {lo:.5g} .. {hi:.5g})")
        for w in getattr(self, "warnings_", []):
            lines.append(f"  WARNING: {w}")
        return "\n".join(lines)
