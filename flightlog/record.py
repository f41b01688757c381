"""The flight record: one struct of arrays for every log format.

A :class:`FlightRecord` holds named :class:`Signal` objects, each with its unit,
its source (``MESSAGE.field`` or ``topic.field``) and its own, native
timestamps. Nothing is resampled here: putting signals on an analysis grid is
the explicit step :func:`flightlog.grid.to_grid`.

Every reader produces the same canonical signal names (:data:`SIGNALS`), on one
clock per record: seconds of the vehicle's clock (its boot time where the log
carries it).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from sitl.errors import HeliSitlError


class LogFormatError(HeliSitlError):
    """A log cannot be read, or lacks what was asked of it (the message says what and where)."""


#: How a signal is put on a grid: ``hold`` (zero-order: sticks, switches), ``linear`` (interpolated),
#: ``angle`` (unwrapped, then interpolated: yaw).
KINDS = ("hold", "linear", "angle")

#: The canonical signals: name -> (unit, kind, meaning). Frames: B body (x forward, y right, z down),
#: I local NED about the first position fix.
SIGNALS = {
    "stick_roll": ("1", "hold", "roll stick, -1..1, +1 = right"),
    "stick_pitch": ("1", "hold", "pitch stick, -1..1, +1 = back (nose up)"),
    "stick_collective": ("1", "hold", "collective stick, 0..1"),
    "stick_yaw": ("1", "hold", "yaw stick, -1..1, +1 = nose right"),
    "armed": ("bool", "hold", "motor armed (rotor running)"),
    "roll_rad": ("rad", "linear", "Euler roll angle"),
    "pitch_rad": ("rad", "linear", "Euler pitch angle"),
    "yaw_rad": ("rad", "angle", "Euler yaw angle (wrapped in the log, unwrapped on the grid)"),
    "p_B_rad_s": ("rad/s", "linear", "body roll rate"),
    "q_B_rad_s": ("rad/s", "linear", "body pitch rate"),
    "r_B_rad_s": ("rad/s", "linear", "body yaw rate"),
    "x_I_m": ("m", "linear", "north position"),
    "y_I_m": ("m", "linear", "east position"),
    "z_I_m": ("m", "linear", "down position"),
    "accel_x_B_m_s2": ("m/s^2", "linear", "IMU specific force, body x"),
    "accel_y_B_m_s2": ("m/s^2", "linear", "IMU specific force, body y"),
    "accel_z_B_m_s2": ("m/s^2", "linear", "IMU specific force, body z (about -9.81 at rest)"),
    "gyro_x_B_rad_s": ("rad/s", "linear", "IMU angular rate, body x"),
    "gyro_y_B_rad_s": ("rad/s", "linear", "IMU angular rate, body y"),
    "gyro_z_B_rad_s": ("rad/s", "linear", "IMU angular rate, body z"),
}

STICKS = ("stick_roll", "stick_pitch", "stick_collective", "stick_yaw")
EULER = ("roll_rad", "pitch_rad", "yaw_rad")
RATES = ("p_B_rad_s", "q_B_rad_s", "r_B_rad_s")
POSITION = ("x_I_m", "y_I_m", "z_I_m")
ACCEL = ("accel_x_B_m_s2", "accel_y_B_m_s2", "accel_z_B_m_s2")
GYRO = ("gyro_x_B_rad_s", "gyro_y_B_rad_s", "gyro_z_B_rad_s")


@dataclass
class Signal:
    """One signal at its native stamps.

    Attributes
    ----------
    name : str
        Canonical name (:data:`SIGNALS`).
    t_s : ndarray (N,)
        Native stamps on the record's clock, s, sorted, unique (duplicates merged, last wins).
    values : ndarray (N,)
        Values in ``unit``.
    unit, source, kind : str
        Unit; where it came from (``"ATTITUDE.roll"``, ``"vehicle_attitude.q[0..3]"``); grid rule (:data:`KINDS`).
    stamp_source : str
        What the stamps are (``"ATTITUDE.time_boot_ms"``, ``"tlog record stamp - clock offset"``).
    cleaning : dict
        What was done to the raw stream: samples, non_finite, out_of_order, duplicates.
    """

    name: str
    t_s: np.ndarray
    values: np.ndarray
    unit: str
    source: str
    kind: str = "linear"
    stamp_source: str = ""
    cleaning: dict = field(default_factory=dict)

    @classmethod
    def from_samples(cls, name, t_s, values, source, stamp_source="", unit=None, kind=None) -> "Signal":
        """Clean a raw stream: drop non-finite samples, sort by time, merge duplicate stamps (last wins)."""
        if name not in SIGNALS:
            raise LogFormatError(f"unknown signal name {name!r}; one of {sorted(SIGNALS)}")
        u, k, _ = SIGNALS[name]
        t = np.asarray(t_s, float).reshape(-1)
        v = np.asarray(values, float).reshape(-1)
        if t.size != v.size:
            raise LogFormatError(f"{source}: {t.size} stamps but {v.size} values")
        good = np.isfinite(t) & np.isfinite(v)
        rep = {"samples": int(t.size), "non_finite": int((~good).sum())}
        t, v = t[good], v[good]
        rep["out_of_order"] = int(np.sum(np.diff(t) < 0)) if t.size > 1 else 0
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        if t.size:
            keep = np.ones(t.size, bool)
            keep[:-1] = np.diff(t) > 1e-9
            rep["duplicates"] = int((~keep).sum())
            t, v = t[keep], v[keep]
        else:
            rep["duplicates"] = 0
        return cls(name, t, v, unit or u, source, kind or k, stamp_source, rep)

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    def median_period_s(self) -> float:
        return float(np.median(np.diff(self.t_s))) if self.t_s.size > 1 else float("inf")

    def rate_hz(self) -> float:
        p = self.median_period_s()
        return 1.0 / p if p > 0 else float("inf")

    def describe(self) -> dict:
        """What :command:`heli-sitl log info` prints for the signal."""
        d = {"unit": self.unit, "source": self.source, "samples": self.n, "stamps": self.stamp_source}
        if self.n:
            d.update(t0_s=float(self.t_s[0]), t1_s=float(self.t_s[-1]), rate_hz=self.rate_hz())
        d.update({k: v for k, v in self.cleaning.items() if k != "samples" and v})
        return d


@dataclass
class FlightRecord:
    """All signals of one vehicle's flight.

    Attributes
    ----------
    signals : dict
        ``{canonical name: Signal}``.
    meta : dict
        Provenance: ``format``, ``path``, ``vehicle_sysid``, ``input`` (the stick message), ``channels``
        (roll, pitch, collective, yaw channel numbers), ``calibration``, ``messages`` (what the log holds:
        ``{name: {"count": n, "rate_hz": r}}``), ``notes`` (what the reader decided, in words).
    """

    signals: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def add(self, sig: Signal) -> None:
        self.signals[sig.name] = sig

    def __contains__(self, name: str) -> bool:
        s = self.signals.get(name)
        return s is not None and s.n > 0

    def __getitem__(self, name: str) -> Signal:
        try:
            return self.signals[name]
        except KeyError:
            raise LogFormatError(f"the log has no {name} ({SIGNALS.get(name, ('', '', name))[2]})") from None

    def get(self, name: str, default=None):
        return self.signals.get(name, default)

    def names(self) -> list[str]:
        return [n for n in SIGNALS if n in self]

    def note(self, text: str) -> None:
        self.meta.setdefault("notes", []).append(text)

    def span_s(self) -> tuple[float, float]:
        ts = [s.t_s for s in self.signals.values() if s.n]
        if not ts:
            return (0.0, 0.0)
        return (min(float(t[0]) for t in ts), max(float(t[-1]) for t in ts))


def read_head(name, n: int = 4096) -> bytes:
    """The first ``n`` bytes of a log; :class:`LogFormatError` if it is missing, a directory, unreadable or empty."""
    try:
        with open(name, "rb") as f:
            head = f.read(n)
    except FileNotFoundError:
        raise LogFormatError(f"no such file: {os.fspath(name)}") from None
    except IsADirectoryError:
        raise LogFormatError(f"{os.fspath(name)} is a directory, not a log") from None
    except OSError as exc:
        raise LogFormatError(f"cannot read {os.fspath(name)}: {exc.strerror or exc}") from None
    if not head:
        raise LogFormatError(f"{os.fspath(name)} is empty (0 bytes)")
    return head
