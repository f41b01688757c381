"""Putting a record's signals on one analysis grid: the explicit, documented resampling step.

Rules (``docs/logs.md``, "The grid"):

- **Span**: from the latest first stamp to the earliest last stamp of the non-``hold`` signals (a held
  signal holds past its last sample); the grid starts on a stamp of the *anchor* signal (by default
  the first non-``hold`` one named) so that a signal already at the grid's rate is taken exactly.
- **Per kind** (:data:`flightlog.record.KINDS`): ``hold`` takes the last sample at or before each grid
  point (sticks: zero-order hold, as the vehicle applies them); ``linear`` interpolates; ``angle``
  unwraps, then interpolates; ``nearest`` (on request, for sensors that must not be interpolated)
  takes the sample within ``nearest_tol_s`` of the grid point and marks the point missing otherwise.
- **Anti-alias**: a ``linear``/``angle`` signal sampled faster than 1.5x the grid rate is low-pass
  filtered first (zero-phase Butterworth, order 4, at 0.8x the grid's Nyquist frequency), so that
  decimating 100-400 Hz data onto 50 Hz does not fold noise and vibration into the band. A ``hold``
  signal that fast (a closed loop's 400 Hz actuator commands) takes its mean over each grid interval
  ``[t_k, t_k + dt)``: the command in force, on average, over the step a discrete model applies.
- **Gaps**: an interval between samples longer than 2.5 x the signal's own period (and 2.5 grid
  periods) is a gap, counted and reported. A gap of a non-``hold`` signal longer than ``split_gap_s``
  splits the record: grid points inside it are invalid and the valid points form
  :attr:`Grid.segments`. Shorter gaps are bridged by the signal's rule and reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightlog.record import FlightRecord, LogFormatError, Signal
from sitl.sensors import FRAME_S

#: Gaps longer than this (s) split the record into segments.
SPLIT_GAP_S = 0.5
#: Signals faster than this multiple of the grid rate are low-pass filtered before resampling.
ANTIALIAS_RATIO = 1.5
#: Cut-off of that filter as a fraction of the grid's Nyquist frequency.
ANTIALIAS_CUTOFF = 0.8


@dataclass
class Grid:
    """Signals on one uniform time base.

    Attributes
    ----------
    t_s : ndarray (N,)
        Grid times, s (record clock), uniformly spaced by ``dt_s``.
    values : dict
        ``{name: ndarray (N,)}``; ``nan`` where a ``nearest`` signal has no sample.
    valid : ndarray (N,) of bool
        False at grid points inside a gap that splits the record.
    segments : list of (int, int)
        Index ranges ``[i0, i1)`` of the valid stretches, longest first.
    report : dict
        Per signal: source, rule, native rate, samples, gaps, longest gap, anti-alias cut-off, splits.
    """

    t_s: np.ndarray
    dt_s: float
    values: dict
    valid: np.ndarray
    segments: list
    report: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    def __getitem__(self, name) -> np.ndarray:
        return self.values[name]

    def ok(self, name) -> np.ndarray:
        """Grid points where ``name`` has a value and the record is valid."""
        return self.valid & np.isfinite(self.values[name])

    def slice(self, i0: int, i1: int) -> "Grid":
        sub = {k: v[i0:i1] for k, v in self.values.items()}
        return Grid(self.t_s[i0:i1], self.dt_s, sub, self.valid[i0:i1].copy(), [(0, i1 - i0)], self.report)

    def longest_segment(self) -> "Grid":
        if not self.segments:
            raise LogFormatError("no valid stretch of data on the grid")
        return self.slice(*self.segments[0])

    def gap_summary(self) -> str:
        """One line: how the record was cut (empty if it was not)."""
        if len(self.segments) <= 1:
            return ""
        lens = ", ".join(f"{(i1 - i0) * self.dt_s:.1f}" for i0, i1 in self.segments)
        return f"the record is split by gaps into {len(self.segments)} segments of {lens} s"


def _gaps(t, period, dt_s):
    if t.size < 2:
        return np.zeros(0, int)
    thr = 2.5 * max(period, dt_s)
    return np.flatnonzero(np.diff(t) > thr)


def _antialias(sig: Signal, values, dt_s):
    """Low-pass ``values`` (at ``sig.t_s``) when the signal is much faster than the grid; returns (values, cutoff)."""
    from scipy import signal as sps  # start-up time

    period = sig.median_period_s()
    if not (period > 0 and period * ANTIALIAS_RATIO < dt_s) or sig.n < 30:
        return values, None
    fc = ANTIALIAS_CUTOFF * 0.5 / dt_s
    fs = 1.0 / period
    # resample onto the signal's own uniform rate (stamps jitter), filter forward and back, then back
    tu = sig.t_s[0] + period * np.arange(int(math.floor((sig.t_s[-1] - sig.t_s[0]) / period)) + 1)
    vu = np.interp(tu, sig.t_s, values)
    sos = sps.butter(4, fc, fs=fs, output="sos")
    if vu.size <= 3 * (2 * sos.shape[0] + 1):
        return values, None
    return np.interp(sig.t_s, tu, sps.sosfiltfilt(sos, vu)), fc


def to_grid(rec: FlightRecord, names, dt_s: float = FRAME_S, window_s=None, anchor: str | None = None,
            split_gap_s: float = SPLIT_GAP_S, nearest=(), nearest_tol_s: float = 0.001, optional=()) -> Grid:
    """Resample ``names`` (and any of ``optional`` the record has) onto one grid (module docs).

    Parameters
    ----------
    rec : FlightRecord
    names : sequence of str
        Signals that must be present (:class:`LogFormatError` names a missing one).
    dt_s : float
        Grid period, s.
    window_s : (t0, t1), optional
        Keep only this part of the record (record clock, s).
    anchor : str, optional
        Signal whose stamps the grid starts on; default the first non-``hold`` name.
    split_gap_s : float
        Gaps longer than this split the record.
    nearest : sequence of str
        Signals taken by the ``nearest`` rule (within ``nearest_tol_s``), e.g. an IMU that must not be
        interpolated.
    optional : sequence of str
        Signals added when present; their absence is not an error and they never limit the span.
    """
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0):
        raise LogFormatError(f"grid period must be a positive number of seconds, got {dt_s!r}")
    names = list(names)
    for n in names:
        if n not in rec:
            raise rec[n] if n not in rec.signals else LogFormatError(f"{rec.signals[n].source} has no samples")
    extra = [n for n in optional if n in rec and n not in names]
    sigs = {n: rec[n] for n in names + extra}
    spanning = [s for n, s in sigs.items() if s.kind != "hold" and n in names] or [sigs[n] for n in names]
    t0 = max(float(s.t_s[0]) for s in sigs.values() if s.name in names)
    t1 = min(float(s.t_s[-1]) for s in spanning)
    if window_s is not None:
        w0, w1 = (float(v) for v in window_s)
        if not w1 > w0:
            raise LogFormatError(f"window {w0}..{w1} s is empty")
        if w0 >= t1 or w1 <= t0:
            raise LogFormatError(f"window {w0:g}..{w1:g} s lies outside the data ({t0:.2f}..{t1:.2f} s)")
        t0, t1 = max(t0, w0), min(t1, w1)
    anc = sigs.get(anchor) if anchor else next((s for n, s in sigs.items() if s.kind != "hold" and n in names), None)
    if anc is not None:
        j = np.searchsorted(anc.t_s, t0 - 1e-9)
        if j < anc.n and anc.t_s[j] - t0 < dt_s:
            t0 = float(anc.t_s[j])
    n = int(math.floor((t1 - t0) / dt_s + 1e-9)) + 1
    if n < 2:
        raise LogFormatError(f"the signals {', '.join(names)} do not overlap in time")
    grid = t0 + dt_s * np.arange(n)
    values, report = {}, {}
    valid = np.ones(n, bool)
    for name, s in sigs.items():
        period = s.median_period_s()
        gi = _gaps(s.t_s, period, dt_s)
        glen = np.diff(s.t_s)[gi] if gi.size else np.zeros(0)
        rep = {"source": s.source, "stamps": s.stamp_source, "samples": s.n, "rate_hz": s.rate_hz(),
               "gaps": int(gi.size), "longest_gap_s": float(glen.max()) if glen.size else 0.0,
               "rule": "nearest" if name in nearest else s.kind,
               **{k: v for k, v in s.cleaning.items() if k != "samples"}}
        v = s.values
        if name in nearest:
            j = np.clip(np.searchsorted(s.t_s, grid), 1, max(s.n - 1, 1))
            j = (np.where(np.abs(s.t_s[j - 1] - grid) < np.abs(s.t_s[j] - grid), j - 1, j) if s.n > 1
                 else np.zeros(n, int))
            dist = np.abs(s.t_s[j] - grid)
            out = np.where(dist <= nearest_tol_s, v[j], np.nan)
            rep["missing"] = int(np.isnan(out).sum())
            rep["stamp_offset_ms"] = 1e3 * float(np.median(dist))
        elif s.kind == "hold" and s.n > 1 and period * ANTIALIAS_RATIO < dt_s:
            out = _interval_mean(s.t_s, v, grid, dt_s)
            rep["rule"] = "hold, interval mean"
        elif s.kind == "hold":
            i = np.clip(np.searchsorted(s.t_s, grid + 1e-9, side="right") - 1, 0, s.n - 1)
            out = v[i]
        else:
            if s.kind == "angle":
                v = np.unwrap(v)
            v, fc = _antialias(s, v, dt_s)
            rep["antialias_hz"] = fc
            out = np.interp(grid, s.t_s, v)
        if s.kind != "hold" and name in names:
            splits = [(float(s.t_s[k]), float(s.t_s[k + 1])) for k, L in zip(gi, glen, strict=True) if L > split_gap_s]
            for a, b in splits:
                valid &= ~((grid > a) & (grid < b))
            if splits:
                rep["splits_s"] = splits
        values[name] = np.asarray(out, float)
        report[name] = rep
    segs = true_runs(valid)
    return Grid(grid, float(dt_s), values, valid, segs, report)


def _interval_mean(t_s, v, grid, dt_s):
    """The mean of a zero-order-held signal over each grid interval [t_k, t_k + dt): the command in force,
    on average, over the step a discrete model applies from t_k (exact for an integrating plant, and no
    folding of a fast command's content into the band). Before the first sample the first value holds."""
    area = np.concatenate(([0.0], np.cumsum(v[:-1] * np.diff(t_s))))

    def integral(t):                       # integral of the held signal from t_s[0] to t
        i = np.clip(np.searchsorted(t_s, t, side="right") - 1, 0, t_s.size - 1)
        return area[i] + v[i] * (t - t_s[i])

    return (integral(grid + dt_s) - integral(grid)) / dt_s


def true_runs(mask) -> list:
    """Index ranges ``(start, stop)`` of the runs of True in a boolean mask, longest first (ties: earlier first)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(int))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    runs = list(zip(starts.tolist(), ends.tolist(), strict=True))
    return sorted(runs, key=lambda r: (-(r[1] - r[0]), r[0]))
