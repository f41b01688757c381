"""Turbulence as a stochastic candidate: the Dryden gusts of the effect ``wind`` (:mod:`sitl.wind`), fitted from the
covariance (spectrum and cross-spectra) of the replay's residual, not as a deterministic force.

The model (docs/discrepancy.md, "Turbulence"). On each horizon the residual the replay leaves (measured minus replayed
outputs, after its 12 initial states are fitted) holds the tracker noise and the response to the gust velocity
``w(t)`` (NED, m/s) the replay does not have, projected orthogonally to the horizon's initial-state directions (which
the fit absorbs). The gust over a horizon is its mean ``g`` (3) and its change, on cosines 1..K-1 (DCT-II) per NED
component. The response:

* to the change: linearised along the replayed trajectory, the gust held over each frame pushed through the kernel's
  one-frame map (``Gw_k = d x_{k+1} / d w_k``, :func:`~sysid.discrepancy.kernels.linearize_gust`, the simulator's own
  gust input) and the products of ``Phi_k``; and its change with the mean gust (translational lift's cross term
  ``2 g . dw``), from the same linearisation at steady winds of +-1 m/s;
* to the mean: to second order, from replays at steady winds (central and second differences): at hover the thrust
  goes with the horizontal air speed squared, so the gusts' mean square lifts the helicopter as a steady wind would.

The coefficients are Gaussian with the Dryden covariance: along the mean wind (u) ``R_u(tau) = sigma_u^2 exp(-|tau| /
T_u)``, across it and down ``R(tau) = sigma^2 (1 - |tau| / (2 T)) exp(-|tau| / T)``, ``T = L / V`` (Taylor's frozen
turbulence at the file's convection speed): the exact autocorrelations of the MIL-F-8785C spectra of :mod:`sitl.wind`.
The mean gusts are correlated between every pair of horizons (a horizontal gust with ``T_u`` of 8 s is nearly the same
over neighbouring horizons), their products by Isserlis' theorem, with their expectation as the residual's mean. So the
residual stacked over the horizons is Gaussian, ``z ~ N(U E[g g], s^2 P + ...)``, with a covariance that is the gust
spectrum through the helicopter's response: the exact time-domain form of a spectral (Whittle) likelihood, which on
1 s horizons with 12 fitted initial states would take DFT ordinates as independent that are not. The noise floor's
scale ``s`` is fitted beside the three intensities; their uncertainty is the larger of the observed information's and
the likelihood's upward one-sigma half-width. The length scales stay at the file's (the fitted initial states take a
gust's level and slope on each horizon, and a 30 s flight holds few independent gust levels).

The response and the covariances are :mod:`sysid.discrepancy.gusts`; this module is the fit and the evidence.

Evidence: the likelihood ratio over the floor alone against :func:`lr_threshold`. A steady wind is what a slow gust
looks like: :func:`steady_wind_test` compares the wind model's residual with gusts beside it against the given model's
with gusts alone, and :func:`steady_wind_std` gives the wind's std under the gusts (the flight's own average gust is
as uncertain as that). Pure numerics on the replay's arrays; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit
from scipy.optimize import minimize
from scipy.special import chdtri, ndtr

from sitl.params import Params
from sysid.discrepancy.gusts import (  # re-exported: the fit's model
    INTENSITIES,
    LENGTHS,
    MAX_HORIZONS,
    PAIRS,
    TURBULENCE_CHANNELS,
    GustBlocks,
    GustCovariances,
    dryden_correlation,
    gust_basis,
    gust_blocks,
    gust_blocks_at,
    gust_covariances,
    gust_params,
    turbulence_params,
)
from sysid.discrepancy.replay import Prepared, ReplayResult, measured_h, replay, sampled_mask, subset
from sysid.discrepancy.scoring import parameters_null
from sysid.discrepancy.statistics import heldout_noise_floor

__all__ = ["GustBlocks", "GustCovariances", "INTENSITIES", "LENGTHS", "PAIRS", "TURBULENCE_CHANNELS",
           "TURBULENCE_DEFINITION", "TurbulenceFit", "coefficient_layout", "coefficient_moments", "dryden_correlation",
           "final_turbulence", "fit_turbulence", "gust_basis", "gust_blocks", "gust_blocks_at", "gust_covariances",
           "gust_params", "lr_threshold", "steady_wind_std", "steady_wind_test", "turbulence_params",
           "wind_against_gusts", "wind_lr_threshold"]

#: Upper bound of a fitted intensity (m/s).
SIGMA_MAX_M_S = 20.0
#: Bounds of the fitted noise scale s (the residual is whitened at the floor from first differences, so s is near 1;
#: unbounded, a vanishing noise under enormous gusts is where the likelihood's cancellations go wrong).
NOISE_SCALE_SPAN = (0.5, 2.0)

def lr_threshold(t_threshold: float) -> float:
    """The likelihood ratio turbulence must beat: the chi-square(3) quantile at the one-sided normal tail of the
    workflow's z threshold (4: 23.5). The intensities are bounded at zero, so the null distribution is a mixture of
    chi-squares of 0-3 degrees of freedom, below chi-square(3): the threshold is conservative."""
    return float(chdtri(3, ndtr(-t_threshold)))


N_SLOW = 12


def coefficient_layout(blocks: GustBlocks):
    """(fast, slow) column indices of the blocks' Gram matrices: fast = cosines 2..K-1 and every product column,
    slow = the mean gust, its products and the first cosines."""
    K1 = blocks.basis.shape[1] - 1
    nF = 3 * K1
    cos1 = [c * K1 for c in range(3)]
    fast = [i for i in range(4 * nF) if i not in cos1]
    slow = list(range(4 * nF, 4 * nF + 9)) + cos1
    return np.array(fast), np.array(slow)


def _permuted(blocks: GustBlocks, gram: np.ndarray) -> np.ndarray:
    fast, slow = coefficient_layout(blocks)
    idx = np.concatenate([fast, slow, [gram.shape[1] - 1]])
    return gram[:, idx][:, :, idx]


@njit(cache=True, nogil=True)
def _logdet_solve(B, c):
    """ln |det B| and B^-1 c by Gaussian elimination with partial pivoting (``B`` and ``c`` are overwritten).
    Compiled rather than LAPACK: a multi-threaded BLAS on a busy shared machine took 0.16 s for what this does in
    a few ms at these sizes (a few hundred). The rows below the pivot are eliminated two at a time through row
    views, the pivot row's entries read once for both (each entry gets the same operations in the same order as
    one row at a time: the same bits, in 2-3 ms instead of 5-12 ms at 288 on this machine)."""
    n = B.shape[0]
    logdet = 0.0
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(B[i, k]) > abs(B[p, k]):
                p = i
        if p != k:
            for j in range(n):
                B[k, j], B[p, j] = B[p, j], B[k, j]
            c[k], c[p] = c[p], c[k]
        piv = B[k, k]
        logdet += math.log(abs(piv))
        rk = B[k, k + 1:]
        m = rk.size
        i = k + 1
        while i < n:
            f = B[i, k] / piv
            if i + 1 < n:
                g = B[i + 1, k] / piv
                if f != 0.0 and g != 0.0:
                    ri, rg = B[i, k + 1:], B[i + 1, k + 1:]
                    for j in range(m):
                        r = rk[j]
                        ri[j] -= f * r
                        rg[j] -= g * r
                    c[i] -= f * c[k]
                    c[i + 1] -= g * c[k]
                    i += 2
                    continue
            if f != 0.0:   # one row (the last, or a pair with a zero multiplier: that row is left as it is)
                ri = B[i, k + 1:]
                for j in range(m):
                    ri[j] -= f * rk[j]
                c[i] -= f * c[k]
            i += 1
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        acc = c[i]
        for j in range(i + 1, n):
            acc -= B[i, j] * x[j]
        x[i] = acc / B[i, i]
    return logdet, x


def _fast_cov(v, G: GustCovariances, Cm_own) -> np.ndarray:
    """(H, f, f): covariance of each horizon's fast coefficients (:func:`coefficient_layout`): its cosines 2..K-1 and
    the products ``g_b a`` of its mean gust with every cosine (the columns of the response's change with the mean gust),
    ``[[S', 0], [0, C (x) S]]`` (the mean and the cosines taken as uncorrelated). ``Cm_own`` (H, 3, 3): each horizon's
    mean-gust covariance."""
    Sf = np.tensordot(v, G.fast, axes=1)                                     # (H, nF, nF), cosines 1..K-1
    H, nF = Sf.shape[0], Sf.shape[1]
    K1 = nF // 3
    keep = np.array([i for i in range(nF) if i % K1 != 0])
    n0 = keep.size
    out = np.zeros((H, n0 + 3 * nF, n0 + 3 * nF))
    out[:, :n0, :n0] = Sf[:, keep][:, :, keep]
    out[:, n0:, n0:] = np.einsum("jab,jik->jaibk", Cm_own, Sf).reshape(H, 3 * nF, 3 * nF)
    return out


def _pair_cov(C: np.ndarray) -> np.ndarray:
    """(H, H, 6, 6) covariance of the products g_a g_b (:data:`PAIRS`) of zero-mean Gaussian mean gusts with
    cross-covariances ``C`` (H, H, 3, 3) (Isserlis: C_ac C_bd + C_ad C_bc)."""
    a = np.array([p[0] for p in PAIRS])
    b = np.array([p[1] for p in PAIRS])
    return (C[:, :, a[:, None], a[None, :]] * C[:, :, b[:, None], b[None, :]]
            + C[:, :, a[:, None], b[None, :]] * C[:, :, b[:, None], a[None, :]])


def _slow_cov(v, G: GustCovariances) -> np.ndarray:
    """(H, H, 12, 12): covariance of the horizons' slow coefficients at intensities^2 ``v``: the mean gusts, their
    products (Isserlis) and the first cosines, between every pair of horizons."""
    Cm = np.einsum("a,ajk,anq->jknq", v, G.mean, G.R)
    Cmc = np.einsum("a,ajk,anq->jknq", v, G.mean_cos1, G.R)      # Cov(g_j, s_k)
    Ccc = np.einsum("a,ajk,anq->jknq", v, G.cos1, G.R)
    H = Cm.shape[0]
    Ss = np.zeros((H, H, N_SLOW, N_SLOW))
    Ss[:, :, :3, :3] = Cm
    Ss[:, :, 3:9, 3:9] = _pair_cov(Cm)
    Ss[:, :, :3, 9:] = Cmc
    Ss[:, :, 9:, :3] = Cmc.transpose(1, 0, 3, 2)                # Cov(s_j, g_k) = Cov(g_k, s_j)'
    Ss[:, :, 9:, 9:] = Ccc
    return Ss


def _mean_products(Cm_own) -> np.ndarray:
    """(H, 12): the expectation of a horizon's slow coefficients (C_ab for the products of its mean gust, 0 else)."""
    H = Cm_own.shape[0]
    e = np.zeros((H, N_SLOW))
    e[:, 3:9] = np.stack([Cm_own[:, a, b] for a, b in PAIRS], axis=1)
    return e


def coefficient_moments(v, G: GustCovariances):
    """The law of the gust coefficients at intensities^2 ``v`` (m^2/s^2): each horizon's fast covariance (H, f, f),
    the slow ones' covariance between every pair of horizons (H, H, 12, 12) and their mean (H, 12), in the order of
    :func:`coefficient_layout`."""
    Ss = _slow_cov(v, G)
    H = Ss.shape[0]
    own = Ss[np.arange(H), np.arange(H), :3, :3]
    return _fast_cov(v, G, own), Ss, _mean_products(own)


def _loglik(theta, s2, blocks: GustBlocks, G: GustCovariances, with_mean: bool = True, parts: bool = False,
            gram=None):
    """The Gaussian log-likelihood of the stacked residual under noise ``s2`` and Dryden intensities ``theta``.

    Per horizon the covariance is ``s2 I + F Sigma_fast F'`` (the fast coefficients, independent between horizons),
    plus, over all horizons, ``U Sigma_slow U'`` (the slow ones, correlated between horizons); the residual's mean
    is the products' expectation through ``U`` (translational lift from the gusts' mean square). Woodbury twice:
    per horizon over the fast coefficients, then over the slow ones of every horizon. ``gram``: the blocks' Gram
    matrices in the coefficients' order (:func:`_permuted`; made here when not given)."""
    v = np.asarray(theta, float) ** 2
    if gram is None:
        gram = _permuted(blocks, blocks.gram)
    H = gram.shape[0]
    Sf, Ss4, e = coefficient_moments(v, G)
    if not with_mean:
        e = np.zeros_like(e)
    nF, m = Sf.shape[1], N_SLOW
    FF, FU, Fz = gram[:, :nF, :nF], gram[:, :nF, nF:-1], gram[:, :nF, -1]
    UU, Uz, zz = gram[:, nF:-1, nF:-1], gram[:, nF:-1, -1], gram[:, -1, -1]
    # z' = z - U e
    UUe = (UU @ e[:, :, None])[:, :, 0]
    Fz = Fz - (FU @ e[:, :, None])[:, :, 0]
    zz = zz - 2 * np.sum(Uz * e, axis=1) + np.sum(e * UUe, axis=1)
    Uz = Uz - UUe
    # per horizon: D = s2 I + F Sf F'; with A = s2 I + FF Sf: D^-1 x = (x - F Sf A^-1 F' x) / s2
    A = s2 * np.eye(nF)[None] + FF @ Sf
    logdetD = (blocks.n - nF) * math.log(s2) + np.linalg.slogdet(A)[1]
    SA = Sf @ np.linalg.inv(A)                                             # (H, nF, nF)
    SAFz = (SA @ Fz[:, :, None])[:, :, 0]
    FUt = FU.transpose(0, 2, 1)
    zDz = (zz - np.sum(Fz * SAFz, axis=1)) / s2
    UDz = (Uz - (FUt @ SAFz[:, :, None])[:, :, 0]) / s2                    # (H, m)
    UDU = (UU - FUt @ (SA @ FU)) / s2                                      # (H, m, m)
    # over all horizons: C = D + U Ss U'
    Ss = Ss4.transpose(0, 2, 1, 3)                                         # (H, m, H, m)
    B = np.eye(m * H) + (UDU @ Ss.reshape(H, m, m * H)).reshape(m * H, m * H)
    Ss = Ss.reshape(m * H, m * H)
    if parts:
        return {"UDU": UDU, "Ss": Ss, "B": B}
    c = UDz.reshape(-1)
    logdet_B, x = _logdet_solve(np.ascontiguousarray(B), c.copy())
    logdet = float(np.sum(logdetD)) + logdet_B
    quad = float(np.sum(zDz)) - float(c @ (Ss @ x))
    return -0.5 * (logdet + quad)


@dataclass
class TurbulenceFit:
    """The Dryden intensities fitted to a replay's residual, their evidence, and what they account for."""

    theta: np.ndarray                 # (3,) sigma_u, sigma_v, sigma_w (m/s), the gusts' axes (u along the mean wind)
    std: np.ndarray                   # (3,) from the observed information
    noise_scale: float                # s: the fitted noise over the floor estimated from first differences
    loglik: float
    loglik_floor: float               # floor + nothing (s fitted alone)
    lr: float                         # 2 (loglik - loglik_floor)
    lr_required: float
    horizons: int
    observations: int
    lengths_m: np.ndarray
    V_m_s: float
    heading_rad: float
    named: bool = False
    channels: dict = field(default_factory=dict)   # {channel: account}, :meth:`channel_account`
    steady_wind: dict | None = None   # the steady wind tested against the gusts (workflow), when one was fitted
    definition: str = ""
    blocks: GustBlocks | None = None
    covariances: GustCovariances | None = None

    @property
    def significant(self) -> bool:
        """The likelihood ratio beats its threshold and some intensity stands three sigma from zero."""
        return bool(self.lr > self.lr_required and np.any(self.theta > 3.0 * self.std))

    def description(self) -> str:
        parts = [f"{k.rsplit('.', 1)[1]} = {v:.3g} +- {s:.2g}" for k, v, s in zip(INTENSITIES, self.theta, self.std,
                                                                                   strict=True)]
        return "turbulence: " + ", ".join(parts)

    def channel_account(self) -> dict:
        """Per channel: the mean square of its projected residual (noise units), what the floor alone and floor +
        this turbulence predict for it, that prediction's std (of a Gaussian quadratic form, with the mean gusts'
        covariance between horizons), and ``accounted``: measured within the prediction + 3 std."""
        b, G = self.blocks, self.covariances
        out = {}
        if b is None or G is None:
            return out
        v = self.theta ** 2
        s2 = self.noise_scale ** 2
        Sf, Ss, e = coefficient_moments(v, G)
        nF = Sf.shape[1]
        H = b.gram.shape[0]
        own = Ss[np.arange(H), np.arange(H)]
        for c in b.channels:
            gram, tr_n, n_c = b.per_channel[c]
            if not len(n_c) or n_c.sum() == 0:
                continue
            gram = _permuted(b, gram)
            q = float(np.sum(gram[:, -1, -1]))
            MF, MU = gram[:, :nF, :nF], gram[:, nF:-1, nF:-1]
            tF = np.einsum("jab,jba->j", MF, Sf)
            tU = np.einsum("jab,jba->j", MU, own)
            mean_sq = np.einsum("ja,jab,jb->j", e, MU, e)
            mean = s2 * tr_n + tF + tU + mean_sq
            nn = np.maximum(n_c, 1)
            MSf, MSu = MF @ Sf, MU @ own
            var = np.sum(2 * ((s2 * tr_n) ** 2 / nn + 2 * s2 * tr_n / nn * (tF + tU)
                              + np.einsum("jab,jba->j", MSf, MSf) + np.einsum("jab,jba->j", MSu, MSu)))
            for j in range(H):
                for k in range(H):
                    if k != j:
                        var += 2.0 * float(np.trace(Ss[j, k] @ MU[k] @ Ss[k, j] @ MU[j]))
            N = float(n_c.sum())
            out[c] = {"measured_ms": q / N, "floor_ms": float(s2 * tr_n.sum()) / N,
                      "predicted_ms": float(mean.sum()) / N, "predicted_std_ms": math.sqrt(max(var, 0.0)) / N,
                      "accounted": bool(q <= mean.sum() + 3.0 * math.sqrt(max(var, 0.0)))}
        return out

    def to_dict(self) -> dict:
        return {"named": bool(self.named), "effect": "wind",
                "parameters": {k: float(v) for k, v in zip(INTENSITIES, self.theta, strict=True)},
                "uncertainty": {k: float(s) for k, s in zip(INTENSITIES, self.std, strict=True)},
                "length_scales_m": {k: float(v) for k, v in zip(LENGTHS, self.lengths_m, strict=True)},
                "convection_speed_m_s": self.V_m_s, "heading_deg": math.degrees(self.heading_rad),
                "noise_scale": self.noise_scale, "likelihood_ratio": self.lr,
                "likelihood_ratio_required": self.lr_required, "significant": self.significant,
                "horizons": self.horizons, "observations": self.observations, "channels": self.channels,
                "steady_wind": self.steady_wind, "description": self.description(), "definition": self.definition}


TURBULENCE_DEFINITION = (
    "Dryden gusts (the effect wind's sigma_u, sigma_v, sigma_w; u along the steady wind, north without one; length "
    "scales and convection speed the file's) through the replay's response, projected orthogonally to each horizon's "
    "initial states, on the residual of every channel: the gust's change within a horizon linearised, its mean over "
    "the horizon to second order (translational lift), the mean gusts correlated between horizons; a Gaussian "
    "likelihood with the noise floor's scale fitted. Named when the likelihood ratio over the floor alone exceeds "
    "likelihood_ratio_required and some intensity stands three sigma from zero")


def _evaluations(f, points, executor) -> list:
    """``f`` at each of ``points``, in order: through ``executor``'s ``map`` when given (the workflow's workers, idle
    while its own thread fits the gusts), else one after the other."""
    return list((executor.map if executor is not None else map)(f, points))


def fit_turbulence(blocks: GustBlocks, t_threshold: float = 4.0, G: GustCovariances | None = None,
                   start=None, executor=None, uncertainty: bool = True) -> TurbulenceFit:
    """Maximum likelihood of the intensities (and the noise scale) on ``blocks``; the evidence against the floor
    alone. ``G``: :func:`gust_covariances` of ``blocks`` (computed when not given); ``start``: intensities to start
    from besides the defaults. ``executor``: the likelihoods that do not depend on each other (the starts, the
    gradient's and the Hessian's differences, the three half-widths) go through its ``map``; each is computed on its
    own, so the fit is the same. ``uncertainty``: False leaves ``std`` NaN (the Hessian and the half-widths, a
    quarter of the likelihoods, not computed: a fit whose value and likelihood alone are used)."""
    if G is None:
        G = gust_covariances(blocks)
    zz = float(np.sum(blocks.gram[:, -1, -1]))
    N = blocks.n_obs
    s2_0 = zz / N
    l0 = -0.5 * (N * math.log(s2_0) + N)
    gram = _permuted(blocks, blocks.gram)
    seen = {}   # the likelihood at each point evaluated (the optimiser, the Hessian and the half-widths share some)

    def nll(x):
        key = np.asarray(x, float).tobytes()
        if key not in seen:
            seen[key] = -_loglik(np.abs(x[:3]), math.exp(x[3]), blocks, G, gram=gram)
        return seen[key]

    def nll_log(y):   # the intensities by their logarithms: the likelihood spans decades (a calm flight's is at 0)
        return nll(np.concatenate([np.exp(y[:3]), y[3:]]))

    # starts: the best of a few isotropic scales (and ``start``), then quasi-Newton (L-BFGS-B) in log space
    shape = np.array([1.0, 1.0, 0.5])
    cands = [shape * k for k in (0.03, 0.3, 1.0, 3.0)] + ([np.maximum(np.asarray(start, float), 1e-3)]
                                                          if start is not None else [])
    y0s = [np.concatenate([np.log(c), [0.0]]) for c in cands]
    at = _evaluations(nll_log, y0s, executor)
    y0 = y0s[min(range(len(y0s)), key=at.__getitem__)]   # the first of the lowest, as min(y0s, key=nll_log)
    lo = math.log(1e-2)   # 1 cm/s: no gust of note; a lower bound far below takes many flat iterations
    opts = {"ftol": 1e-9, "gtol": 1e-3} | ({"workers": executor.map} if executor is not None else {})
    r = minimize(nll_log, y0, method="L-BFGS-B",
                 bounds=[(lo, math.log(SIGMA_MAX_M_S))] * 3 + [(math.log(NOISE_SCALE_SPAN[0] ** 2),
                                                                  math.log(NOISE_SCALE_SPAN[1] ** 2))],
                 options=opts)
    x = np.concatenate([np.exp(r.x[:3]), r.x[3:]])
    x[:3] = np.where(r.x[:3] <= lo + 1e-6, 0.0, x[:3])   # at the lower bound: no turbulence on that axis
    best = r
    best.fun = nll(x)
    if not uncertainty:
        std = np.full(3, np.nan)
    else:
        try:
            cov = np.linalg.inv(_hessian(nll, x, executor=executor))
            dg = np.diag(cov)[:3]
            std = np.where(dg > 0, np.sqrt(np.abs(dg)), np.inf)
        except np.linalg.LinAlgError:
            std = np.full(3, np.inf)
        # the likelihood in an intensity is far from quadratic near zero (it goes with its square): at least the
        # upward half-width of its one-sigma interval (a fall of 1/2) with the others held
        std = np.maximum(std, _evaluations(lambda i: _upward_half_width(nll, x, i, float(best.fun)), range(3),
                                           executor))
    l1 = -float(best.fun)
    return TurbulenceFit(theta=np.abs(x[:3]), std=std, noise_scale=math.exp(0.5 * x[3]), loglik=l1, loglik_floor=l0,
                         lr=2.0 * (l1 - l0), lr_required=lr_threshold(t_threshold), horizons=int(blocks.gram.shape[0]),
                         observations=N, lengths_m=blocks.lengths_m, V_m_s=blocks.V_m_s,
                         heading_rad=blocks.heading_rad, definition=TURBULENCE_DEFINITION, blocks=blocks, covariances=G)


def _upward_half_width(f, x, i, f_min, drop=0.5) -> float:
    """How far parameter ``i`` goes up from ``x`` before ``f`` rises by ``drop`` (bisection; inf beyond
    :data:`SIGMA_MAX_M_S`)."""
    def rise(d):
        y = x.copy()
        y[i] += d
        return f(y) - f_min - drop
    lo, hi = 0.0, max(0.05, 0.25 * abs(x[i]))
    while rise(hi) < 0.0:
        lo, hi = hi, 2.0 * hi
        if hi > SIGMA_MAX_M_S:
            return math.inf
    for _ in range(5):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rise(mid) < 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


def _hessian(f, x, rel=1e-2, executor=None):
    """Central-difference Hessian of ``f`` at ``x`` (steps ``rel`` x max(|x|, 0.1)); the likelihood depends on the
    intensities through their squares, so it is smooth through zero (``f`` takes their absolute values). The
    points are evaluated through ``executor`` when given (:func:`_evaluations`)."""
    n = x.size
    h = rel * np.maximum(np.abs(x), 0.1)
    H = np.zeros((n, n))
    E = np.eye(n)
    pts = [x]
    for i in range(n):
        pts += [x + h[i] * E[i], x - h[i] * E[i]]
        for j in range(i + 1, n):
            pts += [x + h[i] * E[i] + h[j] * E[j], x + h[i] * E[i] - h[j] * E[j], x - h[i] * E[i] + h[j] * E[j],
                    x - h[i] * E[i] - h[j] * E[j]]
    vals = iter(_evaluations(f, pts, executor))
    f0 = next(vals)
    for i in range(n):
        fp, fm = next(vals), next(vals)
        H[i, i] = (fp - 2 * f0 + fm) / h[i] ** 2
        for j in range(i + 1, n):
            fpp, fpm, fmp, fmm = next(vals), next(vals), next(vals), next(vals)
            H[i, j] = H[j, i] = (fpp - fpm - fmp + fmm) / (4 * h[i] * h[j])
    return H


def steady_wind_std(fit: TurbulenceFit, theta=None) -> np.ndarray:
    """(2,) the std (m/s, north and east) of a steady wind fitted to this flight under the fitted gusts and noise:
    the generalised least-squares std of one constant gust common to every horizon, ``(J' C^-1 J)^-1/2``, with
    ``J`` the residual's response to a steady north and east wind and ``C`` the residual's covariance (noise and
    gusts, the mean gusts correlated between horizons). A steady wind is a constant gust; under gusts its estimate
    is the flight's own average gust, as uncertain as this (by Woodbury,
    ``J'D^-1J - J'D^-1U Ss (I + U'D^-1U Ss)^-1 U'D^-1J``, ``J`` the first two of each horizon's slow columns).
    ``theta``: other intensities (zero: the std from the noise alone)."""
    pr = _loglik(fit.theta if theta is None else theta, fit.noise_scale ** 2, fit.blocks, fit.covariances, parts=True)
    UDU, Ss, B = pr["UDU"], pr["Ss"], pr["B"]
    H = UDU.shape[0]
    X = UDU[:, :, :2].reshape(N_SLOW * H, 2)
    info = UDU[:, :2, :2].sum(axis=0) - X.T @ (Ss @ np.column_stack([_logdet_solve(B.copy(), X[:, i].copy())[1]
                                                                      for i in range(2)]))
    info = 0.5 * (info + info.T)
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return np.full(2, np.inf)
    return np.sqrt(np.where(np.diag(cov) > 0, np.diag(cov), np.inf))


def wind_lr_threshold(t_threshold: float) -> float:
    """The likelihood ratio a steady wind must beat over the gusts alone: chi-square(2) (north, east) at the
    one-sided normal tail of the workflow's z threshold (4: 20.7)."""
    return float(chdtri(2, ndtr(-t_threshold)))


def steady_wind_test(prep: Prepared, base: ReplayResult, params: Params, wind_params: Params,
                     t_threshold: float = 4.0, idx=None, executor=None) -> dict:
    """A steady wind (``wind_params``: the model with the candidate's fitted wind) tested against turbulence: the
    likelihood of the given model's residual (``base``) with the gusts alone (their intensities fitted), and of the
    wind model's residual (replayed here, its own initial states) with the gusts beside it (fitted again), on the
    same horizons and noise floor. The wind is explained by the gusts unless the likelihood ratio beats
    :func:`wind_lr_threshold`; ``std_m_s`` is the wind's std under the gusts beside it (:func:`steady_wind_std`).
    ``fits``: the two :class:`TurbulenceFit`, the gusts alone without their uncertainty (``std`` NaN: only their
    value and likelihood are used). ``executor``: the replay's and the fits' (:func:`fit_turbulence`)."""
    if idx is None:
        idx = subset(np.flatnonzero(base.ok), MAX_HORIZONS)
    idx = np.asarray(idx, np.int64)
    floor = heldout_noise_floor(prep, measured_h(prep, idx) - base.Y[idx], sampled_mask(prep, idx))
    for _ in range(2):
        sub = replace(prep, K0=prep.K0[idx], train=prep.train[idx])
        rep_w = replay(sub, wind_params, executor=executor)
        bw = gust_blocks(sub, rep_w, wind_params, np.flatnonzero(rep_w.ok), floor=floor, executor=executor)
        b0 = gust_blocks(prep, base, params, idx[bw.horizons], floor=floor, executor=executor)
        if b0.horizons.size == bw.horizons.size:
            break
        idx = b0.horizons
    f0 = fit_turbulence(b0, t_threshold, executor=executor, uncertainty=False)
    fw = fit_turbulence(bw, t_threshold, start=f0.theta, executor=executor)
    lr = 2.0 * (fw.loglik - f0.loglik)
    need = wind_lr_threshold(t_threshold)
    wind = [wind_params["effects.wind.north_m_s"], wind_params["effects.wind.east_m_s"]]
    std_g, std_0 = steady_wind_std(fw), steady_wind_std(fw, np.zeros(3))
    # what the gusts add to a steady wind's variance beyond the noise (the fit's own std holds the noise's share)
    spread = np.sqrt(np.maximum(std_g ** 2 - std_0 ** 2, 0.0))
    return {"wind_m_s": [float(v) for v in wind], "std_m_s": [float(v) for v in std_g],
            "std_noise_m_s": [float(v) for v in std_0], "std_gusts_m_s": [float(v) for v in spread],
            "loglik_gusts": f0.loglik, "loglik_wind_and_gusts": fw.loglik, "likelihood_ratio": float(lr),
            "likelihood_ratio_required": need, "explained_by_turbulence": bool(lr <= need),
            "turbulence_alone": [float(v) for v in f0.theta], "turbulence_beside_wind": [float(v) for v in fw.theta],
            "horizons": int(b0.horizons.size), "fits": (f0, fw)}


def wind_against_gusts(prep: Prepared, base: ReplayResult, params: Params, ev, ref, options, executor=None) -> dict:
    """The steady wind the workflow would name (``ev``, refitted as ``ref`` or None) tested against turbulence on its
    pass's replay of the given model (:func:`steady_wind_test`). ``std_with_gusts``: the wind's std with the gusts'
    spread added in quadrature to the fit's own; ``null``: the gusts explain the residual as well, or the wind is
    within ``options.null_sigma`` of that std from calm (docs/discrepancy.md, "Turbulence")."""
    fit = ref if ref is not None else ev
    wind_params = fit.params
    test = steady_wind_test(prep, base, params, wind_params, options.t_threshold, executor=executor)
    f0, fw = test.pop("fits")
    test["_beside"] = (wind_params, prep.n, fw)   # for final_turbulence: the gusts beside this wind (not JSON)
    std = np.hypot(np.asarray(fit.std, float), np.asarray(test["std_gusts_m_s"], float))
    test["std_with_gusts"] = [float(v) for v in std]
    test["null"] = bool(test["explained_by_turbulence"] or parameters_null(fit.theta, std, options.null_sigma))
    return test


def final_turbulence(prep: Prepared, base: ReplayResult, params: Params, flagged, options,
                     wind_tests=(), executor=None) -> TurbulenceFit | None:
    """The turbulence of the final model's first pass, or None when no position channel is flagged and no steady
    wind was tested (nothing for gusts to explain) or the log has no position. Named when significant
    (:attr:`TurbulenceFit.significant`); ``channels`` says which channels it accounts for. ``executor``: the
    fit's (:func:`fit_turbulence`)."""
    if prep.attitude_only or not (set(flagged) & {"x", "y", "heave"} or wind_tests):
        return None
    beside = [t["_beside"] for t in wind_tests if "_beside" in t]
    for t in wind_tests:
        t.pop("_beside", None)
    # the last named effect was a wind tested against the gusts on this horizon length: the gusts beside it were
    # fitted to this model's own replay there (on the test's horizons); else fitted here
    reuse = [fw for w, n, fw in beside if w is params and n == prep.n]
    fit = reuse[-1] if reuse else fit_turbulence(gust_blocks(prep, base, params, executor=executor),
                                                 options.t_threshold, executor=executor)
    fit.named = fit.significant
    fit.channels = fit.channel_account()
    fit.steady_wind = list(wind_tests) or None
    return fit
