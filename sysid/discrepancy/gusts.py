"""The gust response on the replay's horizons: what the Dryden gusts of the effect ``wind`` (:mod:`sitl.wind`) do to
the residual the replay leaves, the model that :mod:`sysid.discrepancy.turbulence` fits (docs/discrepancy.md,
"Turbulence").

On each horizon the residual (measured minus replayed outputs, after its 12 initial states are fitted) holds the
tracker noise and the response to the gust velocity ``w(t)`` (NED, m/s) the replay does not have, projected
orthogonally to the horizon's initial-state directions. The gust over a horizon is its mean ``g`` (3) and its change,
on cosines 1..K-1 (DCT-II) per NED component (:func:`gust_basis`). The response to the change is linearised along
the replayed trajectory (:func:`~sysid.discrepancy.kernels.linearize_gust`, the simulator's own gust input) with its
change with the mean gust (translational lift's cross term); the response to the mean is taken to second order from
replays at steady winds (:class:`GustBlocks`, :func:`gust_blocks`). The coefficients' Dryden covariances between
every pair of horizons are :class:`GustCovariances` (:func:`gust_covariances`, from :func:`dryden_correlation`, the
exact autocorrelations of the MIL-F-8785C spectra). Pure numerics on the replay's arrays; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl.params import Params, kernel_vector
from sysid.discrepancy.kernels import linearize_gust, linearize_horizon, propagate_sensitivity, simulate_horizon
from sysid.discrepancy.options import CH_INDEX
from sysid.discrepancy.replay import Prepared, ReplayResult, measured_h, sampled_mask, split_parts, subset
from sysid.discrepancy.statistics import heldout_noise_floor

__all__ = ["BASIS_FUNCTIONS", "GustBlocks", "GustCovariances", "INTENSITIES", "LENGTHS", "MAX_HORIZONS", "PAIRS",
           "QUADRATIC_STEP_M_S", "TURBULENCE_CHANNELS", "dryden_correlation", "gust_basis",
           "gust_blocks", "gust_blocks_at", "gust_covariances", "gust_params", "heading_rad", "turbulence_params"]

#: The fitted intensities (m/s) and the length scales (m, held at the file's) of the effect wind's Dryden gusts.
INTENSITIES = ("effects.wind.sigma_u_m_s", "effects.wind.sigma_v_m_s", "effects.wind.sigma_w_m_s")
LENGTHS = ("effects.wind.length_u_m", "effects.wind.length_v_m", "effects.wind.length_w_m")
#: The channels whose residual the fit uses: all six. A gust pushes the helicopter about (position) and tilts it
#: (speed stability); a steady horizontal acceleration over a horizon is what an initial tilt gives, so without the
#: attitude readings the horizontal gusts' main signature is projected out with the initial states (tried: on the
#: position channels alone the along-wind intensity of a gusty 3 m/s wind came out 0 +- 0.11 m/s for 0.6).
TURBULENCE_CHANNELS = ("x", "y", "heave", "roll", "pitch", "yaw")
#: Cosine functions per NED component and horizon (at most; a sixth of the frames).
BASIS_FUNCTIONS = 6
#: Horizons the fit uses at most (evenly spaced): its covariance couples every pair of them.
MAX_HORIZONS = 24


def dryden_correlation(tau_s, length_m: float, V_m_s: float, lateral: bool) -> np.ndarray:
    """Unit-variance autocorrelation of a Dryden gust component at lags ``tau_s`` (s): ``exp(-|tau| / T)`` along the
    mean wind, ``(1 - |tau| / (2 T)) exp(-|tau| / T)`` across it and down, ``T = length_m / V_m_s`` (the inverse
    Fourier transforms of the MIL-F-8785C spectra of :mod:`sitl.wind`)."""
    a = np.abs(np.asarray(tau_s, float)) / (float(length_m) / float(V_m_s))
    return (1.0 - 0.5 * a) * np.exp(-a) if lateral else np.exp(-a)


def gust_basis(n_frames: int, k: int) -> np.ndarray:
    """Orthonormal DCT-II functions (n_frames, k): column 0 is the constant."""
    t = (np.arange(n_frames) + 0.5) / n_frames
    B = np.cos(np.pi * np.outer(t, np.arange(k)))
    return B / np.linalg.norm(B, axis=0)


def gust_params(params: Params) -> Params:
    """``params`` with the wind effect on (so that the kernel reads the gust input): at a steady wind of zero when it
    was off, which leaves the dynamics unchanged (the air-relative velocity is then the inertial one)."""
    if params.effect_enabled("wind"):
        return params
    return params.with_values({"effects.wind.enabled": True, "effects.wind.north_m_s": 0.0,
                               "effects.wind.east_m_s": 0.0, "effects.wind.down_m_s": 0.0},
                              source="heli-sitl discrepancy: the gust input of a model without wind")


def turbulence_params(params: Params, theta) -> Params:
    """``params`` with the fitted intensities; the wind switched on at a steady zero if it was off."""
    return gust_params(params).with_values({k: float(v) for k, v in zip(INTENSITIES, theta, strict=True)},
                                           source="fitted by heli-sitl discrepancy (turbulence)")


def heading_rad(params: Params) -> float:
    """The direction of the gusts' u axis (from north): the steady wind's, north when there is none (as
    :func:`sitl.wind.dryden_from_params` draws them)."""
    if not params.effect_enabled("wind"):
        return 0.0
    wN, wE = params["effects.wind.north_m_s"], params["effects.wind.east_m_s"]
    return math.atan2(wE, wN) if (wN != 0.0 or wE != 0.0) else 0.0


#: The steady gust (m/s) of the finite differences that give the quadratic response (translational lift).
QUADRATIC_STEP_M_S = 1.0
#: Pairs (a, b) of NED components of the quadratic terms g_a g_b of a horizon's mean gust.
PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
#: Columns per horizon: the fast cosines' coefficients (3 (K - 1)), then the mean gust (3), then its squares (6).


@dataclass
class GustBlocks:
    """The residual of the chosen channels and its gust sensitivities, per horizon, weighted by the noise floor.

    Per horizon j the residual ``z_j`` (the sampled frames of the chosen channels, divided by each channel's floor,
    projected orthogonally to what the initial states do there, so that the noise is ``s^2 P``) has the columns
    ``[F_j, dF_j, U_j]``: ``F_j`` (N_j, 3 (K-1)) the linearised response to the gust's cosines 1..K-1 (its change
    within the horizon, component-major), ``dF_j`` (N_j, 9 (K-1)) its change per m/s of the horizon's mean gust north,
    east and down, ``U_j`` (N_j, 9) the response to the mean gust ``g`` (3, NED) and to its products ``g_a g_b``
    (:data:`PAIRS`: translational lift, which at hover is quadratic in the horizontal gust), from replays at steady
    winds of :data:`QUADRATIC_STEP_M_S`. ``gram[j]`` is ``[F dF U z]' [F dF U z]``; ``n[j]`` the observations less the
    initial states' rank. ``per_channel[c]``: the same Gram matrices of channel c alone, its noise traces and frames
    (for the channel account).
    """

    t_frames_s: np.ndarray      # (H, n_f) times of the frames whose gust the horizon sees
    gram: np.ndarray            # (H, p + 1, p + 1), p = 12 (K - 1) + 9
    n: np.ndarray               # (H,)
    basis: np.ndarray           # (n_f, K)
    heading_rad: float
    lengths_m: np.ndarray       # (3,) u, v, w
    V_m_s: float
    channels: tuple
    per_channel: dict = field(default_factory=dict)   # {c: (gram (H, p+1, p+1), noise trace (H,), frames (H,))}
    horizons: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))   # indices into prep.K0

    @property
    def n_fast(self) -> int:
        """Columns of the fast part: the cosines 1..K-1 of three components, and their change with the mean gust."""
        return 4 * 3 * (self.basis.shape[1] - 1)

    @property
    def n_obs(self) -> int:
        return int(self.n.sum())


def _steady_wind_kps(gp: Params, centre_NE=(0.0, 0.0)) -> list:
    """Kernel vectors at the steady winds of the finite differences around the model's wind plus ``centre_NE``
    (m/s): 0, +-d e_a, d (e_a + e_b)."""
    keys = ("effects.wind.north_m_s", "effects.wind.east_m_s", "effects.wind.down_m_s")
    w0 = np.array([gp[k] for k in keys]) + np.array([centre_NE[0], centre_NE[1], 0.0])
    d = QUADRATIC_STEP_M_S
    pts = [np.zeros(3)] + [s * d * np.eye(3)[a] for a in range(3) for s in (1.0, -1.0)]
    pts += [d * (np.eye(3)[a] + np.eye(3)[b]) for a, b in PAIRS[3:]]
    return [kernel_vector(gp.with_values({k: float(v) for k, v in zip(keys, w0 + p, strict=True)})) for p in pts]


def _steady_columns(Ys: list) -> np.ndarray:
    """(n, 6, 9): the response to a mean gust (central differences) and to its products (second differences)."""
    d = QUADRATIC_STEP_M_S
    Y0 = Ys[0]
    lin = [(Ys[1 + 2 * a] - Ys[2 + 2 * a]) / (2 * d) for a in range(3)]
    quad = [(Ys[1 + 2 * a] - 2 * Y0 + Ys[2 + 2 * a]) / (2 * d * d) for a in range(3)]    # the coefficient of g_a^2
    for i, (a, b) in enumerate(PAIRS[3:]):
        quad.append((Ys[7 + i] - Ys[1 + 2 * a] - Ys[1 + 2 * b] + Y0) / (d * d))           # of g_a g_b
    return np.stack(lin + quad, axis=-1)


def gust_blocks(prep: Prepared, base: ReplayResult, params: Params, idx=None,
                channels: tuple = TURBULENCE_CHANNELS, floor=None, executor=None) -> GustBlocks:
    """The :class:`GustBlocks` of ``base`` (the replay of ``params`` on ``prep``) on horizons ``idx`` (default: the
    horizons that replayed, at most :data:`MAX_HORIZONS`, evenly spaced). ``executor``: the horizons go through its
    ``map`` in parts (:func:`~sysid.discrepancy.replay.split_parts`, from two horizons on: each costs some ten
    replays and eight linearisations; each is computed on its own, so the blocks are the same)."""
    return gust_blocks_at(prep, base, params, ((0.0, 0.0),), idx, channels, floor, executor)[0]


@dataclass(frozen=True, eq=False)
class _Horizons:
    """What every horizon of one :func:`gust_blocks_at` call shares (a job's context)."""

    prep: Prepared
    base: ReplayResult
    kp: np.ndarray
    kps: list
    F: np.ndarray
    resid: np.ndarray
    mask: np.ndarray
    act: np.ndarray
    sel_out: np.ndarray
    floor: np.ndarray
    channels: tuple


def gust_blocks_at(prep: Prepared, base: ReplayResult, params: Params, centres, idx=None,
                   channels: tuple = TURBULENCE_CHANNELS, floor=None, executor=None) -> list:
    """:func:`gust_blocks` with the model's steady wind moved by each of ``centres`` ((north, east) m/s): the
    residual then is the one beyond that wind (its replay's change from the given model's subtracted) and the
    gusts' mean response is expanded around it. Every block shares the given model's projection and noise floor,
    so their likelihoods are of one residual and compare (the steady wind tested against the gusts)."""
    if idx is None:
        idx = subset(np.flatnonzero(base.ok), MAX_HORIZONS)
    idx = np.asarray(idx, np.int64)
    gp = gust_params(params)
    n = prep.n
    nf = n - 1
    K = max(2, min(BASIS_FUNCTIONS, nf // 6))
    Bf = gust_basis(nf, K)
    F = np.zeros((nf, 3, 3 * (K - 1)))
    for c in range(3):
        F[:, c, c * (K - 1):(c + 1) * (K - 1)] = Bf[:, 1:]
    resid = measured_h(prep, idx) - base.Y[idx]
    mask = sampled_mask(prep, idx)
    if floor is None:
        floor = heldout_noise_floor(prep, resid, mask)
    act = (prep.active if prep.active is not None else np.ones(6, bool)) & np.isfinite(floor)
    sel_out = np.array([i in [CH_INDEX[c] for c in channels] for i in range(6)]) & act
    ctx = _Horizons(prep, base, kernel_vector(gp), [_steady_wind_kps(gp, c) for c in centres], F, resid, mask, act,
                    sel_out, floor, tuple(channels))
    jobs = list(enumerate(idx))
    parts = split_parts(len(jobs), executor, min_n=2)
    if parts is None:
        entries = _horizon_part((ctx, jobs))
    else:
        entries = [e for done in executor.map(_horizon_part, [(ctx, [jobs[i] for i in p]) for p in parts])
                   for e in done]
    entries = [e for e in entries if e is not None]
    if not entries:
        raise np.linalg.LinAlgError("no horizon for the turbulence fit")
    keys = ("effects.wind.north_m_s", "effects.wind.east_m_s")
    out = []
    for ic, cen in enumerate(centres):
        wN, wE = (gp[keys[0]] + cen[0], gp[keys[1]] + cen[1]) if gp.effect_enabled("wind") else cen
        head = math.atan2(wE, wN) if (wN != 0.0 or wE != 0.0) else 0.0
        per = {c: tuple(np.array([e[1][ic][c][k] for e in entries]) for k in range(3)) for c in channels}
        out.append(GustBlocks(np.array([e[3] for e in entries]), np.array([e[0][ic] for e in entries]),
                              np.array([e[2] for e in entries]), Bf, head,
                              np.array([gp[k] for k in LENGTHS], float), float(gp["effects.wind.convection_speed_m_s"]),
                              tuple(channels), per, np.array([e[4] for e in entries], np.int64)))
    return out


def _horizon_part(job) -> list:
    """:func:`_horizon_entry` of each ``(jj, j)`` of a part (picklable job: ``(context, [(jj, j), ...])``)."""
    ctx, pairs = job
    return [_horizon_entry(ctx, jj, j) for jj, j in pairs]


def _horizon_entry(ctx: _Horizons, jj: int, j: int):
    """One horizon's share of :func:`gust_blocks_at` (``j`` into ``prep.K0``, ``jj`` into the call's horizons):
    ``(grams per centre, {channel: (gram, noise trace, frames)} per centre, observations, frame times, j)``, or None
    when a replay of it fails or its residual is not finite."""
    prep, base, kp, kps, F = ctx.prep, ctx.base, ctx.kp, ctx.kps, ctx.F
    resid, mask, act, floor = ctx.resid, ctx.mask, ctx.act, ctx.floor
    n = prep.n
    nf = n - 1
    pre = prep.options.pre_roll_frames
    n_lin = max(1, prep.n_sub // 2)
    dt_lin = prep.dt * prep.n_sub / n_lin
    k0 = int(prep.K0[j])
    Y0, X, ok = simulate_horizon(base.X0[j], prep.U, k0, n, kp, prep.dt, prep.n_sub, pre)
    if not ok or not np.all(np.isfinite(resid[jj][mask[jj]][:, act])):
        return None
    Ys, Xs = [], []
    for kpc in kps:
        Yc, Xc = [], []
        for kpi in kpc:
            Y, Xi, oki = simulate_horizon(base.X0[j], prep.U, k0, n, kpi, prep.dt, prep.n_sub, pre)
            Yc.append(Y)
            Xc.append(Xi)
            ok = ok and oki
        Ys.append(Yc)
        Xs.append(Xc)
    if not ok:
        return None
    Phi, _ = linearize_horizon(X, prep.U, k0, kp, dt_lin, n_lin, with_gam=False)
    Gw = linearize_gust(X, prep.U, k0, kp, dt_lin, n_lin)
    Sx, Sf = propagate_sensitivity(Phi, Gw, F)
    # how the response to the gust's change within the horizon changes with the horizon's mean gust (the
    # translational lift's cross term 2 g . dg): central differences of Gw at the steady winds +-d e_a
    d = QUADRATIC_STEP_M_S
    dSf = []
    for a in range(3):
        Gp = linearize_gust(Xs[0][1 + 2 * a], prep.U, k0, kps[0][1 + 2 * a], dt_lin, n_lin)
        Gm = linearize_gust(Xs[0][2 + 2 * a], prep.U, k0, kps[0][2 + 2 * a], dt_lin, n_lin)
        dSf.append(propagate_sensitivity(Phi, (Gp - Gm) / (2 * d), F)[1])
    Sf = np.concatenate([Sf] + dSf, axis=-1)
    # the chosen channels' sampled frames, weighted by the noise floor; projected orthogonally to what the
    # initial states can do on them alone (exact for a nuisance initial state; the noise there is s^2 P)
    rows = mask[jj][:, None] & ctx.sel_out[None, :]                                # (n, 6)
    w = 1.0 / floor
    Q, _ = np.linalg.qr((Sx * w[None, :, None])[rows])
    chan = np.broadcast_to(np.arange(6)[None, :], rows.shape)[rows]
    q_row = np.sum(Q * Q, axis=1)                                              # diag of Q Q'
    grams, per = [], []
    for ic in range(len(kps)):
        cols = np.concatenate([Sf, _steady_columns(Ys[ic])], axis=-1)          # (n, 6, p)
        r_c = resid[jj] - (Ys[ic][0] - Y0)                                     # beyond the centre's wind
        A = np.column_stack([(cols * w[None, :, None])[rows], (r_c * w)[rows]])
        QA = Q.T @ A
        grams.append(A.T @ A - QA.T @ QA)
        PA = _project(Q, A)
        per_c = {}
        for c in ctx.channels:
            r = chan == CH_INDEX[c]
            Ac = PA[r]
            per_c[c] = (Ac.T @ Ac, float(np.sum(1.0 - q_row[r])), int(r.sum()))
        per.append(per_c)
    return grams, per, int(rows.sum()) - Q.shape[1], prep.data.t_s[k0:k0 + nf], j


def _project(Q, v):
    """``v`` orthogonal to the orthonormal columns ``Q``."""
    return v - Q @ (Q.T @ v)




def _axes(heading: float) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])      # columns: u, v, w in NED (sitl.wind)


@dataclass
class GustCovariances:
    """Unit-intensity covariances per gust axis (u, v, w) of one flight's horizons: ``fast`` (3, H, nF, nF) of each
    horizon's cosines 1..K-1 (NED, nF = 3 (K-1)); between every pair of horizons (3, H, H) the correlations of their
    mean gusts (``mean``), of a mean with a first cosine (``mean_cos1``: row the mean's horizon) and of their first
    cosines (``cos1``); ``R`` (3, 3, 3) each axis's outer product in NED."""

    fast: np.ndarray
    mean: np.ndarray
    mean_cos1: np.ndarray
    cos1: np.ndarray
    R: np.ndarray


def gust_covariances(blocks: GustBlocks) -> GustCovariances:
    """The Dryden autocorrelation of every pair of frames, on the cosine functions, rotated from the mean wind's
    axes into NED, at unit intensity (:class:`GustCovariances`)."""
    t = blocks.t_frames_s
    H, K = t.shape[0], blocks.basis.shape[1]
    axes = _axes(blocks.heading_rad)
    Bf = blocks.basis
    nf = Bf.shape[0]
    fast = np.zeros((3, H, 3 * (K - 1), 3 * (K - 1)))
    mean, mc, cc = np.zeros((3, H, H)), np.zeros((3, H, H)), np.zeros((3, H, H))
    lag = t[:, None, :, None] - t[None, :, None, :]                        # (H, H, n_f, n_f)
    R = np.stack([np.outer(axes[:, a], axes[:, a]) for a in range(3)])
    for a in range(3):
        rho = dryden_correlation(lag, blocks.lengths_m[a], blocks.V_m_s, lateral=a > 0)
        same = rho[np.arange(H), np.arange(H)]                              # (H, n_f, n_f)
        cf = np.einsum("fi,jfg,gl->jil", Bf[:, 1:], same, Bf[:, 1:])       # (H, K-1, K-1)
        fast[a] = np.einsum("nq,jil->jniql", R[a], cf).reshape(H, 3 * (K - 1), 3 * (K - 1))
        # the mean gust g = B0' w / sqrt(n_f) and the first cosine's coefficient s = B1' w of two horizons
        mean[a] = np.einsum("f,jkfg,g->jk", Bf[:, 0], rho, Bf[:, 0]) / nf
        mc[a] = np.einsum("f,jkfg,g->jk", Bf[:, 0], rho, Bf[:, 1]) / math.sqrt(nf)
        cc[a] = np.einsum("f,jkfg,g->jk", Bf[:, 1], rho, Bf[:, 1])
    return GustCovariances(fast, mean, mc, cc, R)


#: Slow coefficients per horizon, correlated between horizons: the mean gust (3), its products (6) and the first
#: cosine's coefficients (3: a gust slower than the horizon changes within it mostly as a slope, which neighbouring
#: horizons share; taken as independent between horizons, the lateral intensity's std came out half its spread).
