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

The Jacobian is sparse (a segment's residuals depend on its own initial state
and on ``theta``), which :func:`scipy.optimize.least_squares` exploits, so a
Jacobian costs ``6 + len(theta)`` model runs. Confidence intervals are the
Gauss-Newton ones, ``theta_hat +- 1.96 sigma``, from ``s^2 (J^T J)^-1`` with the
residual variance ``s^2``; they assume white tracker noise and the right model
structure (the discrepancy workflow is for when it is not).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize, sparse

from flightlog.grid import FRAME_S
from sysid.arx import IdentificationError
from sysid.shooting import body_rates, local_fit
from sysid.structure import gauss_newton_covariance

DT_S = FRAME_S
EULER_KEYS = ("roll", "pitch", "yaw")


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
        import flightlog
        from flightlog.record import EULER, POSITION, STICKS
        from sitl.sticks import sticks_arrays_to_commands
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
        from sitl.params import kernel_vector

        return kernel_vector(self.params.with_values(dict(zip(self.names, (float(v) for v in theta)))))

    def _simulate(self, kp, seg_states, commands, starts, L):
        from sitl import layout as Lay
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
        from sitl import layout as Lay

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
        from sitl import layout as Lay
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
        if self.max_segments and n_seg > self.max_segments:
            starts = starts[np.linspace(0, n_seg - 1, int(self.max_segments)).round().astype(int)]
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
        no = len(outs)
        nz = self._nz
        meas = meas[..., outs]

        def resid(v):
            theta = theta0 * np.exp(v[:nth])  # positive, relative scale
            kp = self._kernel(theta)
            pred = self._simulate(kp, self._states(v[nth:], starts), commands, starts, L)[..., outs]
            d = meas - pred
            if 2 in outs:  # yaw: wrap the difference
                k = outs.index(2)
                d[..., k] = np.angle(np.exp(1j * d[..., k]))
            return np.nan_to_num(d / sigma, nan=1e3).ravel()

        rows = nseg * L * no
        S = sparse.lil_matrix((rows, nth + nz * nseg), dtype=int)
        S[:, :nth] = 1
        for j in range(nseg):
            S[j * L * no:(j + 1) * L * no, nth + nz * j:nth + nz * (j + 1)] = 1
        v0 = np.concatenate([np.zeros(nth), z0])
        sol = optimize.least_squares(resid, v0, jac_sparsity=S, method="trf", x_scale="jac", xtol=1e-8,
                                     ftol=1e-8, max_nfev=60)
        J = sol.jac.toarray() if sparse.issparse(sol.jac) else np.asarray(sol.jac)
        r = sol.fun
        dof = max(r.size - J.shape[1], 1)
        s2 = float(r @ r) / dof
        info = J.T @ J
        cov_v = gauss_newton_covariance(J, s2)[:nth, :nth]  # from the SVD of J, not the normal matrix
        theta = theta0 * np.exp(sol.x[:nth])
        # The fit is in v = log(theta / theta0): theta keeps its sign (a positive inertia stays positive).
        # The intervals are taken in v and mapped back, so they never cross zero; std is the delta-method
        # one, d theta / d v = theta.
        sd_v = np.sqrt(np.clip(np.diag(cov_v), 0, None))
        cov = cov_v * np.outer(theta, theta)
        sd = np.abs(theta) * sd_v
        self.values_ = dict(zip(self.names, (float(v) for v in theta)))
        self.std_ = dict(zip(self.names, (float(v) for v in sd)))
        self.ci95_ = {n: sorted([float(v * math.exp(-1.96 * s)), float(v * math.exp(1.96 * s))])
                      for n, v, s in zip(self.names, theta, sd_v)}
        self.cov_ = cov
        self.residual_rms_deg_ = float(math.degrees(sigma * math.sqrt(np.mean(r**2))))
        self.n_segments_ = nseg
        self.nfev_ = int(sol.nfev)
        self.warnings_ = self._excitation_warnings(info, nth, sd_v, nseg, L, sol)
        self.success_ = bool(sol.success)
        return self

    # weak excitation: fewer segments than this, a relative std above this, or an ill-conditioned
    # information matrix of the fitted parameters (after eliminating the segment initial states)
    MIN_SEGMENTS = 20
    MAX_REL_STD = 0.25
    MAX_CONDITION = 1e8

    def _excitation_warnings(self, info, nth, sd_v, nseg, L, sol) -> list[str]:
        out = []
        dur = nseg * L * DT_S
        if nseg < self.MIN_SEGMENTS:
            out.append(f"short record: {nseg} segments ({dur:.1f} s of data; >= {self.MIN_SEGMENTS} advised): "
                       "the intervals assume a well-excited, locally linear fit and may not cover the truth")
        # Schur complement: the information on theta with the initial states profiled out
        A, B, D = info[:nth, :nth], info[:nth, nth:], info[nth:, nth:]
        try:
            schur = A - B @ np.linalg.pinv(D) @ B.T
            ev = np.linalg.eigvalsh(0.5 * (schur + schur.T))
            cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
        except np.linalg.LinAlgError:
            ev, cond = np.array([0.0]), float("inf")
        if ev[0] <= 1e-12 * max(1.0, abs(ev[-1])) or cond > self.MAX_CONDITION:
            out.append("ill-conditioned information matrix (condition number "
                       f"{cond:.3g}): the data do not determine the parameters separately")
        for n, s in zip(self.names, sd_v):
            if not np.isfinite(s) or s > self.MAX_REL_STD:
                out.append(f"weak excitation of {n}: relative std {s * 100:.0f} % (log scale)")
        if not sol.success:
            out.append(f"the optimiser stopped before converging ({sol.message})")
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
