"""Frequency-domain check of an identified model: empirical frequency response with coherence.

The H1 estimate ``H(f) = P_uy(f) / P_uu(f)`` (Welch cross and auto spectra,
:func:`scipy.signal.csd` / :func:`scipy.signal.welch`) is unbiased by output
noise uncorrelated with the input; the magnitude-squared coherence
``gamma^2 = |P_uy|^2 / (P_uu P_yy)`` says where the measured output is
linearly explained by the input. Comparing the identified model's ``G(j w)``
with ``H`` over the band where ``gamma^2`` is high tells a user over which
band the fit holds.

The output is differenced before the spectra for integrating models (the
response of an integrator keeps growing at low frequency and leaks across the
Welch windows); the model is compared in the same form, ``(1 - z^-1) G``.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from sitl.sensors import FRAME_S
from sysid.d2c import c2d_tf


def empirical_response(u, y, dt_s: float = FRAME_S, nperseg: int = 512, difference: bool = False):
    """``(f_hz, H, coherence)`` from input ``u`` and output ``y`` (H1 estimator, Hann windows, 50 % overlap)."""
    u = np.asarray(u, float) - np.mean(u)
    y = np.asarray(y, float)
    if difference:
        u, y = u[1:] - u[:-1], y[1:] - y[:-1]
    y = y - np.mean(y)
    nperseg = int(min(nperseg, max(16, u.size // 4)))
    fs = 1.0 / dt_s
    f, puy = signal.csd(u, y, fs=fs, nperseg=nperseg)
    _, puu = signal.welch(u, fs=fs, nperseg=nperseg)
    _, pyy = signal.welch(y, fs=fs, nperseg=nperseg)
    with np.errstate(divide="ignore", invalid="ignore"):
        H = puy / puu
        coh = np.abs(puy) ** 2 / (puu * pyy)
    return f, H, np.nan_to_num(coh)


def model_response(num_s, den_s, f_hz, dt_s: float = FRAME_S, delay_samples: int = 0):
    """``G`` of a continuous model at ``f_hz`` as the sampled data see it: ZOH-discretised, with the delay."""
    numd, dend = c2d_tf(num_s, den_s, dt_s)
    z = np.exp(2j * np.pi * np.asarray(f_hz) * dt_s)
    with np.errstate(divide="ignore", invalid="ignore"):  # an integrator is infinite at f = 0
        G = np.polyval(numd, z) / np.polyval(dend, z) * z ** (-delay_samples)
    return G


def check(u, y, num_s, den_s, dt_s: float = FRAME_S, delay_samples: int = 0, coherence_min: float = 0.6,
          integrating: bool = True, nperseg: int = 512) -> dict:
    """Compare model and data in frequency; report the band where the coherence exceeds ``coherence_min``.

    Returns ``band_hz`` (lowest and highest frequency of the longest run of
    coherent bins, or None), and in that band the largest magnitude error (dB)
    and phase error (deg) of the model against the empirical response.
    """
    f, H, coh = empirical_response(u, y, dt_s, nperseg=nperseg, difference=integrating)
    G = model_response(num_s, den_s, f, dt_s, delay_samples)
    # the first bins are leakage from the window's main lobe at DC: skip them
    good = (coh >= coherence_min) & (f >= 1.5 * f[1])
    out = {"coherence_min": coherence_min, "band_hz": None, "max_magnitude_error_db": None,
           "max_phase_error_deg": None, "bins_in_band": 0}
    if not good.any():
        return out
    # the longest contiguous run of coherent bins
    idx = np.flatnonzero(good)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    run = max(runs, key=len)
    sel = run
    mag_err = 20 * np.log10(np.abs(G[sel]) / np.abs(H[sel]))
    ph_err = np.degrees(np.angle(G[sel] / H[sel]))
    out.update({"band_hz": [float(f[sel[0]]), float(f[sel[-1]])], "bins_in_band": int(sel.size),
                "max_magnitude_error_db": float(np.max(np.abs(mag_err))),
                "max_phase_error_deg": float(np.max(np.abs(ph_err))),
                "rms_magnitude_error_db": float(np.sqrt(np.mean(mag_err**2)))})
    return out
