"""Which log channel is which stick, and how its PWM becomes a normalised stick.

Both are settings, not assumptions:

- :func:`parse_channels` turns ``--channels`` into a :class:`ChannelMap`: four channel numbers
  ``R,P,C,Y`` (roll, pitch, collective, yaw), or a preset name (:data:`PRESETS`).
- :class:`Calibration` holds each channel's min / trim / max and reversal, from the log's own
  parameters where it has them (ArduPilot ``RCn_MIN/MAX/TRIM/REVERSED``, PX4 ``RCn_MIN/MAX/TRIM/REV``),
  else this vehicle's 1000 / 1500 / 2000 us. The normalisation itself is
  :func:`sitl.sticks.normalise_pwm`, the one stick mapping of the project.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightlog.record import LogFormatError, Signal
from sitl.sticks import PWM_MAX_US, PWM_MID_US, PWM_MIN_US, normalise_pwm

AXES = ("roll", "pitch", "collective", "yaw")

#: Channel presets, (roll, pitch, collective, yaw). Mode 1 and Mode 2 name which physical stick
#: carries which function on the transmitter; the receiver's channel order is the same AETR for both,
#: so both map to it (the names are accepted because users think in them).
PRESETS = {
    "heli-sitl": (1, 2, 3, 4),
    "ardupilot": (1, 2, 3, 4),  # RCMAP_ROLL/PITCH/THROTTLE/YAW defaults; TradHeli's collective is "throttle"
    "tradheli": (1, 2, 3, 4),
    "px4": (1, 2, 3, 4),  # RC_MAP_ROLL/PITCH/THROTTLE/YAW of the default airframes
    "aetr": (1, 2, 3, 4),  # Futaba / Hitec order
    "taer": (2, 3, 1, 4),  # JR / Spektrum order
    "mode1": (1, 2, 3, 4),
    "mode2": (1, 2, 3, 4),
}


@dataclass(frozen=True)
class ChannelMap:
    """Channel numbers (1-based) of roll, pitch, collective and yaw."""

    roll: int = 1
    pitch: int = 2
    collective: int = 3
    yaw: int = 4
    origin: str = "default"

    def __post_init__(self):
        chans = (self.roll, self.pitch, self.collective, self.yaw)
        if any(isinstance(c, bool) or not isinstance(c, int) or not 1 <= c <= 18 for c in chans):
            raise LogFormatError(f"channels must be four channel numbers 1..18, got {chans}")
        if len(set(chans)) != 4:
            raise LogFormatError(f"channels must be four different channels, got roll,pitch,collective,yaw = {chans}")

    def channel(self, axis: str) -> int:
        return getattr(self, axis)

    def as_tuple(self) -> tuple[int, int, int, int]:
        return (self.roll, self.pitch, self.collective, self.yaw)

    @classmethod
    def from_params(cls, params, origin="parameter file") -> "ChannelMap":
        return cls(*(int(params[f"sticks.ch_{a}"]) for a in AXES), origin=origin)


def parse_channels(text) -> ChannelMap | None:
    """``None``/"" -> None (the reader decides); ``"R,P,C,Y"`` or a preset name -> :class:`ChannelMap`."""
    if text is None or isinstance(text, ChannelMap):
        return text
    t = str(text).strip().lower()
    if not t:
        return None
    if t in PRESETS:
        return ChannelMap(*PRESETS[t], origin=f"preset {t}")
    try:
        nums = [int(v) for v in t.split(",")]
    except ValueError:
        nums = []
    if len(nums) != 4:
        raise LogFormatError(f"--channels must be R,P,C,Y (four channel numbers, roll pitch collective yaw) or a "
                             f"preset ({', '.join(sorted(PRESETS))}), got {text!r}")
    return ChannelMap(*nums, origin="--channels")


@dataclass
class ChannelCal:
    min_us: float = PWM_MIN_US
    trim_us: float = PWM_MID_US
    max_us: float = PWM_MAX_US
    reversed: bool = False
    source: str = "default 1000/1500/2000 us"


@dataclass
class Calibration:
    """Per-channel calibration; channels not listed use the defaults."""

    channels: dict = field(default_factory=dict)

    def of(self, ch: int) -> ChannelCal:
        return self.channels.get(int(ch), ChannelCal())

    @classmethod
    def from_log_params(cls, params: dict, style: str = "ardupilot") -> "Calibration":
        """From a log's parameters: ArduPilot ``RCn_MIN/MAX/TRIM/REVERSED`` or PX4 ``RCn_MIN/MAX/TRIM/REV``.

        A channel is calibrated only when its min < trim < max (or min < max) make sense; otherwise it keeps
        the defaults and the reason is recorded in its ``source``.
        """
        cal = cls()
        for ch in range(1, 19):
            lo, hi, tr = (params.get(f"RC{ch}_{k}") for k in ("MIN", "MAX", "TRIM"))
            rev = params.get(f"RC{ch}_REVERSED", params.get(f"RC{ch}_REV"))
            if lo is None and hi is None and tr is None and rev is None:
                continue
            c = ChannelCal(source=f"log parameters RC{ch}_*")
            if lo is not None and hi is not None and float(lo) < float(hi):
                c.min_us, c.max_us = float(lo), float(hi)
                c.trim_us = (float(tr) if tr is not None and c.min_us < float(tr) < c.max_us
                             else 0.5 * (c.min_us + c.max_us))
            elif lo is not None or hi is not None:
                c.source = f"RC{ch}_MIN/MAX ({lo}, {hi}) not ordered: default 1000/1500/2000 us"
            if rev is not None:
                # ArduPilot: RCn_REVERSED 0/1; PX4: RCn_REV +1/-1
                c.reversed = (float(rev) < 0) if f"RC{ch}_REV" in params and f"RC{ch}_REVERSED" not in params \
                    else bool(float(rev))
            cal.channels[ch] = c
        return cal

    def describe(self, chmap: ChannelMap) -> dict:
        out = {}
        for axis in AXES:
            c = self.of(chmap.channel(axis))
            out[axis] = {"channel": chmap.channel(axis), "min_us": c.min_us, "trim_us": c.trim_us,
                         "max_us": c.max_us, "reversed": c.reversed, "source": c.source}
        return out


def normalise(axis: str, pwm_us, cal: ChannelCal) -> np.ndarray:
    """One axis's PWM -> normalised stick (-1..1, collective 0..1) through :func:`sitl.sticks.normalise_pwm`."""
    try:
        return normalise_pwm(pwm_us, centred=axis != "collective", min_us=cal.min_us, trim_us=cal.trim_us,
                             max_us=cal.max_us, reversed_=cal.reversed)
    except ValueError as exc:
        raise LogFormatError(f"{axis}: {exc}") from None


