"""Residual statistics: whiteness (Ljung-Box), per-channel RMS, noise floor and excess, fit %."""

from __future__ import annotations

import math

import numpy as np
from scipy.special import chdtrc  # chi-squared survival function (scipy.stats takes a second to import)

from sysid.discrepancy.options import CH_INDEX, CHANNELS

__all__ = ["channel_metrics", "common_noise_floor", "compress", "heldout_noise_floor", "ljung_box"]


def compress(a: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """Keep the sampled frames of each horizon (h, n, ...) -> (h, m, ...), padded with nan."""
    if mask is None or mask.all():
        return a
    m = int(mask.sum(axis=1).max()) if mask.size else 0
    out = np.full((a.shape[0], m) + a.shape[2:], np.nan)
    for j in range(a.shape[0]):
        v = a[j][mask[j]]
        out[j, :v.shape[0]] = v
    return out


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
    return float(chdtrc(lags, q))


def channel_metrics(resid: np.ndarray, ymeas: np.ndarray, mask: np.ndarray | None = None,
                    floor: np.ndarray | None = None) -> dict:
    """Per channel: RMS, noise floor, excess RMS, fit %, whiteness p (resid, ymeas: (h, n, 6)).

    ``mask`` (h, n): the frames with an attitude sample of the log's own; the statistics use only those
    (the noise floor from differences of consecutive samples, which interpolated frames would bias low).
    ``floor`` (6,): the least noise floor per output (:attr:`Prepared.floor`, an estimator's accuracy).
    """
    resid, ymeas = compress(resid, mask), compress(ymeas, mask)
    out = {}
    n = resid.shape[1]
    if mask is not None and not mask.all():
        n = max(float(mask.sum(axis=1).mean()), 3.0)
    for c in CHANNELS:
        i = CH_INDEX[c]
        r = resid[:, :, i]
        rms = float(np.sqrt(np.nanmean(r * r)))
        noise_var = float(np.nanmean(np.diff(r, axis=1) ** 2) / 2.0)
        if floor is not None:
            noise_var = max(noise_var, float(floor[i]) ** 2)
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


def heldout_noise_floor(prep, r: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """Noise floor per output (6,) of a residual ``r`` (h, n, 6) on the sampled frames ``mask``: from its first
    differences, at least 1e-3 of the nominal tracker noise ``prep.sigma`` and at least ``prep.floor`` (an
    estimator's accuracy, when the log declares one); inf on the channels the log does not measure
    (``prep.active``), so that their weight ``1 / floor`` is zero."""
    sig = np.sqrt(np.nanmean(np.diff(compress(r, mask), axis=1) ** 2, axis=(0, 1)) / 2.0)
    sig = np.maximum(sig, 1e-3 * prep.sigma)
    if prep.floor is not None:
        sig = np.maximum(sig, prep.floor)
    act = prep.active if prep.active is not None else np.ones(6, bool)
    return np.where(act, sig, np.inf)


def common_noise_floor(before: dict, after: dict) -> None:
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
