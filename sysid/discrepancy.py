"""The discrepancy workflow: where model and data disagree, which effect is missing.

Pipeline (``docs/discrepancy.md`` has the design and the measured figures):

1. **Replay** (:class:`Replay`): the model is driven by the logged pilot commands
   over short re-initialised horizons (multiple shooting, 1 s by default). Each
   horizon's rigid-body initial state is fitted to the noisy tracker readings by
   Gauss-Newton, with the output sensitivities of the kernel's per-frame
   linearisation. The residual is measured minus replayed output (NED position,
   Euler angles) per channel.
2. **Localise** (:func:`localise`): per channel RMS, excess over the tracker noise
   floor, fit %, Ljung-Box whiteness, correlation with the inputs; per time window
   and per frequency band; and the correlation of the residual with a library of
   state and input terms acting as extra accelerations (:func:`library_sensitivities`).
3. **Name** (:func:`evaluate_candidate`): every effect switched off in the
   parameters is a candidate. Its physical parameters are fitted on the training
   horizons (variable projection: the horizon initial states are eliminated), the
   fitted model is replayed on held-out horizons, and it is scored by the held-out
   log-likelihood gain minus a BIC penalty. A candidate is named only when its
   held-out improvement is significant (paired t-test over horizons), its score is
   positive and it explains at least half of the excess error of the channel it
   acts on.
4. **Add** / 5. **Show** / 6. **Repeat** (:func:`run`): the named effect is switched
   on with its fitted values and the search repeats, up to ``max_effects``; a
   residual still flagged afterwards is reported as unexplained, with a sparse
   regression (:func:`sparse_regression`, STLSQ with t-statistic thresholding) of
   the residual acceleration over the library, as equations.

Estimators follow scikit-learn conventions where they are objects (fitted attributes
end in ``_``). Batch work (candidates) goes through ``executor.map`` so any
``concurrent.futures``-style executor (threads, processes, Dask, Ray) can take it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import stats

from sitl import layout as L
from sitl.errors import HeliSitlError
from sitl.params import SPECS, Params, kernel_vector
from sysid.discrepancy_data import FRAME_S, DiscrepancyError, FlightData
from sysid.discrepancy_replay import N_RIGID, linearize_horizon, propagate_sensitivity, simulate_many
from sysid.shooting import body_rates, local_fit

#: Output channels in the order of the replay outputs (x, y, z, roll, pitch, yaw).
OUTPUT_CHANNELS = ("x", "y", "heave", "roll", "pitch", "yaw")
#: Channels in report order.
CHANNELS = ("roll", "pitch", "yaw", "heave", "x", "y")
_CH_INDEX = {c: i for i, c in enumerate(OUTPUT_CHANNELS)}
#: Extra-acceleration channels of the sparse regression (body frame), with units.
FORCING = (
    ("roll", "p_dot", "rad/s^2"), ("pitch", "q_dot", "rad/s^2"), ("yaw", "r_dot", "rad/s^2"),
    ("x", "a_xB", "m/s^2"), ("y", "a_yB", "m/s^2"), ("heave", "a_zB", "m/s^2"),
)


@dataclass(frozen=True)
class Options:
    """Settings of the workflow (defaults are the documented ones)."""

    horizon_s: float = 1.0
    long_horizon_s: float = 2.0      # second pass when nothing is significant on horizon_s (0: off)
    pre_roll_frames: int = 25
    gn_iterations: int = 4
    min_height_m: float = 0.08
    max_tilt_rad: float = 1.05       # horizons with |roll| or |pitch| readings beyond 60 deg are left out
    block_horizons: int = 3          # train/test split: alternating blocks of this many horizons
    candidate_iterations: int = 5
    t_threshold: float = 4.0         # held-out paired t-statistic to call an improvement significant
    min_explained: float = 0.5       # fraction of the main channel's excess error a named effect must explain
    null_sigma: float = 3.0          # not named when every fitted parameter is within this many std of zero
    worse_z: float = 3.0             # not named when a channel's held-out z is below -worse_z ...
    worse_excess_ratio: float = 0.25  # ... and its excess RMS rises by more than this x its noise floor
    variant_gate_z: float = 2.0      # one-axis servo delays tried when the all-axes one improves a channel this much
    bic_penalty: float = 1.0         # times p ln(N) / 2
    flag_excess_ratio: float = 0.25  # channel flagged when excess RMS > this x noise RMS ...
    flag_p_value: float = 1e-3       # ... and its residual fails the whiteness test at this level
    delay_frames: int = 3            # "delayed sticks" of the library
    stlsq_t: float = 6.0             # keep library terms with |t| above this
    max_library_horizons: int = 200
    max_fit_horizons: int = 60       # training horizons used by a candidate fit (evenly spaced subset)
    max_eval_horizons: int = 80      # held-out horizons used to score a candidate
    # attitude-only flights (no position in the log): docs/discrepancy.md, "Attitude-only logs"
    airborne_collective_fraction: float = 0.7  # airborne: armed, collective stick >= this x the model's hover stick ...
    liftoff_s: float = 1.0                     # ... for at least this long before the horizon's pre-roll
    pseudo_height_m: float = 5.0               # skid height of the position pseudo-reading (out of ground effect)
    pseudo_position_sigma_m: float = 10.0      # its weight: a weak prior on the unmeasured translation
    # mis-specified base model: docs/discrepancy.md, "A base model far from the data"
    misspec_threshold: float = 1.0             # attitude excess / noise floor that no library effect brings below this
    misspec_min_reduction: float = 0.5         # ... unless one at least halves that channel's gap (two missing effects)


# --------------------------------------------------------------------------
# Preparation and replay
# --------------------------------------------------------------------------

@dataclass
class Prepared:
    """The flight cut into horizons, on the model's input and output conventions."""

    data: FlightData
    params: Params
    U: np.ndarray          # (N, 4) pilot commands
    Ymeas: np.ndarray      # (N, 6) measured outputs, z shifted so that the ground is at z = 0
    K0: np.ndarray         # (h,) first frame of each horizon
    n: int                 # frames per horizon
    train: np.ndarray      # (h,) bool
    sigma: np.ndarray      # (6,) nominal tracker noise per output (from [sensors])
    dt: float
    n_sub: int
    z_shift_m: float
    options: Options
    active: np.ndarray | None = None   # (6,) bool, OUTPUT_CHANNELS order: channels the log measures
    attitude_only: bool = False
    output_offset: np.ndarray | None = None   # (6,) what the model's tracker adds to the outputs (sensor_bias)


def measurement_offset(params: Params) -> np.ndarray | None:
    """The constant the tracker of ``params`` adds to the replayed outputs (x, y, z m; roll, pitch, yaw rad):
    the effect sensor_bias (position offset and attitude bias, as sitl.sensors adds them), else None."""
    if not params.effect_enabled("sensor_bias"):
        return None
    b = "effects.sensor_bias."
    return np.array([params[b + "offset_north_m"], params[b + "offset_east_m"], params[b + "offset_down_m"],
                     math.radians(params[b + "roll_bias_deg"]), math.radians(params[b + "pitch_bias_deg"]),
                     math.radians(params[b + "yaw_bias_deg"])])


def with_model(prep: Prepared, params: Params) -> Prepared:
    """``prep`` on the input and output conventions of ``params``: the commands through its stick mapping, the
    readings compared with its tracker (sensor_bias)."""
    return replace(prep, U=prep.data.commands(params), output_offset=measurement_offset(params))


