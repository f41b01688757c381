"""Excitation manoeuvres for system identification: doublet, 3211, chirp, multisine.

Every manoeuvre is a pure function of time ``t`` (s, measured from the start of
the manoeuvre) returning a stick offset in the normalised stick units of
:meth:`sitl.simulator.Simulator.set_sticks` (roll, pitch and yaw in -1..1,
collective in 0..1, so an offset of 0.1 is a tenth of a full half-throw). Each is
zero before ``t = 0`` and at and after ``t = duration_s``, and accepts a scalar
(returns a float) or an array (returns an array of the same shape).

The offsets are meant to be added to a pilot's sticks (closed loop, so the
helicopter stays in the flight envelope) or to the trim sticks on a stand (open
loop), as the paper's identification sessions did (section 4).

Randomness (the multisine phases) comes only from an explicit
``numpy.random.Generator``; the same seed gives the same signal.

Examples
--------
>>> import numpy as np
>>> float(doublet(0.25, amplitude=0.1, duration_s=1.0))
0.1
>>> float(doublet(0.75, amplitude=0.1, duration_s=1.0))
-0.1
>>> float(signal_3211(3.5, amplitude=0.2, duration_s=7.0))
-0.2
>>> m = make("multisine:heave", duration_s=20.0, rng=np.random.default_rng(1))
>>> m.axis, m.name
('heave', 'multisine')
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

# The multisine and the signal helpers live in the control layer (designed flights use them); imported back here.
from control.excitation import DEFAULT_BAND_HZ, MultisineDesign, design_multisine, multisine
from control.excitation import as_time as _as_time
from control.excitation import check_signal as _check
from control.excitation import finish_signal as _finish
from control.excitation import in_window as _window
from control.excitation import taper_weights as _taper
from sitl.errors import HeliSitlError

__all__ = ["AXES", "DEFAULT_AMPLITUDE", "DEFAULT_BAND_HZ", "DEFAULT_DURATION_S", "NAMES", "Excitation",
           "MultisineDesign", "chirp", "chirp_frequency_hz", "chirp_phase_rad", "design_multisine", "doublet", "make",
           "multisine", "parse_spec", "pulse_train", "signal_3211"]

#: Stick axes a manoeuvre can be applied to; ``heave`` is the collective.
AXES = ("roll", "pitch", "yaw", "heave")

#: Default amplitudes in normalised stick units, per axis. Chosen so that the
#: closed-loop excursions stay within a few degrees and a few tenths of a metre
#: with the virtual pilot flying (see docs/scenarios.md); override per call.
DEFAULT_AMPLITUDE = {"roll": 0.08, "pitch": 0.08, "yaw": 0.15, "heave": 0.04}


def pulse_train(t, amplitude: float, duration_s: float, widths, signs):
    """Piecewise-constant signal of consecutive pulses.

    Parameters
    ----------
    t : float or array_like
        Time since the start, s.
    amplitude : float
        Pulse height, stick units.
    duration_s : float
        Total length, s; the pulses share it in proportion to ``widths``.
    widths : sequence of float
        Relative pulse widths (any positive numbers).
    signs : sequence of float
        Sign (or relative height) of each pulse.

    Returns
    -------
    float or ndarray
        The stick offset at ``t``.
    """
    _check(amplitude, duration_s)
    widths = np.asarray(widths, dtype=float)
    signs = np.asarray(signs, dtype=float)
    if widths.shape != signs.shape or widths.ndim != 1 or np.any(widths <= 0):
        raise HeliSitlError("pulse_train needs equally long 1-D widths (> 0) and signs")
    t, scalar = _as_time(t)
    edges = np.concatenate(([0.0], np.cumsum(widths))) * (duration_s / widths.sum())
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(signs) - 1)
    out = np.where(_window(t, duration_s), amplitude * signs[idx], 0.0)
    return _finish(out, scalar)


def doublet(t, amplitude: float, duration_s: float):
    """Doublet: ``+amplitude`` for the first half of ``duration_s``, ``-amplitude`` for the second.

    Its integral over the manoeuvre is zero, so it leaves the attitude where it
    found it (to first order); its energy is concentrated near ``1/duration_s`` Hz.
    """
    return pulse_train(t, amplitude, duration_s, (1.0, 1.0), (1.0, -1.0))


def signal_3211(t, amplitude: float, duration_s: float):
    """The 3-2-1-1 signal: pulses of 3, 2, 1 and 1 time units with signs +, -, +, -.

    The unit is ``duration_s / 7``. The integral over the manoeuvre is
    ``amplitude * duration_s / 7`` and the integral of the square is
    ``amplitude**2 * duration_s``.
    """
    return pulse_train(t, amplitude, duration_s, (3.0, 2.0, 1.0, 1.0), (1.0, -1.0, 1.0, -1.0))


def chirp_frequency_hz(t, duration_s: float, f_start_hz: float, f_end_hz: float, sweep: str = "linear"):
    """Instantaneous frequency of :func:`chirp` at ``t`` (Hz), the phase rate over 2 pi."""
    t, scalar = _as_time(t)
    tau = np.clip(t, 0.0, duration_s) / duration_s
    if sweep == "linear":
        f = f_start_hz + (f_end_hz - f_start_hz) * tau
    elif sweep == "log":
        f = f_start_hz * (f_end_hz / f_start_hz) ** tau
    else:
        raise HeliSitlError(f"chirp sweep must be 'linear' or 'log', got {sweep!r}")
    return _finish(f, scalar)


def chirp_phase_rad(t, duration_s: float, f_start_hz: float, f_end_hz: float, sweep: str = "linear"):
    """Phase of :func:`chirp` at ``t`` (rad), zero at ``t = 0``."""
    t, scalar = _as_time(t)
    tc = np.clip(t, 0.0, duration_s)
    if sweep == "linear":
        phase = 2.0 * np.pi * (f_start_hz * tc + 0.5 * (f_end_hz - f_start_hz) * tc**2 / duration_s)
    elif sweep == "log":
        k = np.log(f_end_hz / f_start_hz)
        phase = 2.0 * np.pi * f_start_hz * duration_s / k * np.expm1(k * tc / duration_s)
    else:
        raise HeliSitlError(f"chirp sweep must be 'linear' or 'log', got {sweep!r}")
    return _finish(phase, scalar)


def chirp(
    t,
    amplitude: float,
    duration_s: float,
    f_start_hz: float = DEFAULT_BAND_HZ[0],
    f_end_hz: float = DEFAULT_BAND_HZ[1],
    sweep: str = "linear",
    taper_s: float = 0.0,
):
    """Frequency sweep ``amplitude * sin(phase(t))`` from ``f_start_hz`` to ``f_end_hz``.

    Parameters
    ----------
    sweep : {"linear", "log"}
        Linear: ``f(t) = f0 + (f1 - f0) t / T``. Log (exponential): ``f(t) = f0 (f1/f0)^(t/T)``,
        which spends equal time per octave, as pilots' manual sweeps roughly do.
    taper_s : float
        Length of a raised-cosine fade at each end (s), 0 for none.
    """
    _check(amplitude, duration_s)
    if not (f_start_hz > 0.0 and f_end_hz > 0.0):
        raise HeliSitlError("chirp frequencies must be positive")
    t, scalar = _as_time(t)
    out = amplitude * np.sin(chirp_phase_rad(t, duration_s, f_start_hz, f_end_hz, sweep))
    out = np.where(_window(t, duration_s), out * _taper(t, duration_s, taper_s), 0.0)
    return _finish(out, scalar)


# --------------------------------------------------------------------------
# Named manoeuvres on an axis, as the CLI and the scenarios use them.
# --------------------------------------------------------------------------

#: Default durations (s) per manoeuvre kind.
DEFAULT_DURATION_S = {"doublet": 2.0, "3211": 7.0, "chirp": 30.0, "multisine": 30.0}

NAMES = tuple(DEFAULT_DURATION_S)


@dataclass(frozen=True)
class Excitation:
    """A manoeuvre bound to an axis and a start time.

    Call it with the time (s, same clock as ``start_s``) to get the offsets of all
    four sticks as a dict ``{"roll", "pitch", "yaw", "heave"}``; only ``axis`` is
    non-zero.
    """

    name: str
    axis: str
    amplitude: float
    duration_s: float
    start_s: float
    signal: Callable = field(repr=False, compare=False)

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def value(self, t):
        """Offset on ``axis`` at time ``t``."""
        t, scalar = _as_time(t)
        return _finish(np.asarray(self.signal(t - self.start_s)), scalar)

    def __call__(self, t: float) -> dict:
        offsets = dict.fromkeys(AXES, 0.0)
        offsets[self.axis] = float(self.value(t))
        return offsets


def parse_spec(spec: str, default_axis: str = "roll") -> tuple[str, str]:
    """Split ``"NAME[:axis]"`` (e.g. ``"3211:yaw"``) into ``(name, axis)`` and validate both."""
    name, _, axis = spec.partition(":")
    name = name.strip().lower()
    axis = (axis.strip().lower() or default_axis)
    if axis == "collective":
        axis = "heave"
    if name not in NAMES:
        raise HeliSitlError(f"unknown manoeuvre {name!r}; choose from {', '.join(NAMES)}")
    if axis not in AXES:
        raise HeliSitlError(f"unknown axis {axis!r}; choose from {', '.join(AXES)}")
    return name, axis


def make(
    spec: str,
    amplitude: float | None = None,
    duration_s: float | None = None,
    start_s: float = 0.0,
    rng: np.random.Generator | None = None,
    **options,
) -> Excitation:
    """Build an :class:`Excitation` from ``"NAME[:axis]"``.

    Parameters
    ----------
    spec : str
        ``doublet``, ``3211``, ``chirp`` or ``multisine``, optionally ``:roll``,
        ``:pitch``, ``:yaw`` or ``:heave`` (default roll).
    amplitude : float, optional
        Peak stick offset; default :data:`DEFAULT_AMPLITUDE` of the axis.
    duration_s : float, optional
        Default :data:`DEFAULT_DURATION_S` of the manoeuvre.
    start_s : float
        Time at which the manoeuvre begins, on the caller's clock.
    rng : numpy.random.Generator, optional
        Needed by ``multisine`` only.
    **options
        Passed on: ``f_start_hz``, ``f_end_hz``, ``sweep``, ``taper_s`` for chirp;
        ``f_min_hz``, ``f_max_hz``, ``n_trials``, ``line_step``, ``taper_s`` for multisine.
    """
    name, axis = parse_spec(spec)
    amp = DEFAULT_AMPLITUDE[axis] if amplitude is None else float(amplitude)
    dur = DEFAULT_DURATION_S[name] if duration_s is None else float(duration_s)
    _check(amp, dur)
    if name == "doublet":
        signal = lambda t: doublet(t, amp, dur)  # noqa: E731
    elif name == "3211":
        signal = lambda t: signal_3211(t, amp, dur)  # noqa: E731
    elif name == "chirp":
        kw = {k: options[k] for k in ("f_start_hz", "f_end_hz", "sweep", "taper_s") if k in options}
        kw.setdefault("taper_s", min(1.0, 0.1 * dur))
        signal = lambda t: chirp(t, amp, dur, **kw)  # noqa: E731
    else:
        if rng is None:
            raise HeliSitlError("the multisine manoeuvre needs a numpy.random.Generator (rng=...)")
        kw = {k: options[k] for k in ("f_min_hz", "f_max_hz", "n_trials", "line_step") if k in options}
        design = design_multisine(dur, rng, **kw)
        taper = options.get("taper_s", min(1.0, 0.1 * dur))
        signal = lambda t: multisine(t, amp, design, taper_s=taper)  # noqa: E731
    return Excitation(name, axis, amp, dur, float(start_s), signal)
