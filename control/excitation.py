"""Multisine excitation: the random-phase multisine's design and evaluation, in stick units.

Moved here from :mod:`scenarios.maneuvers` (which imports it back, so its callers are unchanged) so that the
control layer's designed flights (:mod:`control.flightplan`) can use it. Pure functions of time, no I/O;
randomness only from an explicit ``numpy.random.Generator``, so the same seed gives the same signal.

>>> import numpy as np
>>> d = design_multisine(10.0, np.random.default_rng(0), f_min_hz=0.1, f_max_hz=1.0)
>>> d.frequencies_hz.size
10
>>> round(float(np.max(np.abs(multisine(np.arange(5000) * 0.002, 0.1, d)))), 3)
0.1
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sitl.errors import HeliSitlError

#: Default excitation band (Hz) for chirp and multisine. The paper's identified
#: roll, pitch and yaw poles are 9.65, 3.80 and 12.3 rad/s (1.5, 0.6, 2.0 Hz);
#: the band brackets them by a decade below and a factor of ~3 above.
DEFAULT_BAND_HZ = (0.1, 5.0)


def as_time(t):
    """``(t as a float array, True if t was a scalar)``."""
    arr = np.asarray(t, dtype=float)
    return arr, arr.ndim == 0


def finish_signal(values: np.ndarray, scalar: bool):
    """Return a float for a scalar time, else the array (the other half of :func:`as_time`)."""
    return float(values) if scalar else values


def check_signal(amplitude: float, duration_s: float) -> None:
    """Raise :class:`HeliSitlError` unless the amplitude is finite and the duration positive."""
    if not np.isfinite(amplitude):
        raise HeliSitlError(f"manoeuvre amplitude must be finite, got {amplitude!r}")
    if not (np.isfinite(duration_s) and duration_s > 0.0):
        raise HeliSitlError(f"manoeuvre duration_s must be positive, got {duration_s!r}")


def in_window(t: np.ndarray, duration_s: float) -> np.ndarray:
    """True on the half-open interval [0, duration_s)."""
    return (t >= 0.0) & (t < duration_s)


def taper_weights(t: np.ndarray, duration_s: float, taper_s: float) -> np.ndarray:
    """Raised-cosine fade-in and fade-out weights, 1 in the middle."""
    if taper_s <= 0.0:
        return np.ones_like(t)
    taper_s = min(taper_s, 0.5 * duration_s)
    rise = np.clip(t / taper_s, 0.0, 1.0)
    fall = np.clip((duration_s - t) / taper_s, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * np.minimum(rise, fall)))


@dataclass(frozen=True)
class MultisineDesign:
    """Frequencies and phases of a random-phase multisine, normalised to unit peak.

    Attributes
    ----------
    frequencies_hz : ndarray, shape (n,)
        Integer multiples of ``1 / duration_s``, so the signal is periodic over the
        manoeuvre and its spectrum over one period has exactly these lines.
    phases_rad : ndarray, shape (n,)
        Phase of each line.
    peak : float
        Maximum of ``|sum sin(2 pi f_k t + phi_k)|`` over one period (on a fine grid);
        the signal is divided by it so that ``amplitude`` is the peak stick offset.
    crest_factor : float
        Peak over RMS of the unit-amplitude sum: ``peak / sqrt(n / 2)``.
    """

    duration_s: float
    frequencies_hz: np.ndarray = field(repr=False)
    phases_rad: np.ndarray = field(repr=False)
    peak: float
    crest_factor: float


def _unit_multisine(t: np.ndarray, freqs: np.ndarray, phases: np.ndarray) -> np.ndarray:
    flat = t.reshape(-1)
    out = np.zeros_like(flat)
    # Loop over lines, not an outer product: keeps memory at O(len(t)).
    for f, p in zip(freqs, phases, strict=True):
        out += np.sin(2.0 * np.pi * f * flat + p)
    return out.reshape(t.shape)


def design_multisine(
    duration_s: float,
    rng: np.random.Generator,
    f_min_hz: float = DEFAULT_BAND_HZ[0],
    f_max_hz: float = DEFAULT_BAND_HZ[1],
    n_trials: int = 16,
    line_step: int = 1,
) -> MultisineDesign:
    """Draw a random-phase multisine on the harmonics of ``1/duration_s`` in a band.

    Phases are uniform on [0, 2 pi) from ``rng``; of ``n_trials`` independent draws
    the one with the smallest crest factor is kept (a cheap crest-factor
    reduction; ``n_trials=1`` is the plain random-phase multisine).

    Parameters
    ----------
    duration_s : float
        Period and length of the manoeuvre, s.
    rng : numpy.random.Generator
        Source of the phases.
    f_min_hz, f_max_hz : float
        Band; the lines are the harmonics ``k / duration_s`` inside it.
    n_trials : int
        Phase draws to choose from.
    line_step : int
        Use every ``line_step``-th harmonic (2 gives an odd/even split, leaving
        lines free to detect nonlinear distortion).
    """
    if not isinstance(rng, np.random.Generator):
        raise HeliSitlError("design_multisine needs an explicit numpy.random.Generator")
    check_signal(1.0, duration_s)
    f0 = 1.0 / duration_s
    k_lo = max(1, int(np.ceil(f_min_hz / f0 - 1e-9)))
    k_hi = int(np.floor(f_max_hz / f0 + 1e-9))
    ks = np.arange(k_lo, k_hi + 1, max(1, int(line_step)))
    if ks.size == 0:
        raise HeliSitlError(
            f"no harmonic of 1/{duration_s:g} s lies in {f_min_hz:g}..{f_max_hz:g} Hz; lengthen the manoeuvre"
        )
    freqs = ks * f0
    # Grid fine enough to catch the peak: >= 20 points per period of the top line.
    n_grid = int(max(2000, 20 * ks[-1]))
    grid = np.arange(n_grid) * (duration_s / n_grid)
    rms = np.sqrt(ks.size / 2.0)
    best = None
    for _ in range(max(1, int(n_trials))):
        phases = rng.uniform(0.0, 2.0 * np.pi, ks.size)
        peak = float(np.max(np.abs(_unit_multisine(grid, freqs, phases))))
        if best is None or peak < best[1]:
            best = (phases, peak)
    phases, peak = best
    return MultisineDesign(duration_s, freqs, phases, peak, peak / rms)


def multisine(t, amplitude: float, design: MultisineDesign, taper_s: float = 0.0):
    """Evaluate a designed multisine: ``amplitude * sum_k sin(2 pi f_k t + phi_k) / peak``.

    ``amplitude`` is the peak stick offset over the period (to the grid's
    accuracy). Zero outside [0, design.duration_s).
    """
    check_signal(amplitude, design.duration_s)
    t, scalar = as_time(t)
    out = amplitude / design.peak * _unit_multisine(t, design.frequencies_hz, design.phases_rad)
    out = np.where(in_window(t, design.duration_s), out * taper_weights(t, design.duration_s, taper_s), 0.0)
    return finish_signal(out, scalar)