def prepare(data: FlightData, params: Params, options: Options | None = None) -> Prepared:
    """Cut ``data`` into horizons where the helicopter is airborne and the rotor runs."""
    opt = options or Options()
    if not isinstance(data, FlightData):
        raise DiscrepancyError("data must be a FlightData")
    U = data.commands(params)
    Y = data.measured().copy()
    cg_h = params["ground.cg_height_landed_m"]
    n = int(round(opt.horizon_s / FRAME_S))
    if n < 10:
        raise DiscrepancyError("horizon_s must be at least 0.2 s")
    attitude_only = not data.has_position
    if attitude_only:
        # No position: a constant pseudo-reading with a weak weight (a prior on the translation the attitude
        # hardly sees), out of ground effect; airborne = armed with the collective near hover for a while.
        Y[:, 0:2] = 0.0
        Y[:, 2] = -(cg_h + opt.pseudo_height_m)
        z_shift = 0.0
        airborne = data.armed & (data.sticks[:, 2] >= opt.airborne_collective_fraction * hover_collective_stick(params))
        run = np.zeros(data.n, int)
        for k in range(data.n):
            run[k] = run[k - 1] + 1 if airborne[k] and k else int(airborne[k])
        lift = int(round(opt.liftoff_s / FRAME_S))
        ok_frame = airborne & (run > lift)
        gate = "armed, collective stick at least {:g} x hover for {:g} s".format(opt.airborne_collective_fraction,
                                                                                  opt.liftoff_s)
    else:
        # Ground: the resting height at the start if the log starts on the skids, else the lowest point.
        rest = (~data.armed) | (data.sticks[:, 2] < 0.2)
        first = np.arange(min(data.n, 20))
        zr = Y[first, 2][rest[first]] if rest[first].any() else None
        ground_z = float(np.median(zr)) if zr is not None and zr.size >= 5 else float(np.max(_smooth(Y[:, 2], 13)))
        z_shift = -cg_h - ground_z
        Y[:, 2] += z_shift
        height = -Y[:, 2] - cg_h
        ok_frame = data.armed & (_smooth(height, 13) > opt.min_height_m)
        gate = "armed and above the ground"
    K0 = []
    for k0 in range(max(opt.pre_roll_frames, 6), data.n - n - 6, n):
        if (data.armed[k0 - opt.pre_roll_frames:k0 + n].all()
                and ok_frame[k0 - (opt.pre_roll_frames if attitude_only else 0):k0 + n].all()
                and np.abs(Y[k0:k0 + n, 3:5]).max() < opt.max_tilt_rad
                and data.sampled[k0:k0 + n].sum() >= max(n // 6, 3)):
            K0.append(k0)
    K0 = np.array(K0, np.int64)
    if K0.size < 4 and data.sampled.mean() < 1.0 / 6.0:
        gate += f", with an attitude sample on a sixth of the frames (this log: {100 * data.sampled.mean():.0f} %)"
    if K0.size < 4:
        raise DiscrepancyError(
            f"only {K0.size} airborne horizon(s) of {opt.horizon_s:g} s in the flight; the workflow needs at least 4 "
            f"(is the helicopter flying, {gate}?)")
    block = np.arange(K0.size) // max(1, opt.block_horizons)
    train = (block % 2) == 0
    if train.all() or not train.any():
        train = np.arange(K0.size) % 2 == 0
    sig_p = opt.pseudo_position_sigma_m if attitude_only else params["sensors.position_noise_m"]
    sig_a = math.radians(params["sensors.attitude_noise_deg"])
    sigma = np.array([sig_p] * 3 + [sig_a] * 3)
    sigma = np.maximum(sigma, np.array([1e-4] * 3 + [1e-4] * 3))
    dt = float(params["sim.dt_averaged_s"])
    active = np.array([not attitude_only] * 3 + [True] * 3)
    return Prepared(data, params, U, Y, K0, n, train, sigma, dt, int(round(FRAME_S / dt)), z_shift, opt,
                    active, attitude_only, measurement_offset(params))


def hover_collective_stick(params: Params) -> float:
    """The model's hover collective stick (0..1): the attitude-only airborne rule's reference."""
    from sitl.sticks import commands_to_sticks
    from sitl.trim import trim_hover

    from sitl.errors import SimulationError

    try:
        return float(commands_to_sticks(trim_hover(params).commands, params)["collective"])
    except SimulationError:  # a model without a hover trim (it does not converge): fall back to mid-stick
        return 0.5


def _mask_h(prep: Prepared, idx=None) -> np.ndarray:
    """(h, n) bool: frames of each horizon that carry an attitude sample of the log's own."""
    K0 = prep.K0 if idx is None else prep.K0[idx]
    return np.stack([prep.data.sampled[k0:k0 + prep.n] for k0 in K0]) if len(K0) else np.zeros((0, prep.n), bool)


def _compress(a: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """Keep the sampled frames of each horizon (h, n, ...) -> (h, m, ...), padded with nan."""
    if mask is None or mask.all():
        return a
    m = int(mask.sum(axis=1).max()) if mask.size else 0
    out = np.full((a.shape[0], m) + a.shape[2:], np.nan)
    for j in range(a.shape[0]):
        v = a[j][mask[j]]
        out[j, :v.shape[0]] = v
    return out


def _active_channels(prep: Prepared) -> tuple:
    act = prep.active if prep.active is not None else np.ones(6, bool)
    return tuple(c for c in CHANNELS if act[_CH_INDEX[c]])


def _smooth(y, w):
    k = np.ones(w) / w
    pad = np.pad(np.asarray(y, float), (w // 2, w // 2), mode="edge")
    return np.convolve(pad, k, mode="valid")


def initial_guess(prep: Prepared) -> np.ndarray:
    """Rigid-body states at the horizon starts from local quadratic fits to the readings
    (:func:`sysid.shooting.local_fit`; body rates by eq. 1)."""
    off = prep.output_offset if prep.output_offset is not None else 0.0   # the model's tracker offset removed
    val, slope = local_fit(prep.Ymeas - off, prep.K0)
    X0 = np.zeros((prep.K0.size, N_RIGID))
    X0[:, 0:3] = val[:, :3]
    X0[:, 3:6] = slope[:, :3]
    X0[:, 6:9] = val[:, 3:]
    X0[:, 9:12] = body_rates(val[:, 3:], slope[:, 3:])  # eq. (1)
    return X0


def _Ymeas_h(prep: Prepared, idx=None) -> np.ndarray:
    K0 = prep.K0 if idx is None else prep.K0[idx]
    return np.stack([prep.Ymeas[k0:k0 + prep.n] for k0 in K0])


@dataclass
class ReplayResult:
    """Multiple-shooting replay of one model on the prepared horizons."""

    kp: np.ndarray
    X0: np.ndarray        # (h, 12) fitted initial states
    Y: np.ndarray         # (h, n, 6) replayed outputs
    ok: np.ndarray        # (h,) horizon converged and finite
    Sx: np.ndarray        # (h, n, 6, 12) output sensitivities to the initial state
    Phi: np.ndarray | None = None
    Gam: np.ndarray | None = None
    X: np.ndarray | None = None   # (h, n, N_STATE) replayed states (for the library)

    def residual(self, prep: Prepared) -> np.ndarray:
        return _Ymeas_h(prep) - self.Y


def _sim(prep, kp, X0, idx=None):
    K0 = prep.K0 if idx is None else prep.K0[idx]
    Y, ok = simulate_many(X0, K0, prep.n, prep.U, kp, prep.dt, prep.n_sub, prep.options.pre_roll_frames)
    if prep.output_offset is not None:
        Y = Y + prep.output_offset
    return Y, ok


def _gn_x0(prep, kp, X0, Sx, iterations, idx=None):
    """Levenberg-Marquardt on the horizon initial states with fixed sensitivities.

    Each horizon keeps its own damping and accepts a step only if its weighted
    residual sum of squares decreases (the model is unstable open loop: a full
    Gauss-Newton step from a poor start can diverge).
    """
    Ym = _Ymeas_h(prep, idx)
    w = 1.0 / prep.sigma
    J = (Sx * w[None, None, :, None]).reshape(Sx.shape[0], -1, N_RIGID)
    JtJ = np.einsum("hij,hik->hjk", J, J)
    diag = np.einsum("hii->hi", JtJ)
    lam = np.full(X0.shape[0], 1e-6)
    Y, ok = _sim(prep, kp, X0, idx)

    def hcost(Y, ok):
        r = (Ym - Y) * w[None, None, :]
        c = np.sum(np.nan_to_num(r, nan=1e6) ** 2, axis=(1, 2))
        return np.where(ok, c, np.inf)

    c = hcost(Y, ok)
    for _ in range(iterations):
        r = np.nan_to_num((Ym - Y) * w[None, None, :], nan=0.0).reshape(Y.shape[0], -1)
        g = np.einsum("hij,hi->hj", J, r)
        A = JtJ + (lam[:, None] * diag + 1e-12 * diag.sum(axis=1, keepdims=True))[:, :, None] * np.eye(N_RIGID)[None]
        delta = np.linalg.solve(A, g[..., None])[..., 0]
        Xn = X0 + delta
        Yn, okn = _sim(prep, kp, Xn, idx)
        cn = hcost(Yn, okn)
        better = cn < c
        X0 = np.where(better[:, None], Xn, X0)
        Y = np.where(better[:, None, None], Yn, Y)
        ok = np.where(better, okn, ok)
        c = np.where(better, cn, c)
        lam = np.where(better, np.maximum(lam * 0.1, 1e-9), np.minimum(lam * 100.0, 1e6))
    ok = ok & np.all(np.isfinite(Y), axis=(1, 2))
    return X0, Y, ok


def _lin_substeps(prep, kp) -> int:
    """RK4 steps per frame for the sensitivities: half the replay's, unless a fast mode needs them all.

    Sensitivities only steer the Levenberg-Marquardt steps and the elimination of the
    initial states; the residuals always come from the full-resolution replay.
    """
    n = max(1, prep.n_sub // 2)
    h = FRAME_S / n
    fast = 0.0
    if kp[L.KERNEL_INDEX["servo_on"]] > 0.5:
        fast = max(fast, 1.0 / kp[L.KERNEL_INDEX["servo_tau_s"]])
    if kp[L.KERNEL_INDEX["compliance_on"]] > 0.5:
        fast = max(fast, math.sqrt(kp[L.KERNEL_INDEX["K6_per_s2"]]), kp[L.KERNEL_INDEX["K5_per_s"]])
    return n if fast * h < 1.0 else prep.n_sub


def _linearize_all(prep, kp, X0, idx=None, with_gam=False):
    """Phi, Gam and states along each horizon; Sx from them."""
    from sysid.discrepancy_replay import simulate_horizon

    K0 = prep.K0 if idx is None else prep.K0[idx]
    h, n = len(K0), prep.n
    Phi = np.zeros((h, n - 1, N_RIGID, N_RIGID))
    Gam = np.zeros((h, n - 1, N_RIGID, 6))
    Sx = np.zeros((h, n, 6, N_RIGID))
    Xs = np.zeros((h, n, L.N_STATE))
    F0 = np.zeros((n - 1, 6, 1))
    n_lin = _lin_substeps(prep, kp)
    for i, k0 in enumerate(K0):
        _, X, ok = simulate_horizon(X0[i], prep.U, k0, n, kp, prep.dt, prep.n_sub, prep.options.pre_roll_frames)
        if not ok:
            X = np.nan_to_num(X)
            Phi[i] = np.eye(N_RIGID)
            Gam[i] = 0.0
        else:
            Phi[i], Gam[i] = linearize_horizon(X, prep.U, k0, kp, prep.dt * prep.n_sub / n_lin, n_lin, with_gam)
        Sx[i], _ = propagate_sensitivity(Phi[i], Gam[i], F0)
        Xs[i] = X
    return Phi, Gam, Sx, Xs


def replay(prep: Prepared, params: Params, X0_start=None, Sx=None, iterations=None) -> ReplayResult:
    """Fit the horizon initial states of ``params`` and replay it (step 1 of the workflow).

    The output sensitivities come from one per-frame linearisation along the start
    trajectory (``Sx`` may be passed to reuse an earlier one); the Levenberg-Marquardt
    iterations then only need replays. The per-frame matrices for the library are
    computed later, on the horizons that need them (:func:`sparse_regression`).
    """
    kp = kernel_vector(params)
    opt = prep.options
    X0 = initial_guess(prep) if X0_start is None else X0_start.copy()
    if Sx is None:
        _, _, Sx, _ = _linearize_all(prep, kp, X0)
    X0, Y, ok = _gn_x0(prep, kp, X0, Sx, opt.gn_iterations + 2 if iterations is None else iterations)
    return ReplayResult(kp, X0, Y, ok, Sx)


# --------------------------------------------------------------------------
# Residual statistics
# --------------------------------------------------------------------------

def ljung_box(r: np.ndarray, lags: int = 10) -> float:
    """Ljung-Box-type whiteness p-value of residual segments ``r`` (h, n), pooled.

    Each segment's mean is removed, which biases the lag-k autocorrelation of white
    noise by ``-(n - k) / (n (n - 1))``; that expectation is subtracted before the
    statistic ``Q = N sum_k (rho_k - E rho_k)^2`` (N pooled samples) is compared
    with chi-square(lags).
    """
    r = np.asarray(r, float)
    r = r - np.nanmean(r, axis=1, keepdims=True)
    den = np.nansum(r * r)
    if not den > 0:
        return 1.0
    n = r.shape[1]
    n_tot = int(np.sum(np.isfinite(r)))
    q = 0.0
    for k in range(1, min(lags, n - 2) + 1):
        rho = np.nansum(r[:, k:] * r[:, :-k]) / den
        e_rho = -(n - k) / (n * (n - 1.0))
        # variance of the pooled lag-k estimate: (n - k) / n of the samples contribute
        q += (rho - e_rho) ** 2 * n_tot * n / (n - k)
    return float(stats.chi2.sf(q, lags))


def channel_metrics(resid: np.ndarray, ymeas: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """Per channel: RMS, noise floor, excess RMS, fit %, whiteness p (resid, ymeas: (h, n, 6)).

    ``mask`` (h, n): the frames with an attitude sample of the log's own; the statistics use only those
    (the noise floor from differences of consecutive samples, which interpolated frames would bias low).
    """
    resid, ymeas = _compress(resid, mask), _compress(ymeas, mask)
    out = {}
    n = resid.shape[1]
    if mask is not None and not mask.all():
        n = max(float(mask.sum(axis=1).mean()), 3.0)
    for c in CHANNELS:
        i = _CH_INDEX[c]
        r = resid[:, :, i]
        rms = float(np.sqrt(np.nanmean(r * r)))
        noise_var = float(np.nanmean(np.diff(r, axis=1) ** 2) / 2.0)
        mse_adj = float(np.nanmean(r * r)) * n / max(n - 2, 1)
        excess = math.sqrt(max(mse_adj - noise_var, 0.0))
        y = ymeas[:, :, i]
        y0 = y - np.nanmean(y)
        fit = 100.0 * (1.0 - math.sqrt(np.nansum(r * r) / max(np.nansum(y0 * y0), 1e-300)))
        p_white = ljung_box(r)
        out[c] = {"rms": rms, "noise_rms": math.sqrt(noise_var), "excess_rms": excess, "mse_adj": mse_adj,
                  "fit_pct": fit,
                  "whiteness_p": p_white, "white": bool(p_white > 1e-3)}
    return out


def _common_noise_floor(before: dict, after: dict) -> None:
    """Re-state both excesses against one noise floor per channel (the lower of the two estimates).

    The first-difference estimate of the floor is inflated by a model error's own
    increments, which understates the excess of the worse model; the better model's
    floor is the closer one to the tracker noise.
    """
    for c in before:
        nv = min(before[c]["noise_rms"], after[c]["noise_rms"]) ** 2
        for m in (before[c], after[c]):
            m["noise_rms"] = math.sqrt(nv)
            m["excess_rms"] = math.sqrt(max(m["mse_adj"] - nv, 0.0))


def _units(c):
    return "rad" if c in ("roll", "pitch", "yaw") else "m"


def _weighted_rss_per_horizon(resid, sigma):
    return np.sum((resid / sigma[None, None, :]) ** 2, axis=1)  # (h, 6)


# --------------------------------------------------------------------------
# Library of state and input terms (extra accelerations)
# --------------------------------------------------------------------------

def library_features(prep: Prepared, lin: dict, idx) -> tuple[np.ndarray, list]:
    """Features per frame of each horizon: (h, n-1, m) and their names with units."""
    opt = prep.options
    sticks = prep.data.sticks
    cg_h = prep.params["ground.cg_height_landed_m"]
    names = [("1", "")]
    feats = []
    for j, hi in enumerate(idx):
        k0 = prep.K0[hi]
        X = lin["X"][j][:-1]
        phi, th, psi = X[:, L.X_EUL], X[:, L.X_EUL + 1], X[:, L.X_EUL + 2]
        vI = X[:, L.X_VEL:L.X_VEL + 3]
        vB = inertial_to_body(phi, th, psi, vI)
        ks = np.arange(k0, k0 + prep.n - 1)
        s = sticks[ks]
        sd = (sticks[ks] - sticks[np.maximum(ks - 1, 0)]) / FRAME_S
        sdel = sticks[np.maximum(ks - opt.delay_frames, 0)]
        height = -X[:, L.X_POS + 2] - cg_h
        cols = [np.ones(ks.size), vB[:, 0], vB[:, 1], vB[:, 2], X[:, L.X_OMG], X[:, L.X_OMG + 1], X[:, L.X_OMG + 2],
                phi, th, height, vB[:, 0] * np.abs(vB[:, 0]), vB[:, 1] * np.abs(vB[:, 1]),
                *[s[:, j] for j in range(4)], *[sd[:, j] for j in range(4)], *[sdel[:, j] for j in range(4)]]
        feats.append(np.column_stack(cols))
    if not names[1:]:
        names = [("1", ""), ("u_B", "m/s"), ("v_B", "m/s"), ("w_B", "m/s"), ("p", "rad/s"), ("q", "rad/s"),
                 ("r", "rad/s"), ("phi", "rad"), ("theta", "rad"), ("height", "m"), ("u_B|u_B|", "m^2/s^2"),
                 ("v_B|v_B|", "m^2/s^2"),
                 *[(f"stick_{a}", "") for a in ("roll", "pitch", "collective", "yaw")],
                 *[(f"d/dt stick_{a}", "1/s") for a in ("roll", "pitch", "collective", "yaw")],
                 *[(f"stick_{a}(t-{opt.delay_frames * FRAME_S:.2f} s)", "") for a in
                   ("roll", "pitch", "collective", "yaw")]]
    return np.stack(feats), names


def inertial_to_body(phi, th, psi, vI):
    cph, sph, cth, sth, cps, sps = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
    # R_IB columns: body axes in I (ZYX Euler); v_B = R_IB^T v_I
    r00, r10, r20 = cth * cps, cth * sps, -sth
    r01, r11, r21 = sph * sth * cps - cph * sps, sph * sth * sps + cph * cps, sph * cth
    r02, r12, r22 = cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth
    vx, vy, vz = vI[:, 0], vI[:, 1], vI[:, 2]
    return np.column_stack([r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz,
                            r02 * vx + r12 * vy + r22 * vz])


def library_sensitivities(prep: Prepared, lin: dict, idx):
    """Output sensitivities to each library term acting on each forcing channel.

    Returns S (h, n, 6, 6 m), the column names [(forcing, feature)], and the
    feature scales (RMS over the horizons) used to normalise the regression.
    """
    feats, fnames = library_features(prep, lin, idx)
    h, nm1, m = feats.shape
    scale = np.sqrt(np.mean(feats ** 2, axis=(0, 1)))
    scale[scale == 0] = 1.0
    S = np.zeros((h, prep.n, 6, 6 * m))
    for j, hi in enumerate(idx):
        F = np.zeros((nm1, 6, 6 * m))
        for c in range(6):
            F[:, c, c * m:(c + 1) * m] = feats[j] / scale[None, :]
        _, S[j] = propagate_sensitivity(lin["Phi"][j], lin["Gam"][j], F)
    cols = [(FORCING[c], fnames[f]) for c in range(6) for f in range(m)]
    return S, cols, np.tile(scale, 6)


def _project_out(prep, lin, idx, S, resid):
    """Weighted residual and columns with the horizon initial-state directions projected out."""
    w = 1.0 / prep.sigma
    rs, Ss = [], []
    for j, hi in enumerate(idx):
        Jx = (lin["Sx"][j] * w[None, :, None]).reshape(-1, N_RIGID)
        Q, _ = np.linalg.qr(Jx)
        r = (resid[j] * w[None, :]).reshape(-1)
        A = (S[j] * w[None, :, None]).reshape(-1, S.shape[-1])
        rs.append(r - Q @ (Q.T @ r))
        Ss.append(A - Q @ (Q.T @ A))
    return np.concatenate(rs), np.vstack(Ss)


@dataclass
class SparseRegression:
    """STLSQ of the residual acceleration over the library, thresholded on t-statistics.

    ``fit(A, r)`` returns self; ``coef_`` (physical units), ``t_`` and ``terms()``
    give the kept terms.
    """

    t_threshold: float = 6.0
    max_iter: int = 10
    ridge: float = 1e-8
    columns: list = field(default_factory=list)
    scales: np.ndarray | None = None

    max_terms: int = 6

    def _ls(self, A, r, keep):
        Ak = A[:, keep]
        G = Ak.T @ Ak
        G = G + self.ridge * np.trace(G) / max(G.shape[0], 1) * np.eye(G.shape[0])
        ck = np.linalg.solve(G, Ak.T @ r)
        res = r - Ak @ ck
        dof = max(A.shape[0] - int(keep.sum()), 1)
        s2 = float(res @ res) / dof
        se = np.sqrt(np.maximum(np.diag(np.linalg.inv(G)) * s2, 1e-300))
        return ck, ck / se

    def fit(self, A, r):
        """Forward selection of the best-correlated term, then sequential thresholding of |t|."""
        m = A.shape[1]
        keep = np.zeros(m, bool)
        norms = np.sqrt(np.sum(A * A, axis=0))
        norms[norms == 0] = np.inf
        res = r.copy()
        for _ in range(self.max_terms):
            score = np.abs(A.T @ res) / norms
            score[keep] = 0.0
            j = int(np.argmax(score))
            trial = keep.copy()
            trial[j] = True
            ck, tk = self._ls(A, r, trial)
            if abs(tk[np.flatnonzero(trial) == j][0]) < self.t_threshold:
                break
            keep = trial
            res = r - A[:, keep] @ ck
        for _ in range(self.max_iter):   # STLSQ: drop terms whose |t| fell below the threshold
            if not keep.any():
                break
            ck, tk = self._ls(A, r, keep)
            small = np.abs(tk) < self.t_threshold
            if not small.any():
                break
            idx = np.flatnonzero(keep)
            keep[idx[small]] = False
        coef = np.zeros(m)
        tval = np.zeros(m)
        if keep.any():
            ck, tk = self._ls(A, r, keep)
            coef[keep] = ck
            tval[keep] = tk
        self.keep_ = keep
        self.coef_norm_ = coef
        self.t_ = tval
        sc = self.scales if self.scales is not None else np.ones(m)
        self.coef_ = coef / sc
        return self

    def predict(self, A):
        return A @ self.coef_norm_

    def terms(self) -> list:
        out = []
        for j in np.flatnonzero(self.keep_):
            (ch, acc, unit), (fname, funit) = self.columns[j]
            out.append({"channel": ch, "acceleration": acc, "variable": fname, "coefficient": float(self.coef_[j]),
                        "units": f"{unit} per {funit}" if funit else unit, "t": float(self.t_[j])})
        out.sort(key=lambda d: -abs(d["t"]))
        return out

    def equations(self) -> list[str]:
        """One line per forcing channel: ``pitch: q_dot += -0.512 * u_B (...)``."""
        by = {}
        for d in self.terms():
            by.setdefault((d["channel"], d["acceleration"]), []).append(d)
        lines = []
        for (ch, acc), ds in by.items():
            rhs = " + ".join(f"{d['coefficient']:.4g}" + ("" if d["variable"] == "1" else f" * {d['variable']}")
                             for d in ds)
            lines.append(f"{ch}: {acc} += {rhs}")
        return lines


def _lin(prep, rep, idx):
    """Per-frame matrices, sensitivities and states along the replay of horizons ``idx``."""
    Phi, Gam, Sx, X = _linearize_all(prep, rep.kp, rep.X0[idx], idx, with_gam=True)
    return {"Phi": Phi, "Gam": Gam, "Sx": Sx, "X": X}


def sparse_regression(prep: Prepared, rep: ReplayResult) -> dict:
    """Sparse regression of the residual over the library; trained and validated on the split."""
    opt = prep.options
    ok = rep.ok
    tr = np.flatnonzero(prep.train & ok)[:opt.max_library_horizons]
    te = np.flatnonzero(~prep.train & ok)[:opt.max_library_horizons]
    resid = rep.residual(prep)
    lin_tr = _lin(prep, rep, tr)
    lin_te = _lin(prep, rep, te)
    S_tr, cols, scales = library_sensitivities(prep, lin_tr, tr)
    r_tr, A_tr = _project_out(prep, lin_tr, tr, S_tr, resid[tr])
    model = SparseRegression(opt.stlsq_t, columns=cols, scales=scales).fit(A_tr, r_tr)
    S_te, _, _ = library_sensitivities(prep, lin_te, te)
    r_te, A_te = _project_out(prep, lin_te, te, S_te, resid[te])
    pred = model.predict(A_te)
    gain = float(r_te @ r_te - (r_te - pred) @ (r_te - pred))
    # correlation of the residual with each column (held-out), for localisation
    norms = np.sqrt(np.sum(A_te ** 2, axis=0)) * max(np.sqrt(r_te @ r_te), 1e-300)
    corr = (A_te.T @ r_te) / np.maximum(norms, 1e-300)
    order = np.argsort(-np.abs(corr))[:10]
    top = [{"channel": cols[j][0][0], "acceleration": cols[j][0][1], "variable": cols[j][1][0],
            "correlation": float(corr[j])} for j in order]
    return {"terms": model.terms(), "equations": model.equations(),
            "heldout_rss_reduction": gain / max(float(r_te @ r_te), 1e-300),
            "top_correlations": top}


# --------------------------------------------------------------------------
# Localisation
# --------------------------------------------------------------------------

BANDS_HZ = ((0.0, 1.0), (1.0, 3.0), (3.0, 8.0), (8.0, 25.0))


def localise(prep: Prepared, rep: ReplayResult) -> dict:
    """Step 2: residual per channel, window and band; correlation with inputs."""
    ok = rep.ok
    resid = rep.residual(prep)[ok]
    ym = _Ymeas_h(prep)[ok]
    mask = _mask_h(prep)[ok]
    per_channel = channel_metrics(resid, ym, mask)
    # per time window (horizon): excess over the noise floor, top windows per channel
    windows = {}
    t0 = prep.data.t_s[prep.K0[ok]]
    for c in CHANNELS:
        i = _CH_INDEX[c]
        nv = per_channel[c]["noise_rms"] ** 2
        ex = np.sqrt(np.maximum(np.nanmean(_compress(resid[:, :, i], mask) ** 2, axis=1) - nv, 0.0))
        top = np.argsort(-ex)[:5]
        windows[c] = [{"t_start_s": float(t0[j]), "t_end_s": float(t0[j] + prep.n * FRAME_S),
                       "excess_rms": float(ex[j])} for j in top]
    # per frequency band: residual power relative to a white floor at the noise level
    freqs = np.fft.rfftfreq(prep.n, FRAME_S)
    bands = {}
    for c in CHANNELS:
        i = _CH_INDEX[c]
        r = resid[:, :, i] - resid[:, :, i].mean(axis=1, keepdims=True)
        P = np.mean(np.abs(np.fft.rfft(r * np.hanning(prep.n)[None, :], axis=1)) ** 2, axis=0)
        floor = per_channel[c]["noise_rms"] ** 2 * np.sum(np.hanning(prep.n) ** 2)
        bands[c] = {f"{lo:g}-{hi:g} Hz": float(np.mean(P[(freqs > lo) & (freqs <= hi)]) / max(floor, 1e-300))
                    for lo, hi in BANDS_HZ if np.any((freqs > lo) & (freqs <= hi))}
    # input independence: correlation of the residual with the sticks (lags 0..10 frames)
    seg = np.stack([prep.data.sticks[k0:k0 + prep.n] for k0 in prep.K0[ok]])  # (h, n, 4)
    seg = seg - seg.mean(axis=(0, 1), keepdims=True)
    n_eff = resid.shape[0] * prep.n
    inputs = {}
    for c in CHANNELS:
        i = _CH_INDEX[c]
        best = {}
        for j, a in enumerate(("roll", "pitch", "collective", "yaw")):
            vals = []
            for lag in range(0, 11):
                rr = resid[:, lag:, i].ravel()
                uu = seg[:, :prep.n - lag, j].ravel()
                den = math.sqrt(float(rr @ rr) * float(uu @ uu))
                vals.append(float(rr @ uu) / den if den > 0 else 0.0)
            k = int(np.argmax(np.abs(vals)))
            best[a] = {"max_abs_correlation": abs(vals[k]), "lag_frames": k,
                       "independent": bool(abs(vals[k]) < 4.0 / math.sqrt(n_eff))}
        inputs[c] = best
    flagged = [c for c in _active_channels(prep) if is_flagged(per_channel[c], prep.options)]
    out = {"channels": per_channel, "windows": windows, "bands": bands, "input_correlation": inputs,
           "flagged": flagged, "horizons": int(ok.sum()), "horizon_s": prep.n * FRAME_S}
    if prep.attitude_only:
        out["attitude_only"] = True
        out["unmeasured_channels"] = [c for c in CHANNELS if c not in _active_channels(prep)]
    return out


def is_flagged(m: dict, opt: Options) -> bool:
    return m["excess_rms"] > opt.flag_excess_ratio * m["noise_rms"] and m["whiteness_p"] < opt.flag_p_value


# --------------------------------------------------------------------------
# Candidates
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Candidate:
    """An effect that is off in the parameters: its name, fitted parameters, fixed settings."""

    name: str
    parameters: tuple        # dotted names of the continuous parameters to fit
    fixed: tuple = ()        # (dotted name, value) set as given (e.g. the flybar model)

    @property
    def label(self) -> str:
        fx = ", ".join(f"{k.rsplit('.', 1)[1]}={v}" for k, v in self.fixed)
        return self.name + (f" ({fx})" if fx else "")


#: Effects that are no candidate: what they change is not in the replayed outputs (the IMU streams), or it is
#: on the measurement side, which the replay of the rigid body does not model (docs/discrepancy.md, "Candidates").
NOT_CANDIDATES = {
    "vibration": "acts on the IMU streams only; the workflow replays the tracker position and attitude",
}
#: Effects fitted on a subset of their parameters (the rest kept at the file's values): the steady wind is a
#: per-flight horizontal vector; its turbulence is a random process that a deterministic replay cannot fit, and a
#: vertical wind in the hover is indistinguishable from a thrust error (it absorbed a 20 % smaller rotor).
FITTED_PARAMETERS = {
    "wind": ("effects.wind.north_m_s", "effects.wind.east_m_s"),
    # a misaligned tracker: its roll and pitch bias tilt the readings against the thrust the model needs; a yaw
    # bias and a position offset are constant shifts that every horizon's fitted initial states absorb
    "sensor_bias": ("effects.sensor_bias.roll_bias_deg", "effects.sensor_bias.pitch_bias_deg"),
    # the governor's stiffness (the speed change per unit of load torque, 1/K_gov) is what collective changes show;
    # its set speed follows it (TIED_PARAMETERS), the inertia, motor lag and torque limit stay at the file's values
    "rotor_speed": ("effects.rotor_speed.governor_gain_Nm_s_per_rad",),
    # a second-order servo per axis at the file's damping; the rate limits stay at the file's values: behind a 5 Hz
    # servo (peak speed 0.46 omega_n x the step) they bind only for steps beyond 7 mm of cyclic or 7 deg of collective
    # (docs/discrepancy.md, "Detection power"), which no flight of a hover shows
    "servo_dynamics": ("effects.servo_dynamics.cyclic_bandwidth_hz", "effects.servo_dynamics.collective_bandwidth_hz",
                       "effects.servo_dynamics.tail_bandwidth_hz"),
}


def candidates(params: Params) -> list[Candidate]:
    """Every effect of the ``[effects]`` table that is off, with its physical parameters
    (except :data:`NOT_CANDIDATES`; :data:`FITTED_PARAMETERS` restricts the fitted ones)."""
    out = []
    for name in params.effect_names():
        if params.effect_enabled(name) or name in NOT_CANDIDATES:
            continue
        pars = params.effect_parameters(name)
        cont = tuple(k for k, v in pars.items() if SPECS[k].kind == "float"
                     and (name not in FITTED_PARAMETERS or k in FITTED_PARAMETERS[name]))
        choices = [(k, SPECS[k].kind[7:].split("|")) for k in pars if SPECS[k].kind.startswith("choice:")]
        if choices:
            (key, opts), = choices[:1]
            for o in opts:
                out.append(Candidate(name, cont, ((key, o),)))
        else:
            out.append(Candidate(name, cont))
    return out


#: Candidates tried only when their family's first member shows something: the one-axis servo delays after the
#: all-axes one (a delay on some servos also shows, in part, as a delay on all four). Saves three fits per pass.
VARIANTS = {"servo_delay": ("effects.servo_delay.axes", "all")}


def split_variants(cands: list) -> tuple[list, list]:
    """(candidates to try first, variants tried only when their family's first member shows something)."""
    first, variants = [], []
    for c in cands:
        fam = VARIANTS.get(c.name)
        (variants if fam and dict(c.fixed).get(fam[0]) != fam[1] else first).append(c)
    return first, variants


def variants_to_try(evs: list, variants: list, opt: Options) -> list:
    """The variants whose family's first member improved some held-out channel by ``opt.variant_gate_z``: a delay
    on the cyclic alone improves roll and pitch under the all-axes lag even where heave gets worse."""
    shown = {e["candidate"].name for e in evs
             if max((e.get("channel_z") or {}).values(), default=0.0) > opt.variant_gate_z}
    return [c for c in variants if c.name in shown]


def _params_for(params: Params, cand: Candidate, theta) -> Params:
    upd = {f"effects.{cand.name}.enabled": True}
    upd.update(dict(cand.fixed))
    upd.update({k: float(v) for k, v in zip(cand.parameters, theta)})
    if cand.name in TIED_PARAMETERS:
        upd.update(TIED_PARAMETERS[cand.name](params, upd))
    return params.with_values(upd, source="fitted by heli-sitl discrepancy")


@functools.lru_cache(maxsize=8)
def _hover_collective_deg(params: Params) -> float:
    from sitl.trim import trim_hover

    return float(trim_hover(params).commands[2])


def _governor_setpoint_tied(params: Params, upd: dict) -> dict:
    """The rotor_speed candidate's set speed: the one at which the fitted governor gain holds the hover rotor speed
    of the file's governor (:func:`sitl.governor.setpoint_for_hover_speed`), so that the candidate changes how the
    speed responds to load, not the hover trim (which the file's thrust and the fitted initial states take up)."""
    from sitl.governor import governor_equilibrium, setpoint_for_hover_speed
    from sitl.params import derived

    key = "effects.rotor_speed.governor_gain_Nm_s_per_rad"
    if key not in upd:
        return {}
    try:
        d_o = _hover_collective_deg(params.with_values({"effects.rotor_speed.enabled": False}))
    except HeliSitlError:
        return {}
    Om0 = derived(params)["Omega_rad_s"]
    K_m = params["effects.motor_torque.K_m_Nm_per_deg"]
    Om_hover, _ = governor_equilibrium(d_o, Om0, params["effects.rotor_speed.setpoint_rpm"] * 2 * math.pi / 60,
                                       params[key], params["effects.rotor_speed.torque_max_Nm"], K_m)
    Om_set = setpoint_for_hover_speed(Om_hover, d_o, Om0, upd[key], K_m)
    return {"effects.rotor_speed.setpoint_rpm": Om_set * 60 / (2 * math.pi)}


#: Parameters that follow a candidate's fitted ones (a function (model params, update) -> more updates).
TIED_PARAMETERS = {"rotor_speed": _governor_setpoint_tied}


#: Lower limits of fitted time constants above the schema's: the replay's RK4 step (sim.dt_averaged_s, 5 ms)
#: is unstable for a first-order lag below 1.8 ms, and a lag under a quarter of the 20 ms frame does not show
#: (a servo_delay fitted on a flight without one ran to the schema's 1 ms and diverged on every held-out horizon).
FIT_LOWER = {"effects.servo_delay.tau_s": 0.005, "effects.rotor_speed.governor_tau_s": 0.005}


def _clip_theta(cand, theta):
    out = []
    for k, v in zip(cand.parameters, theta):
        s = SPECS[k]
        lo = max(s.lo, FIT_LOWER.get(k, s.lo)) if s.lo is not None else -np.inf
        hi = s.hi if s.hi is not None else np.inf
        span = (hi - lo) if np.isfinite(hi - lo) else 1.0
        out.append(float(np.clip(v, lo + 1e-6 * span if lo > 0 else lo, hi)))
    return np.array(out)


def _fd_step(cand, theta):
    steps = []
    for k, v in zip(cand.parameters, theta):
        s = SPECS[k]
        span = (s.hi - s.lo) if s.hi is not None and s.lo is not None else 1.0
        steps.append(1e-3 * abs(v) + 1e-7 * span)
    return np.array(steps)


def _vp_solve(prep, Sx, r, St, idx, lam):
    """Variable-projection Gauss-Newton step for theta with the initial states eliminated.

    Returns the step of theta, the steps of the initial states, the projected Gauss-Newton matrix H and the
    per-horizon projected gradients g_j (h, p) whose sum is H's right-hand side (the sandwich's meat)."""
    w = 1.0 / prep.sigma
    p = St.shape[-1]
    H = np.zeros((p, p))
    gj = np.zeros((len(idx), p))
    proj = []
    for j in range(len(idx)):
        Jx = (Sx[j] * w[None, :, None]).reshape(-1, N_RIGID)
        Jt = (St[j] * w[None, :, None]).reshape(-1, p)
        rr = (r[j] * w[None, :]).reshape(-1)
        Q, _ = np.linalg.qr(Jx)
        Jtp = Jt - Q @ (Q.T @ Jt)
        rp = rr - Q @ (Q.T @ rr)
        H += Jtp.T @ Jtp
        gj[j] = Jtp.T @ rp
        proj.append((Q, Jx, Jt, rr))
    Hd = H + lam * np.diag(np.diag(H)) + (1e-12 * np.trace(H) + 1e-300) * np.eye(p)
    dtheta = np.linalg.lstsq(Hd, gj.sum(axis=0), rcond=None)[0]
    dX = []
    for Q, Jx, Jt, rr in proj:
        dX.append(np.linalg.lstsq(Jx, rr - Jt @ dtheta, rcond=None)[0])
    return dtheta, np.array(dX), H, gj


def parameter_covariance(H, gj, s2) -> dict:
    """Standard deviations of a fit's parameters from its projected Gauss-Newton matrix ``H`` and per-horizon
    gradients ``gj`` at the optimum (weighted units; ``s2`` the residual variance per observation).

    ``gauss_newton``: sqrt(diag(s2 H^-1)), which holds when the residual is white noise of variance s2.
    ``sandwich``: the horizon-clustered sandwich H^-1 (sum_j g_j g_j') H^-1 x G/(G - 1) (G horizons), which
    also holds when the residual is correlated within a horizon (what the initial states and the model leave).
    ``std``: the larger of the two per parameter (the Gauss-Newton one is too small when the residual is
    correlated; the sandwich, from few horizons, can be too small by chance).
    """
    Hi = np.linalg.pinv(H)
    gn = np.sqrt(np.maximum(np.diag(Hi) * s2, 0.0))
    G = gj.shape[0]
    meat = gj.T @ gj * (G / (G - 1.0) if G > 1 else 1.0)
    sw = np.sqrt(np.maximum(np.diag(Hi @ meat @ Hi), 0.0))
    return {"gauss_newton": gn, "sandwich": sw, "std": np.maximum(gn, sw)}


def _subset(idx, m):
    """At most m evenly spaced entries of idx."""
    if idx.size <= m:
        return idx
    return idx[np.unique(np.linspace(0, idx.size - 1, m).round().astype(int))]


def _model(prep, cand, theta):
    """Kernel vector and prepared data (commands through the candidate's stick mapping) of a candidate."""
    pc = _params_for(prep.params, cand, theta)
    return kernel_vector(pc), with_model(prep, pc)


def fit_candidate(prep: Prepared, base: ReplayResult, cand: Candidate) -> dict:
    """Fit the candidate's parameters on the training horizons (variable projection + LM)."""
    opt = prep.options
    idx = _subset(np.flatnonzero(prep.train & base.ok), opt.max_fit_horizons)
    Ym = _Ymeas_h(prep, idx)
    Sx = base.Sx[idx]
    X0 = base.X0[idx].copy()
    w = 1.0 / prep.sigma
    theta = np.array([prep.params[k] for k in cand.parameters], float)
    theta = _clip_theta(cand, theta)
    kp, pc = _model(prep, cand, theta)
    X0, Y, ok = _best_start(pc, kp, X0, idx, 3)
    _, _, Sx, _ = _linearize_all(pc, kp, X0, idx)   # sensitivities of the candidate model

    def cost(Y, ok):
        r = np.where(ok[:, None, None], (Ym - Y) * w, 0.0)
        return float(np.sum(np.nan_to_num(r, nan=1e3) ** 2))

    c = cost(Y, ok)
    H = None
    if cand.parameters:
        lam = 1e-3
        for _ in range(opt.candidate_iterations):
            steps = _fd_step(cand, theta)
            St = np.zeros(Y.shape + (len(theta),))
            for j in range(len(theta)):
                th = theta.copy()
                hi = SPECS[cand.parameters[j]].hi
                if hi is not None and th[j] + steps[j] > hi:
                    steps[j] = -steps[j]  # at the upper bound: difference backwards
                th[j] += steps[j]
                kpj, pcj = _model(prep, cand, th)
                Yj, _ = _sim(pcj, kpj, X0, idx)
                St[..., j] = np.nan_to_num((Yj - Y) / steps[j])
            r = np.nan_to_num(Ym - Y)
            improved = False
            for _try in range(4):
                dth, dX, H, _ = _vp_solve(prep, Sx, r, St, np.arange(len(idx)), lam)
                th_new = _clip_theta(cand, theta + dth)
                kp_new, pcn = _model(prep, cand, th_new)
                X0n = X0 + dX
                X0n, Yn, okn = _gn_x0(pcn, kp_new, X0n, Sx, 2, idx)
                cn = cost(Yn, okn)
                if cn < c:
                    if np.any(np.abs(th_new - theta) > 0.1 * np.abs(theta) + 1e-9):
                        # the model moved: new initial-state sensitivities, a few more LM steps on x0
                        _, _, Sx, _ = _linearize_all(pcn, kp_new, X0n, idx)
                        X0n, Yn, okn = _gn_x0(pcn, kp_new, X0n, Sx, 2, idx)
                        cn = min(cn, cost(Yn, okn))
                    theta, X0, Y, ok, c, kp = th_new, X0n, Yn, okn, cn, kp_new
                    lam = max(lam / 10, 1e-6)
                    improved = True
                    break
                lam *= 10
            if not improved or np.all(np.abs(dth) < 1e-4 * (np.abs(theta) + _fd_step(cand, theta) * 1e3)):
                break
    n_obs = int(ok.sum()) * prep.n * 6
    dof = max(n_obs - 12 * int(ok.sum()) - len(theta), 1)
    s2 = c / dof
    std_gn = std_sw = None
    if H is not None and len(theta):
        try:
            # H and the per-horizon gradients at the optimum: the last sensitivities, the final residual
            r = np.where(ok[:, None, None], np.nan_to_num(Ym - Y), 0.0)
            _, _, H, gj = _vp_solve(prep, Sx, r, np.where(ok[:, None, None, None], St, 0.0), np.arange(len(idx)), 0.0)
            cov = parameter_covariance(H, gj[ok], s2)
            std, std_gn, std_sw = cov["std"], cov["gauss_newton"], cov["sandwich"]
        except np.linalg.LinAlgError:
            std = np.full(len(theta), np.inf)
    else:
        std = np.zeros(len(theta))
    return {"theta": theta, "std": std, "std_gauss_newton": std_gn, "std_sandwich": std_sw,
            "train_cost": c, "train_cost_per_obs": s2}


def evaluate_model(prep: Prepared, base: ReplayResult, params: Params, idx) -> tuple:
    """Replay ``params`` on horizons ``idx`` (initial states refitted): residual, ok."""
    kp = kernel_vector(params)
    pc = with_model(prep, params)
    X0, Y, ok = _best_start(pc, kp, base.X0[idx], idx, prep.options.gn_iterations)
    return _Ymeas_h(prep, idx) - Y, ok


def _best_start(prep, kp, X0_base, idx, iterations):
    """Initial states of a (new) model on horizons ``idx``, from the better of two starts per horizon.

    Starts: the previous model's fitted states and the model-free local fit of the
    readings. A previous model far from the data can leave its fitted states far
    from the truth, and the Levenberg-Marquardt iterations of the new model would
    not always recover from there.
    """
    X0_free = initial_guess(prep)[idx]
    _, _, Sx, _ = _linearize_all(prep, kp, X0_free, idx)
    Xa, Ya, oka = _gn_x0(prep, kp, X0_base.copy(), Sx, iterations, idx)
    Xb, Yb, okb = _gn_x0(prep, kp, X0_free.copy(), Sx, iterations, idx)
    w = 1.0 / prep.sigma
    Ym = _Ymeas_h(prep, idx)
    ca = np.where(oka, np.sum(np.nan_to_num((Ym - Ya) * w, nan=1e6) ** 2, axis=(1, 2)), np.inf)
    cb = np.where(okb, np.sum(np.nan_to_num((Ym - Yb) * w, nan=1e6) ** 2, axis=(1, 2)), np.inf)
    pick_b = cb < ca
    X0 = np.where(pick_b[:, None], Xb, Xa)
    Y = np.where(pick_b[:, None, None], Yb, Ya)
    ok = np.where(pick_b, okb, oka)
    return X0, Y, ok


def parameters_null(theta, std, n_sigma: float = 2.0) -> bool:
    """True when the candidate has continuous parameters and every one is within ``n_sigma`` std of zero
    (finite std; an undetermined std does not count as zero)."""
    theta = np.asarray(theta, float)
    std = np.asarray(std, float)
    if theta.size == 0 or not np.all(np.isfinite(std)):
        return False
    return bool(np.all(np.abs(theta) <= n_sigma * std))


def worse_channels(wb, wa, delta, before, after, channels, opt: Options) -> list:
    """Channels a candidate makes worse beyond noise on the held-out horizons.

    ``wb``, ``wa`` (h, 6): weighted residual sums of squares per horizon and output before and after;
    ``delta`` (h, m, 6): the change of the replayed outputs in noise units. A channel is worse when its
    paired held-out z (the workflow's statistic restricted to that channel) is below ``-opt.worse_z`` and its
    excess RMS rises by more than ``opt.worse_excess_ratio`` x its noise floor (the flagging ratio): a
    significant and material degradation, not a wobble at the noise level.
    """
    out = []
    zc = channel_z(wb, wa, delta, channels)
    for c in channels:
        rise = after[c]["excess_rms"] - before[c]["excess_rms"]
        if zc[c] < -opt.worse_z and rise > opt.worse_excess_ratio * after[c]["noise_rms"]:
            out.append(c)
    return out


def channel_z(wb, wa, delta, channels) -> dict:
    """Per channel, the held-out z of a candidate's gain restricted to that channel (as :func:`worse_channels`)."""
    out = {}
    for c in channels:
        i = _CH_INDEX[c]
        d = float(np.nansum(wb[:, i] - wa[:, i]))
        dwd = float(np.nansum(delta[:, :, i] ** 2))
        out[c] = d / (2.0 * math.sqrt(dwd)) if dwd > 0 else 0.0
    return out


def pass_threshold(opt: Options, n_named: int) -> float:
    """The held-out z a candidate must beat after ``n_named`` effects were already named.

    The first pass uses ``opt.t_threshold``; every named effect is one more search of the library, so the
    one-sided tail probability of the threshold is divided by the number of searches made (Bonferroni):
    4.0 -> 4.17 -> 4.26 for the second and third effects.
    """
    if n_named <= 0:
        return float(opt.t_threshold)
    return float(stats.norm.isf(stats.norm.sf(opt.t_threshold) / (n_named + 1)))


def evaluate_candidate(job) -> dict:
    """Fit one candidate and score it on the held-out horizons (picklable job: (prep, base, cand) or
    (prep, base, cand, t_required), the z to beat: :func:`pass_threshold`)."""
    prep, base, cand = job[:3]
    t_required = job[3] if len(job) > 3 else None
    opt = prep.options
    try:
        fit = fit_candidate(prep, base, cand)
    except (np.linalg.LinAlgError, FloatingPointError, HeliSitlError) as exc:
        return {"candidate": cand, "error": str(exc), "significant": False, "score": -np.inf}
    params_new = _params_for(prep.params, cand, fit["theta"])
    te = _subset(np.flatnonzero(~prep.train & base.ok), opt.max_eval_horizons)
    r_after, ok_after = evaluate_model(prep, base, params_new, te)
    r_before = base.residual(prep)[te]
    good = ok_after & np.all(np.isfinite(r_after), axis=(1, 2))
    lost = int((~good).sum())
    if good.sum() < 3:
        return {"candidate": cand, "theta": fit["theta"], "std": fit["std"], "score": -np.inf, "t": 0.0,
                "main_channel": None, "explained": 0.0, "significant": False, "channels": {}, "params": params_new,
                "lost_horizons": lost, "error": "the fitted model diverges on the held-out horizons"}
    rb, ra = r_before[good], r_after[good]
    ym = _Ymeas_h(prep, te)[good]
    mask = _mask_h(prep, te)[good]
    # the statistics on the frames the log sampled (interpolated frames have correlated noise), on the
    # channels it measures (an attitude-only log: position unweighted)
    rbs, ras = _compress(rb, mask), _compress(ra, mask)
    # noise floor per output from the residual of the model before (first differences)
    sig = np.sqrt(np.nanmean(np.diff(rbs, axis=1) ** 2, axis=(0, 1)) / 2.0)
    sig = np.maximum(sig, 1e-3 * prep.sigma)
    act = prep.active if prep.active is not None else np.ones(6, bool)
    sig = np.where(act, sig, np.inf)
    wb = np.nansum((rbs / sig[None, None, :]) ** 2, axis=1)
    wa = np.nansum((ras / sig[None, None, :]) ** 2, axis=1)
    d = (wb - wa).sum(axis=1)
    n_h = d.size
    # Under "the candidate explains nothing" (residual = white noise of the floor sig),
    # the held-out gain d = 2 e'W delta - delta'W delta has standard deviation 2 sqrt(delta'W delta),
    # delta = change of the replayed outputs: z = sum(d) / (2 sqrt(sum delta'W delta)).
    delta = (rbs - ras) / sig[None, None, :]
    dwd = float(np.nansum(delta ** 2))
    t_stat = float(d.sum() / (2.0 * math.sqrt(dwd))) if dwd > 0 else 0.0
    n_obs = int(mask.sum()) * int(act.sum())
    k = len(cand.parameters) + 1
    score = float(0.5 * d.sum() - opt.bic_penalty * 0.5 * k * math.log(max(n_obs, 2)))
    before = channel_metrics(rb, ym, mask)
    after = channel_metrics(ra, ym, mask)
    _common_noise_floor(before, after)
    # main channel: largest reduction of the excess mean square, in noise units (measured channels only)
    red = {c: (before[c]["excess_rms"] ** 2 - after[c]["excess_rms"] ** 2) / max(before[c]["noise_rms"] ** 2, 1e-300)
           for c in _active_channels(prep)}
    main = max(red, key=red.get)
    exb = before[main]["excess_rms"]
    explained = 1.0 - (after[main]["excess_rms"] ** 2) / exb ** 2 if exb > 0 else 0.0
    # An effect whose fitted parameters are all indistinguishable from zero (the value at which the
    # effect vanishes) is not a finding, whatever the held-out gain: the gain then comes from the refitted
    # initial states or the longer horizons, not from the effect (e.g. a hinge offset of -5e-05 +- 1.2e-04 m
    # named after the tail gyro).
    null = parameters_null(fit["theta"], fit["std"], opt.null_sigma)
    # No channel may get worse beyond noise on the held-out horizons: an effect that repairs its main
    # channel by damaging another is the wrong mechanism (issue 13: a cyclic-only delay named "servo delay",
    # which delays all four servos, doubled the heave excess). Per channel, the paired held-out z of the
    # gain (as t_stat, on that channel alone) and the rise of the excess beyond noise.
    worse = worse_channels(wb, wa, delta, before, after, _active_channels(prep), opt)
    t_need = opt.t_threshold if t_required is None else t_required
    significant = bool(t_stat > t_need and score > 0 and explained >= opt.min_explained
                       and lost <= max(1, n_h // 10) and not null and not worse)
    return {"candidate": cand, "theta": fit["theta"], "std": fit["std"], "score": score, "t": t_stat,
            "std_gauss_newton": fit["std_gauss_newton"], "std_sandwich": fit["std_sandwich"],
            "channel_z": channel_z(wb, wa, delta, _active_channels(prep)), "parameters_null": null, "worse_channels": worse, "t_required": float(t_need),
            "main_channel": main, "explained": float(explained), "significant": significant,
            "channels": {c: {"before": before[c], "after": after[c]} for c in CHANNELS},
            "params": params_new, "lost_horizons": lost,
            "_resid": {"before": rb, "after": ra, "t0_s": prep.data.t_s[prep.K0[te][good]]}}


def compare_models(prep: Prepared, base: ReplayResult, params_new: Params) -> dict | None:
    """Step 5: per-channel before/after metrics of ``params_new`` against ``base`` on the held-out horizons."""
    opt = prep.options
    te = _subset(np.flatnonzero(~prep.train & base.ok), 2 * opt.max_eval_horizons)
    r_after, ok_after = evaluate_model(prep, base, params_new, te)
    good = ok_after & np.all(np.isfinite(r_after), axis=(1, 2))
    if good.sum() < 3:
        return None
    rb, ra = base.residual(prep)[te][good], r_after[good]
    ym = _Ymeas_h(prep, te)[good]
    mask = _mask_h(prep, te)[good]
    before, after = channel_metrics(rb, ym, mask), channel_metrics(ra, ym, mask)
    _common_noise_floor(before, after)
    return {"channels": {c: {"before": before[c], "after": after[c]} for c in CHANNELS},
            "_resid": {"before": rb, "after": ra, "t0_s": prep.data.t_s[prep.K0[te][good]]}}


# --------------------------------------------------------------------------
# Excitation report: what this flight could have shown
# --------------------------------------------------------------------------

#: The flight variable that mainly excites each effect (for the plain-words excitation report).
EXCITED_BY = {
    "fuselage_drag": "speed", "wind": "speed", "ground_effect": "height", "tail_gyro": "yaw_rate",
    "motor_torque": "collective", "servo_delay": "stick_rate", "servo_dynamics": "stick_rate",
    "collective_compliance": "collective_rate", "hinge_offset": "cyclic", "flybar": "cyclic",
    "tail_side_force": "yaw_rate", "rotor_speed": "collective_rate",
}


#: The strength parameters of effects where the rule "null at zero" does not pick them: the servo delay's time
#: constant (its lower bound is 1 ms); none for the rotor speed and the servo dynamics (a governor, a rate limit and
#: a bandwidth are no strengths: they are reported switched on at the file's values).
STRENGTH_PARAMETERS = {
    "servo_delay": ("effects.servo_delay.tau_s",),
    "rotor_speed": (),
    "servo_dynamics": (),
}


def flight_excitation(prep: Prepared) -> dict:
    """Ranges of what the flight did on its replayed horizons (readings, 13-frame smoothing)."""
    idx = np.concatenate([np.arange(k0, k0 + prep.n) for k0 in prep.K0])
    Y = prep.Ymeas
    out = {}
    if not prep.attitude_only:
        v = np.gradient(np.column_stack([_smooth(Y[:, j], 13) for j in range(3)]), FRAME_S, axis=0)
        out["speed_max_m_s"] = float(np.max(np.hypot(v[idx, 0], v[idx, 1])))
        h = -Y[idx, 2] - prep.params["ground.cg_height_landed_m"]
        out["height_min_m"], out["height_max_m"] = float(np.min(h)), float(np.max(h))
    yaw = _smooth(Y[:, 5], 13)
    out["yaw_rate_max_rad_s"] = float(np.max(np.abs(np.gradient(yaw, FRAME_S)[idx])))
    st = prep.data.sticks
    rate = np.abs(np.diff(st, axis=0, prepend=st[:1])) / FRAME_S
    out["stick_rate_rms_per_s"] = float(np.sqrt(np.mean(rate[idx][:, [0, 1, 3]] ** 2)))
    out["collective_range"] = [float(np.min(st[idx, 2])), float(np.max(st[idx, 2]))]
    out["collective_rate_rms_per_s"] = float(np.sqrt(np.mean(rate[idx, 2] ** 2)))
    out["cyclic_rms"] = float(np.sqrt(np.mean((st[idx, :2] - st[idx, :2].mean(axis=0)) ** 2)))
    return out


def _flight_phrase(kind: str, fx: dict) -> str:
    if kind == "speed" and "speed_max_m_s" in fx:
        return f"speed never above {fx['speed_max_m_s']:.2g} m/s"
    if kind == "height" and "height_min_m" in fx:
        return f"skid height {fx['height_min_m']:.2g}-{fx['height_max_m']:.2g} m"
    if kind == "yaw_rate":
        return f"yaw rate never above {fx['yaw_rate_max_rad_s']:.2g} rad/s"
    if kind == "stick_rate":
        return f"stick rate {fx['stick_rate_rms_per_s']:.2g} /s RMS"
    if kind == "collective_rate":
        return f"collective stick rate {fx['collective_rate_rms_per_s']:.2g} /s RMS"
    if kind == "collective":
        lo, hi = fx["collective_range"]
        return f"collective stick {lo:.2f}-{hi:.2f}"
    if kind == "cyclic":
        return f"cyclic stick {fx['cyclic_rms']:.2g} RMS"
    return ""


def excitation_report(prep: Prepared, base: ReplayResult, params: Params) -> dict:
    """For each candidate of ``params``: the smallest strength this flight could have detected.

    On the held-out horizons the workflow scores a candidate on, the candidate at the file's values of its
    parameters (those whose null is zero scaled together by a strength s) is replayed from the fitted initial
    states of ``params``; the change of the outputs, in units of the measured noise floor and with the
    initial-state directions projected out (they are refitted, :func:`_vp_solve`), has a norm ``g``. A
    candidate that explains such a change has a held-out z of about ``s g / 2`` and a log-likelihood gain of
    ``(s g)^2 / 2``, so it is named (z above ``t_threshold``, BIC score positive) once
    ``s > s_min = max(2 t, sqrt(bic k ln N)) / g`` (linear in the strength near its null). ``s_min <= 1``:
    the flight shows the effect at the file's strength.
    """
    opt = prep.options
    te = _subset(np.flatnonzero(~prep.train & base.ok), opt.max_eval_horizons)
    fx = flight_excitation(prep)
    out = {"horizons": int(te.size), "flight": fx, "effects": [], "text": [],
           "definition": "smallest strength (parameters whose null is zero scaled together from the file's values) "
                         "at which the candidate would be named on this flight's held-out horizons: "
                         "z = s g / 2 > t_threshold and the BIC score positive, g = norm of the output change at the "
                         "file's strength in noise units, initial states projected out"}
    if te.size < 3:
        return out
    mask = _mask_h(prep, te)
    rb = base.residual(prep)[te]
    sig = np.sqrt(np.nanmean(np.diff(_compress(rb, mask), axis=1) ** 2, axis=(0, 1)) / 2.0)
    sig = np.maximum(sig, 1e-3 * prep.sigma)
    act = prep.active if prep.active is not None else np.ones(6, bool)
    w = np.where(act, 1.0 / sig, 0.0)
    Qs = [np.linalg.qr((base.Sx[j] * w[None, :, None]).reshape(-1, N_RIGID))[0] for j in te]
    Y0 = base.Y[te]
    n_obs = int(mask.sum()) * int(act.sum())
    for cand in candidates(params):
        nominal = np.array([params[k] for k in cand.parameters], float)
        # a strength parameter: its null (the effect vanishes) is zero, at or near the lower bound
        if cand.name in STRENGTH_PARAMETERS:
            scaled = np.array([k in STRENGTH_PARAMETERS[cand.name] for k in cand.parameters], bool)
        else:
            scaled = np.array([(SPECS[k].lo is None or SPECS[k].lo <= 0.01 * abs(v)) and v != 0.0
                               for k, v in zip(cand.parameters, nominal)], bool)
        entry = {"candidate": cand.label, "name": cand.name,
                 "parameters": {k: float(v) for k, v, f in zip(cand.parameters, nominal, scaled) if f}}
        try:
            kp, pc = _model(prep, cand, nominal)
            Y1, ok1 = _sim(pc, kp, base.X0[te], te)
        except (HeliSitlError, FloatingPointError, np.linalg.LinAlgError) as exc:
            entry.update({"gain_norm": None, "strength_min": None, "error": str(exc)})
            out["effects"].append(entry)
            continue
        g2 = 0.0
        for j in range(te.size):
            if not ok1[j] or not np.all(np.isfinite(Y1[j])):
                continue
            d = np.where(mask[j][:, None], (Y1[j] - Y0[j]) * w[None, :], 0.0).reshape(-1)
            d = d - Qs[j] @ (Qs[j].T @ d)
            g2 += float(d @ d)
        g = math.sqrt(g2)
        k = len(cand.parameters) + 1
        need = max(2.0 * opt.t_threshold, math.sqrt(opt.bic_penalty * k * math.log(max(n_obs, 2))))
        s_min = need / g if g > 0 else math.inf
        entry.update({"gain_norm": g, "z_at_file_strength": g / 2.0, "strength_min": s_min,
                      "detectable_at_file_strength": bool(s_min <= 1.0),
                      "minimum": {kk: float(s_min * v) for kk, v in entry["parameters"].items()}
                      if math.isfinite(s_min) else {kk: None for kk in entry["parameters"]}})
        phrase = _flight_phrase(EXCITED_BY.get(cand.name, ""), fx)
        tail = f" ({phrase})" if phrase else ""
        label = cand.name + (f" ({cand.label[len(cand.name) + 2:-1]})" if cand.fixed else "")
        if not math.isfinite(s_min):
            txt = f"{label} cannot show on this flight{tail}"
        elif entry["parameters"]:
            mins = " and ".join(f"{kk.rsplit('.', 1)[1]} > {s_min * v:.2g}" for kk, v in entry["parameters"].items())
            txt = f"{label} would need {mins} to show on this flight{tail}"
        else:
            txt = (f"{label} switched on would " + ("" if s_min <= 1.0 else "not ")
                   + f"show on this flight (z {g / 2.0:.1f}){tail}")
        entry["text"] = txt
        out["effects"].append(entry)
        out["text"].append(txt)
    return out


class _Serial:
    def map(self, fn, *its):
        return map(fn, *its)


# --------------------------------------------------------------------------
# The workflow
# --------------------------------------------------------------------------

@dataclass
class Result:
    named: list            # evaluate_candidate dicts of the named effects, in order
    unexplained: list      # flagged channels / sparse regression after the last named effect
    localisation: dict     # of the given model
    final_localisation: dict
    ranking: list          # per step: candidate scores
    params_out: Params
    sparse: dict | None
    prep: Prepared
    replays: list = field(default_factory=list)
    base_model: dict | None = None   # the mis-specification check of the given model (:func:`base_model_check`)
    excitation: dict | None = None   # what this flight could have shown (:func:`excitation_report`)

    def to_json(self, params_out_path=None) -> dict:
        named = []
        for ev in self.named:
            c = ev["candidate"]
            pars = {k: float(v) for k, v in zip(c.parameters, ev["theta"])}
            pars.update({k: v for k, v in c.fixed})
            unc = {k: float(s) for k, s in zip(c.parameters, ev["std"])}
            named.append({"name": c.name, "parameters": pars, "uncertainty": unc, "score": ev["score"],
                          "t": ev["t"], "horizon_s": ev.get("horizon_s"),
                          "fit_horizon_s": ev.get("fit_horizon_s", ev.get("horizon_s")),
                          "main_channel": ev["main_channel"], "explained": ev["explained"],
                          "description": describe(ev), "channels": _clean(ev["channels"])})
        return {"named_effects": named, "unexplained": _clean(self.unexplained),
                "params_out": None if params_out_path is None else str(params_out_path),
                "verdict": verdict(self),
                "ranking": _clean(self.ranking), "localisation": _clean(self.localisation),
                "final_localisation": _clean(self.final_localisation), "base_model": _clean(self.base_model),
                "attitude_only": bool(self.prep.attitude_only), "excitation": _clean(self.excitation)}


def describe(ev) -> str:
    """``ground effect: strength = 1.08 +- 0.03`` (physical names, units from the key)."""
    c = ev["candidate"]
    parts = [f"{k.rsplit('.', 1)[1]} = {v:.4g} +- {s:.2g}" for k, v, s in zip(c.parameters, ev["theta"], ev["std"])]
    parts += [f"{k.rsplit('.', 1)[1]} = {v}" for k, v in c.fixed]
    return f"{c.name.replace('_', ' ')}: " + (", ".join(parts) if parts else "on")


def verdict(res: Result) -> str:
    tail = (" (attitude-only replay: the log has no position)" if getattr(res.prep, "attitude_only", False) else "")
    bm = res.base_model
    if bm and bm.get("misspecified"):
        return misspecified_text(bm) + tail
    if not res.named and not res.unexplained:
        return "no significant discrepancy" + tail
    parts = [describe(ev) for ev in res.named]
    if res.unexplained:
        parts.append("unexplained residual in " + ", ".join(u["channel"] for u in res.unexplained))
    return "; ".join(parts) + tail


def misspecified_text(bm: dict) -> str:
    """The plain-words verdict of a mis-specified base model (which channels, by how much)."""
    far = [c for c, v in bm["channels"].items() if v is not None and v > bm["threshold"]]
    chans = ", ".join(f"{c} {bm['channels'][c]:.1f}x" for c in far) or "attitude"
    best = bm.get("best_candidate")
    closes = (f"; the best library effect for {bm['worst_channel']} ({best}) still leaves "
              f"{bm['best_candidate_statistic']:.1f}x" if best and bm.get("best_candidate_statistic") is not None
              else f"; no library effect reduces {bm.get('worst_channel', 'it')}")
    return (f"the base model is mis-specified: on {bm['horizon_s']:g} s horizons its attitude error beyond the "
            f"tracker noise is {chans} the noise floor (statistic {bm['statistic']:.2f}, threshold "
            f"{bm['threshold']:g}){closes}; no effect named: the mass, inertias or rotor of the parameter file do not "
            "describe this helicopter (identify them first, e.g. heli-sitl identify)")


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, Candidate):
        return obj.label
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, Params):
        return None
    return obj


ATTITUDE_CHANNELS = ("roll", "pitch", "yaw")


def attitude_gap(channels: dict, key: str | None = None) -> tuple[float, dict]:
    """max over the attitude channels of excess RMS / noise floor, and the per-channel ratios.

    ``channels``: :func:`channel_metrics` output, or ``{c: {"before": m, "after": m}}`` with ``key``.
    """
    ratios = {}
    for c in ATTITUDE_CHANNELS:
        m = channels[c] if key is None else channels[c][key]
        ratios[c] = float(m["excess_rms"] / max(m["noise_rms"], 1e-300))
    return max(ratios.values()), ratios


def base_model_check(passes: list, options: Options) -> dict | None:
    """Is the given model far from the data on an attitude channel that no library effect brings back?

    ``passes``: per horizon length evaluated for the given model, ``(horizon_s, base channel metrics,
    candidate evaluations, best significant evaluation or None)``. Per pass and attitude channel, the gap
    (held-out excess RMS / noise floor, :func:`attitude_gap`) left by the best the library offers for that
    channel: the lower of the base model's and of every candidate's. The statistic is the largest of these
    over roll, pitch and yaw (two missing effects on different channels are each closed by their own
    candidate), on the pass that named an effect or, when none did, the largest over the passes. The model
    is mis-specified when it exceeds ``options.misspec_threshold`` and no candidate reduces that channel's gap
    by ``options.misspec_min_reduction`` or more (a candidate that halves it is progress: two missing effects
    on one channel, each found in its turn).
    """
    thr = float(options.misspec_threshold)
    rows = []
    for h, base_ch, evs, best in passes:
        g_base, ratios = attitude_gap(base_ch)
        remaining = dict(ratios)
        by = {c: None for c in ATTITUDE_CHANNELS}
        for e in evs:
            if not e.get("channels"):
                continue
            _, ra = attitude_gap(e["channels"], "after")
            for c in ATTITUDE_CHANNELS:
                if ra[c] < remaining[c]:
                    remaining[c], by[c] = ra[c], e["candidate"].label
        worst = max(remaining, key=remaining.get)
        reduction = 1.0 - remaining[worst] / ratios[worst] if ratios[worst] > 0 else 0.0
        rows.append({"horizon_s": h, "statistic": remaining[worst], "base_statistic": g_base, "channels": ratios,
                     "remaining": remaining, "worst_channel": worst, "reduction": reduction,
                     "best_candidate": by[worst],
                     "best_candidate_statistic": remaining[worst] if by[worst] else None,
                     "named_here": best is not None})
    if not rows:
        return None
    named = [r for r in rows if r["named_here"]]
    decide = named[-1] if named else max(rows, key=lambda r: r["statistic"])
    mis = decide["statistic"] > thr and decide["reduction"] < options.misspec_min_reduction
    return {**decide, "threshold": thr, "misspecified": bool(mis), "passes": rows,
            "definition": "max over roll, pitch, yaw of the held-out excess RMS / noise floor that the best "
                          "library effect for that channel (or the base model, when lower) leaves; mis-specified "
                          f"above the threshold unless that effect reduces the channel's gap by "
                          f"{100 * options.misspec_min_reduction:.0f} % or more"}


def refine_on_long_horizons(data: FlightData, params: Params, ev: dict, options: Options) -> dict | None:
    """Refit a named candidate's parameters on ``options.long_horizon_s`` horizons, from its fitted values.

    Every horizon's 12 initial states are fitted alongside the effect's parameters; with few frames per horizon
    these incidental parameters bias the effect's estimate by a term of order noise variance / frames per
    horizon (Neyman-Scott). Issue 13: K_g came out 14-19 % low on yaw multisine flights fitted on 1 s horizons
    (the weakly determined initial yaw rate trades against the damping); docs/discrepancy.md, "The K_g bias".
    ``params`` is the model before the naming, ``ev`` the named candidate (:func:`evaluate_candidate`); its
    model is replayed on the training horizons of the long length only. Returns :func:`fit_candidate`'s dict
    plus ``params`` (the model with the refitted values) and ``horizon_s``, or None when the long horizons
    cannot be replayed or the refit is undetermined.
    """
    h = options.long_horizon_s
    named = ev["params"]
    try:
        ph = prepare(data, named, replace(options, horizon_s=h))
        keep = _subset(np.flatnonzero(ph.train), options.max_fit_horizons)
        ph = replace(ph, K0=ph.K0[keep], train=np.ones(keep.size, bool))
        bh = replay(ph, named)
        if int(bh.ok.sum()) < 4:
            return None
        fit = fit_candidate(ph, bh, ev["candidate"])
    except (DiscrepancyError, np.linalg.LinAlgError, FloatingPointError, HeliSitlError):
        return None
    if not (np.all(np.isfinite(fit["std"])) and np.all(np.isfinite(fit["theta"]))):
        return None
    return {**fit, "params": _params_for(params, ev["candidate"], fit["theta"]), "horizon_s": h}


def run(data: FlightData, params: Params, max_effects: int = 3, options: Options | None = None,
        executor=None, progress=None) -> Result:
    """The whole workflow on one flight (steps 1-6); nothing is written here (see :func:`write_outputs`).

    Candidates are first scored on short horizons (``options.horizon_s``), which stay
    robust when the model is far off; only if none is significant there, they are
    scored again on the longer ``options.long_horizon_s`` horizons, where slowly acting
    or subtle effects (a near-constant moment, the collective compliance) are not
    absorbed by the fitted initial states. Each pass has its own significance test.
    """
    opt = options or Options()
    if max_effects < 0:
        raise DiscrepancyError("max_effects must be >= 0")
    ex = executor or _Serial()
    say = progress or (lambda s: None)
    current = params
    prep = prepare(data, current, opt)
    say(f"{prep.K0.size} horizons of {opt.horizon_s:g} s ({int(prep.train.sum())} train, "
        f"{int((~prep.train).sum())} held out)")
    base = replay(prep, current)
    loc0 = localise(prep, base)
    say("flagged channels: " + (", ".join(loc0["flagged"]) or "none"))
    passes = {opt.horizon_s: [prep, base, True]}
    lengths = [opt.horizon_s] + ([opt.long_horizon_s] if opt.long_horizon_s and opt.long_horizon_s > opt.horizon_s
                                 else [])
    named, ranking, replays = [], [], [(prep, base)]

    def state(h):
        """(prep, base) of horizon length h for the current model, built (or rebuilt after a naming) exactly
        as a re-run of the workflow with the updated parameters would: prepared and replayed from scratch
        (model-free initial states, the updated model's own sensitivities). A warm start from the previous
        model's states and sensitivities can stay in that model's basin and leave a residual that a re-run
        does not have (issue 13: "unexplained" yaw of 0.27 rad after a correct motor_torque naming)."""
        if h not in passes or not passes[h][2]:
            try:
                ph = prepare(data, current, replace(opt, horizon_s=h))
            except DiscrepancyError:
                passes.pop(h, None)
                return None
            passes[h] = [ph, replay(ph, current), True]
        return passes[h][0], passes[h][1]

    base_check = None
    for step in range(max_effects):
        cands = candidates(current)
        if not cands:
            break
        sig = []
        checks = []
        for h in lengths:
            st = state(h)
            if st is None:
                continue
            ph, bh = st
            t_need = pass_threshold(opt, len(named))
            first, variants = split_variants(cands)
            evs = list(ex.map(evaluate_candidate, [(ph, bh, c, t_need) for c in first]))
            evs += list(ex.map(evaluate_candidate, [(ph, bh, c, t_need) for c in variants_to_try(evs, variants, opt)]))
            if step == 0:
                base_ch = loc0["channels"] if h == opt.horizon_s else localise(ph, bh)["channels"]
                sig_h = [e for e in evs if e["significant"]]
                checks.append((h, base_ch, evs, max(sig_h, key=lambda e: e["score"]) if sig_h else None))
            ranking.append([{"candidate": e["candidate"].label, "horizon_s": h, "score": e["score"], "t": e.get("t"),
                             "explained": e.get("explained"), "main_channel": e.get("main_channel"),
                             "significant": e["significant"], "parameters_null": e.get("parameters_null", False),
                             "worse_channels": e.get("worse_channels", []),
                             "parameters": {k: float(v) for k, v in
                                            zip(e["candidate"].parameters, e.get("theta", []))}}
                            for e in evs])
            sig = [e for e in evs if e["significant"]]
            if sig:
                for e in sig:
                    e["horizon_s"] = h
                break
        if step == 0:
            base_check = base_model_check(checks, opt)
            if base_check and base_check["misspecified"]:
                say("the base model is mis-specified (attitude gap "
                    f"{base_check['statistic']:.2f} > {base_check['threshold']:g}): no effect named")
                break
        if not sig:
            break
        best = max(sig, key=lambda e: e["score"])
        if len(lengths) > 1 and best["horizon_s"] < lengths[-1] and best["candidate"].parameters:
            ref = refine_on_long_horizons(data, current, best, opt)
            if ref is not None:
                best["pass_fit"] = {"theta": best["theta"], "std": best["std"], "horizon_s": best["horizon_s"]}
                best.update({k: ref[k] for k in ("theta", "std", "std_gauss_newton", "std_sandwich", "params")})
                best["fit_horizon_s"] = ref["horizon_s"]
        if len(lengths) > 1:
            st = state(lengths[-1])
            if st is not None:
                report = compare_models(st[0], st[1], best["params"])
                if report is not None:
                    best["channels_pass"] = best["channels"]
                    best["channels"] = report["channels"]
                    best["report_horizon_s"] = lengths[-1]
                    best["_resid"] = report["_resid"]
        say(describe(best) + f" (score {best['score']:.4g}, z {best['t']:.1f}, {best['horizon_s']:g} s horizons)")
        named.append(best)
        current = best["params"]
        for v in passes.values():
            v[2] = False
        st = state(opt.horizon_s)
        if st is not None:
            prep, base = st
        replays.append((prep, base))
    loc1 = localise(prep, base) if named else loc0
    unexplained, sparse = [], None
    if loc1["flagged"]:
        sparse = sparse_regression(prep, base)
        for c in loc1["flagged"]:
            m = loc1["channels"][c]
            unexplained.append({"channel": c, "excess_rms": m["excess_rms"], "noise_rms": m["noise_rms"],
                                "whiteness_p": m["whiteness_p"],
                                "sparse_terms": [t for t in sparse["terms"] if t["channel"] == c][:5],
                                "equations": [e for e in sparse["equations"] if e.startswith(c + ":")]})
    if base_check is None:   # no candidate was evaluated: the base model's own gap
        base_check = base_model_check([(opt.horizon_s, loc0["channels"], [], None)], opt)
    try:
        excitation = excitation_report(prep, base, current)
    except (HeliSitlError, np.linalg.LinAlgError, FloatingPointError) as exc:
        excitation = {"error": str(exc), "effects": [], "text": []}
    res = Result(named, unexplained, loc0, loc1, ranking, current, sparse, prep, replays, base_check, excitation)
    return res
