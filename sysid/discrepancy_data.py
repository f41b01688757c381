"""Flight data for the discrepancy workflow: a struct of arrays on the 50 Hz frame grid.

:class:`FlightData` is what the workflow consumes; :func:`from_log` builds one from
a tlog (read with :func:`mavlink_bridge.tlog.read_tlog`), and
:func:`experiments.discrepancy_flights.fly` from a headless closed-loop flight of the
simulator (the tests' synthetic data).

Time convention: ``pos_I_m[k]`` and ``euler_rad[k]`` are tracker readings at
``t_s[k]``; ``sticks[k]`` are the normalised sticks sent after reading k, held until
the next frame (what the vehicle applies over ``[t_s[k], t_s[k+1])``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightlog.grid import FRAME_S
from sitl.errors import HeliSitlError

STICK_NAMES = ("roll", "pitch", "collective", "yaw")


class DiscrepancyError(HeliSitlError):
    """Bad input to the discrepancy workflow (the message says what and where)."""


@dataclass
class FlightData:
    """One flight on the 50 Hz frame grid.

    Attributes
    ----------
    t_s : ndarray (N,)
        Frame times, s, uniformly spaced by 0.02 s.
    sticks : ndarray (N, 4)
        Normalised sticks roll, pitch (-1..1), collective (0..1), yaw (-1..1).
    pos_I_m : ndarray (N, 3)
        Measured NED position, m.
    euler_rad : ndarray (N, 3)
        Measured roll, pitch, yaw, rad (yaw unwrapped).
    armed : ndarray (N,) of bool
        Rotor running.
    meta : dict
        Provenance (source file, truth for synthetic data, ...).
    """

    t_s: np.ndarray
    sticks: np.ndarray
    pos_I_m: np.ndarray
    euler_rad: np.ndarray
    armed: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.t_s = np.asarray(self.t_s, float)
        n = self.t_s.size
        self.sticks = np.asarray(self.sticks, float).reshape(n, 4)
        self.pos_I_m = np.asarray(self.pos_I_m, float).reshape(n, 3)
        self.euler_rad = np.asarray(self.euler_rad, float).reshape(n, 3)
        self.armed = np.asarray(self.armed, bool).reshape(n)
        validate(self)

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    def measured(self) -> np.ndarray:
        """Outputs (N, 6): x, y, z (m), roll, pitch, yaw (rad)."""
        return np.hstack([self.pos_I_m, self.euler_rad])

    def commands(self, params) -> np.ndarray:
        """Pilot commands (N, 4) from the sticks through the model's stick mapping."""
        return sticks_to_commands_array(self.sticks, params)


def sticks_to_commands_array(sticks: np.ndarray, params) -> np.ndarray:
    """Pilot commands (N, 4) from normalised sticks (N, 4): :func:`sitl.sticks.sticks_arrays_to_commands`."""
    from sitl.sticks import sticks_arrays_to_commands

    s = np.asarray(sticks, float)
    c = sticks_arrays_to_commands(s[:, 0], s[:, 1], s[:, 2], s[:, 3], params)
    return np.column_stack([c["delta_phi_m"], c["delta_theta_m"], c["delta_o_deg"], c["delta_psi_deg"]])


def validate(d: FlightData) -> None:
    n = d.t_s.size
    if n < 100:
        raise DiscrepancyError(f"the flight has {n} frames; the workflow needs at least 100 (2 s at 50 Hz)")
    for name in ("t_s", "sticks", "pos_I_m", "euler_rad"):
        a = getattr(d, name)
        if not np.all(np.isfinite(a)):
            bad = int(np.sum(~np.isfinite(a)))
            raise DiscrepancyError(f"{name} has {bad} non-finite value(s)")
    dt = np.diff(d.t_s)
    if np.any(np.abs(dt - FRAME_S) > 1e-3):
        raise DiscrepancyError("frames must be uniformly spaced by 0.02 s (resample the log first)")


def from_log(path_or_log, params=None, **options) -> FlightData:
    """A :class:`FlightData` from any log the log layer reads (:func:`flightlog.read_log`), a tlog dict
    or a :class:`flightlog.FlightRecord`.

    Measurements: position (LOCAL_POSITION_NED or its equivalent) and attitude, sticks held as the
    vehicle applies them, all through :func:`flightlog.to_grid` on the 50 Hz frame grid (the sticks of
    frame k are those in effect from reading k on). When gaps split the record the longest segment is
    used (``meta["segments_s"]`` says so). ``options``: ``sysid``, ``input``, ``channels``.
    Raises :class:`DiscrepancyError` when a stream is missing.
    """
    import flightlog
    from flightlog.record import EULER, POSITION, STICKS
    from sitl.params import load_params

    p = params if params is not None else load_params()
    try:
        rec = flightlog.read_log(path_or_log, params=p, **options)
        for names, what in ((EULER, "attitude (ATTITUDE or equivalent)"),
                            (POSITION, "position (LOCAL_POSITION_NED or equivalent)")):
            if not all(n in rec for n in names):
                raise DiscrepancyError(f"the log has no {what}: the workflow compares the model with it")
        if not all(n in rec for n in STICKS):
            tried = "; ".join(rec.meta.get("input_tried", [])) or "none found"
            raise DiscrepancyError(f"the log has no stick input ({tried})")
        g = flightlog.to_grid(rec, [*STICKS, *EULER, *POSITION], dt_s=FRAME_S, anchor="roll_rad",
                              optional=("armed",))
    except flightlog.LogFormatError as exc:
        raise DiscrepancyError(f"cannot read the log: {exc}") from None
    meta = {"source": str(path_or_log) if isinstance(path_or_log, (str, bytes)) or hasattr(path_or_log, "__fspath__")
            else "<log dict>", "stick_message": rec.meta.get("input")}
    if len(g.segments) > 1:
        meta["segments_s"] = [[float(g.t_s[i0]), float(g.t_s[i1 - 1])] for i0, i1 in sorted(g.segments)]
    g = g.longest_segment()
    sticks = np.column_stack([g[n] for n in STICKS])
    armed = sticks[:, 2] > 0.05
    if "armed" in g.values:
        armed &= g["armed"] > 0.5
    return FlightData(g.t_s - g.t_s[0], sticks, np.column_stack([g[n] for n in POSITION]),
                      np.column_stack([g[n] for n in EULER]), armed, meta=meta)
