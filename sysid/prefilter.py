"""Butterworth pre-filters for identification (paper section 4).

The paper low-passes the data before its least-squares fit, per axis:

========  ==============================  ===============================
axis      input filter                    output filter
========  ==============================  ===============================
roll      --                              1st order, 1.5 Hz  (sec. 4.1)
pitch     --                              1st order, 1.0 Hz  (sec. 4.1)
yaw       --                              5th order, 5 Hz    (sec. 4.2)
heave     3rd order, 5 Hz                 1st order, 10 Hz   (sec. 4.3)
========  ==============================  ===============================

**The choice made here (mode ``"consistent"``, the default).** A filter on
one signal only changes the system being identified: if the output alone
passes through ``F``, the data obey ``y_f = F G u``, and a fit of ``G``'s
structure returns a biased ``G`` (for roll, 1.5 Hz puts a pole at
9.42 rad/s, right next to the roll pole the paper reports, 9.65 rad/s).
Because linear time-invariant filters commute, passing *both* the input and
the output through the same filter leaves the input-output relation exactly
``G`` (``F y = G F u``), while it still removes high-frequency sensor noise
from the equation error of the ARX regression (which is what makes direct
least squares less biased under output noise). So the per-axis filters of
the table are cascaded into one filter ``F = F_in F_out`` and ``F`` is
applied to input *and* output. Mode ``"paper"`` applies each filter only to
the signal the paper names, to reproduce (and measure) the paper's bias;
``tests/sysid/test_prefilter.py`` shows the difference.

The filters are causal (``sosfilt``) and start in steady state at the first
sample of each signal, so a record that begins at a non-zero angle does not
ring.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from sysid.arx import IdentificationError


@dataclass(frozen=True)
class Butter:
    """One low-pass Butterworth filter: ``order`` and cut-off ``cutoff_hz``."""

    order: int
    cutoff_hz: float

    def sos(self, fs_hz: float) -> np.ndarray:
        if self.order < 1:
            raise IdentificationError(f"filter order must be >= 1, got {self.order}")
        if not 0 < self.cutoff_hz < fs_hz / 2:
            raise IdentificationError(
                f"filter cut-off {self.cutoff_hz} Hz must be between 0 and the Nyquist frequency {fs_hz / 2} Hz"
            )
        return signal.butter(int(self.order), self.cutoff_hz, btype="low", fs=fs_hz, output="sos")


@dataclass(frozen=True)
class PrefilterSpec:
    """Per-axis pre-filter: the paper's input and output filters."""

    input: tuple[Butter, ...] = field(default_factory=tuple)
    output: tuple[Butter, ...] = field(default_factory=tuple)


#: The paper's pre-filters (section 4.1-4.3).
PAPER_PREFILTERS: dict[str, PrefilterSpec] = {
    "roll": PrefilterSpec(output=(Butter(1, 1.5),)),
    "pitch": PrefilterSpec(output=(Butter(1, 1.0),)),
    "yaw": PrefilterSpec(output=(Butter(5, 5.0),)),
    "heave": PrefilterSpec(input=(Butter(3, 5.0),), output=(Butter(1, 10.0),)),
}


def _apply(sos_list, x: np.ndarray) -> np.ndarray:
    for sos in sos_list:
        zi = signal.sosfilt_zi(sos) * x[0]
        x, _ = signal.sosfilt(sos, x, zi=zi)
    return x


class Prefilter:
    """Apply a :class:`PrefilterSpec` to an input/output pair.

    Parameters
    ----------
    spec : PrefilterSpec or str
        A spec, or an axis name for the paper's defaults.
    fs_hz : float
        Sample rate, Hz.
    mode : {"consistent", "paper", "none"}
        ``"consistent"``: the cascade of all the spec's filters on both
        signals (unbiased). ``"paper"``: each filter only on the signal the
        paper names. ``"none"``: pass through.
    """

    def __init__(self, spec="roll", fs_hz: float = 50.0, mode: str = "consistent"):
        self.spec = spec
        self.fs_hz = fs_hz
        self.mode = mode

    def _spec(self) -> PrefilterSpec:
        if isinstance(self.spec, PrefilterSpec):
            return self.spec
        try:
            return PAPER_PREFILTERS[self.spec]
        except KeyError:
            raise IdentificationError(f"no default pre-filter for axis {self.spec!r}") from None

    def apply(self, u, y):
        """Return the filtered ``(u_f, y_f)``."""
        u = np.asarray(u, float)
        y = np.asarray(y, float)
        if self.mode == "none":
            return u.copy(), y.copy()
        spec = self._spec()
        sin = [b.sos(self.fs_hz) for b in spec.input]
        sout = [b.sos(self.fs_hz) for b in spec.output]
        if self.mode == "consistent":
            both = sin + sout
            return _apply(both, u), _apply(both, y)
        if self.mode == "paper":
            return _apply(sin, u), _apply(sout, y)
        raise IdentificationError(f"prefilter mode must be consistent|paper|none, got {self.mode!r}")

    def transfer_function(self, which: str = "both"):
        """Continuous-equivalent description is not needed; return the digital (b, a) of one side."""
        spec = self._spec()
        parts = {"input": spec.input, "output": spec.output, "both": spec.input + spec.output}[which]
        b, a = np.array([1.0]), np.array([1.0])
        for f in parts:
            bb, aa = signal.butter(int(f.order), f.cutoff_hz, fs=self.fs_hz)
            b, a = np.convolve(b, bb), np.convolve(a, aa)
        return b, a


def parse_filter(text: str) -> tuple[Butter, ...]:
    """Parse ``"ORDER@HZ[,ORDER@HZ...]"`` (e.g. ``"3@5"``); ``"none"`` gives no filter."""
    text = text.strip().lower()
    if text in ("", "none", "off"):
        return ()
    out = []
    for part in text.split(","):
        try:
            order, hz = part.split("@")
            out.append(Butter(int(order), float(hz)))
        except ValueError:
            raise IdentificationError(f"bad filter {part!r}: expected ORDER@HZ, e.g. 1@1.5") from None
    return tuple(out)
