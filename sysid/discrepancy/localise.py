"""Step 2, localisation: the residual per channel, time window and frequency band, its correlation with the
sticks, and the channels flagged."""

from __future__ import annotations

import math

import numpy as np

from sysid.discrepancy.data import FRAME_S
from sysid.discrepancy.options import CH_INDEX, CHANNELS, Options
from sysid.discrepancy.replay import Prepared, ReplayResult, active_channels, measured_h, sampled_mask
from sysid.discrepancy.results import Localisation
from sysid.discrepancy.statistics import channel_metrics, compress

__all__ = ["BANDS_HZ", "is_flagged", "localise"]


BANDS_HZ = ((0.0, 1.0), (1.0, 3.0), (3.0, 8.0), (8.0, 25.0))


def localise(prep: Prepared, rep: ReplayResult) -> Localisation:
    """Step 2: residual per channel, window and band; correlation with inputs."""
    ok = rep.ok
    resid = rep.residual(prep)[ok]
    ym = measured_h(prep)[ok]
    mask = sampled_mask(prep)[ok]
    per_channel = channel_metrics(resid, ym, mask, prep.floor)
    # per time window (horizon): excess over the noise floor, top windows per channel
    windows = {}
    t0 = prep.data.t_s[prep.K0[ok]]
    for c in CHANNELS:
        i = CH_INDEX[c]
        nv = per_channel[c]["noise_rms"] ** 2
        ex = np.sqrt(np.maximum(np.nanmean(compress(resid[:, :, i], mask) ** 2, axis=1) - nv, 0.0))
        top = np.argsort(-ex)[:5]
        windows[c] = [{"t_start_s": float(t0[j]), "t_end_s": float(t0[j] + prep.n * FRAME_S),
                       "excess_rms": float(ex[j])} for j in top]
    # per frequency band: residual power relative to a white floor at the noise level
    freqs = np.fft.rfftfreq(prep.n, FRAME_S)
    bands = {}
    for c in CHANNELS:
        i = CH_INDEX[c]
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
        i = CH_INDEX[c]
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
    flagged = [c for c in active_channels(prep) if is_flagged(per_channel[c], prep.options)]
    return Localisation(per_channel, windows, bands, inputs, flagged, int(ok.sum()), prep.n * FRAME_S,
                        attitude_only=bool(prep.attitude_only),
                        unmeasured_channels=([c for c in CHANNELS if c not in active_channels(prep)]
                                             if prep.attitude_only else None))


def is_flagged(m: dict, opt: Options) -> bool:
    return m["excess_rms"] > opt.flag_excess_ratio * m["noise_rms"] and m["whiteness_p"] < opt.flag_p_value