#: PWM outside this range is not a stick value: 0 and 65535 mean "released" / "unused" in MAVLink.
PWM_VALID_US = (500.0, 2500.0)


def valid_pwm(pwm) -> np.ndarray:
    p = np.asarray(pwm, float)
    return (p >= PWM_VALID_US[0]) & (p <= PWM_VALID_US[1])


def stick_signals(t_s, pwm_by_channel: dict, chmap: ChannelMap, cal: Calibration, source: str,
                  stamp_source: str) -> list:
    """The four stick :class:`~flightlog.record.Signal` objects from per-channel PWM arrays.

    ``pwm_by_channel``: ``{channel: ndarray us}`` on the stamps ``t_s``; ``source`` a format string
    with ``{ch}`` (``"RC_CHANNELS.chan{ch}_raw"``). Samples outside :data:`PWM_VALID_US` (released,
    unused) are dropped per channel. Raises :class:`LogFormatError` naming a missing channel.
    """
    out = []
    t = np.asarray(t_s, float)
    for axis in AXES:
        ch = chmap.channel(axis)
        if ch not in pwm_by_channel:
            raise LogFormatError(f"{source.format(ch=ch)} is not in the log (the {axis} channel; set --channels "
                                 "R,P,C,Y if the sticks are on other channels)")
        pwm = np.asarray(pwm_by_channel[ch], float)
        ok = valid_pwm(pwm)
        out.append(Signal.from_samples(f"stick_{axis}", t[ok], normalise(axis, pwm[ok], cal.of(ch)),
                                       source.format(ch=ch), stamp_source))
    return out
