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

import flightlog
from flightlog.grid import FRAME_S
from flightlog.record import EULER, POSITION, STICKS
from sitl.errors import HeliSitlError
from sitl.params import load_params
from sitl.sticks import sticks_arrays_to_commands

__all__ = ["DiscrepancyError", "FRAME_S", "FlightData", "MIN_LOG_S", "SAMPLED_TOL_S", "STICK_NAMES", "from_log",
           "sticks_to_commands_array"]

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
    sampled : ndarray (N,) of bool, optional
        Frames that carry an attitude sample of the log's own (within 8 ms of a native stamp); the
        others were interpolated by the grid (a log slower than 50 Hz, dropped packets). The residual
        statistics use the sampled frames only (interpolated readings have correlated noise).
        Default: every frame.

    A flight without position (``pos_I_m`` None or all ``nan``: the log has no LOCAL_POSITION_NED /
    GLOBAL_POSITION_INT) is replayed on attitude only (:attr:`has_position`, ``docs/discrepancy.md``).
    """

    t_s: np.ndarray
    sticks: np.ndarray
    pos_I_m: np.ndarray | None
    euler_rad: np.ndarray
    armed: np.ndarray
    meta: dict = field(default_factory=dict)
    sampled: np.ndarray | None = None

    def __post_init__(self):
        self.t_s = np.asarray(self.t_s, float)
        n = self.t_s.size
        self.sticks = np.asarray(self.sticks, float).reshape(n, 4)
        if self.pos_I_m is None:
            self.pos_I_m = np.full((n, 3), np.nan)
            self.meta = {**self.meta, "attitude_only": True}
        self.pos_I_m = np.asarray(self.pos_I_m, float).reshape(n, 3)
        self.euler_rad = np.asarray(self.euler_rad, float).reshape(n, 3)
        self.armed = np.asarray(self.armed, bool).reshape(n)
        self.sampled = (np.ones(n, bool) if self.sampled is None
                        else np.asarray(self.sampled, bool).reshape(n))
        validate(self)

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    @property
    def has_position(self) -> bool:
        """False for an attitude-only flight (no position in the log)."""
        return bool(np.isfinite(self.pos_I_m).all())

    def measured(self) -> np.ndarray:
        """Outputs (N, 6): x, y, z (m), roll, pitch, yaw (rad)."""
        return np.hstack([self.pos_I_m, self.euler_rad])

    def commands(self, params) -> np.ndarray:
        """Pilot commands (N, 4) from the sticks through the model's stick mapping."""
        return sticks_to_commands_array(self.sticks, params)


def sticks_to_commands_array(sticks: np.ndarray, params) -> np.ndarray:
    """Pilot commands (N, 4) from normalised sticks (N, 4): :func:`sitl.sticks.sticks_arrays_to_commands`."""
    s = np.asarray(sticks, float)
    c = sticks_arrays_to_commands(s[:, 0], s[:, 1], s[:, 2], s[:, 3], params)
    return np.column_stack([c["delta_phi_m"], c["delta_theta_m"], c["delta_o_deg"], c["delta_psi_deg"]])


def validate(d: FlightData) -> None:
    n = d.t_s.size
    if n < 100:
        raise DiscrepancyError(f"the flight has {n} frames; the workflow needs at least 100 (2 s at 50 Hz)")
    for name in ("t_s", "sticks", "pos_I_m", "euler_rad"):
        a = getattr(d, name)
        if name == "pos_I_m" and np.isnan(a).all() and d.meta.get("attitude_only"):
            continue  # no position in the log: an attitude-only replay
        if not np.all(np.isfinite(a)):
            bad = int(np.sum(~np.isfinite(a)))
            raise DiscrepancyError(f"{name} has {bad} non-finite value(s)")
    dt = np.diff(d.t_s)
    if np.any(np.abs(dt - FRAME_S) > 1e-3):
        raise DiscrepancyError("frames must be uniformly spaced by 0.02 s (resample the log first)")
    if d.sampled.sum() < 100:
        raise DiscrepancyError(f"only {int(d.sampled.sum())} frames carry an attitude sample; the workflow needs at "
                               "least 100")


#: The shortest stretch of log (s) the workflow takes: a 0.5 s pre-roll and four 1 s horizons, with margin.
MIN_LOG_S = 5.0
#: A grid frame counts as sampled when a native attitude stamp lies within this of it (s).
SAMPLED_TOL_S = 0.4 * FRAME_S


def from_log(path_or_log, params=None, **options) -> FlightData:
    """A :class:`FlightData` from any log the log layer reads (:func:`flightlog.read_log`), a tlog dict
    or a :class:`flightlog.FlightRecord`.

    Measurements: attitude, and position (LOCAL_POSITION_NED or its equivalent) when the log has it,
    sticks held as the vehicle applies them, all through :func:`flightlog.to_grid` on the 50 Hz frame
    grid (the sticks of frame k are those in effect from reading k on). A log without position gives an
    attitude-only flight (``meta["attitude_only"]``). When gaps split the record the longest segment is
    used (``meta["segments_s"]`` says so); frames without an attitude sample of their own (a log slower
    than 50 Hz, dropped packets) are marked in ``sampled``. ``options``: ``sysid``, ``input``,
    ``channels``. Raises :class:`DiscrepancyError` when a stream is missing or the longest stretch
    without a gap is shorter than :data:`MIN_LOG_S`.
    """
    from flightlog import capability
    p = params if params is not None else load_params()
    try:
        rec = flightlog.read_log(path_or_log, params=p, **options)
        if not all(n in rec for n in EULER):
            raise DiscrepancyError("the log has no attitude (ATTITUDE or equivalent): the workflow compares the "
                                   "model with it")
        if not all(n in rec for n in STICKS):
            tried = "; ".join(rec.meta.get("input_tried", [])) or "none found"
            raise DiscrepancyError(f"the log has no stick input ({tried})")
        plan = capability.assess(rec)["discrepancy"]  # the answer log info gives
        if not plan["runs"]:
            raise DiscrepancyError(plan["reason"])
        has_pos = all(n in rec for n in POSITION)
        g = flightlog.to_grid(rec, [*STICKS, *EULER, *(POSITION if has_pos else ())], dt_s=FRAME_S,
                              anchor="roll_rad", optional=("armed",))
    except flightlog.LogFormatError as exc:
        raise DiscrepancyError(f"cannot read the log: {exc}") from None
    meta = {"source": str(path_or_log) if isinstance(path_or_log, (str, bytes)) or hasattr(path_or_log, "__fspath__")
            else "<log dict>", "stick_message": rec.meta.get("input")}
    if rec.meta.get("estimator_floor"):
        meta["estimator_floor"] = dict(rec.meta["estimator_floor"])
    att = rec["roll_rad"]
    meta["attitude_rate_hz"] = att.rate_hz()
    if not has_pos:
        meta["attitude_only"] = True
        meta["position"] = ("the log has no position (LOCAL_POSITION_NED, GLOBAL_POSITION_INT or equivalent): "
                            "attitude-only replay")
    if len(g.segments) > 1:
        meta["segments_s"] = [[float(g.t_s[i0]), float(g.t_s[i1 - 1])] for i0, i1 in sorted(g.segments)]
    if not g.segments:
        raise DiscrepancyError("the log has no stretch of data without a gap")
    i0, i1 = g.segments[0]
    if (i1 - i0) * FRAME_S < MIN_LOG_S:
        cut = (f"; gaps longer than {flightlog.grid.SPLIT_GAP_S:g} s split it into {len(g.segments)} pieces, the "
               f"longest {(i1 - i0) * FRAME_S:.1f} s" if len(g.segments) > 1 else "")
        what = "attitude, position" if has_pos else "attitude"
        raise DiscrepancyError(f"the log has {(i1 - i0) * FRAME_S:.1f} s of {what} and sticks "
                               f"together"
                               f"{cut}; the workflow needs at least {MIN_LOG_S:g} s without a gap")
    g = g.longest_segment()
    sticks = np.column_stack([g[n] for n in STICKS])
    armed = sticks[:, 2] > 0.05
    if "armed" in g.values:
        armed &= g["armed"] > 0.5
    # frames with an attitude sample of their own (within SAMPLED_TOL_S of a native stamp)
    j = np.clip(np.searchsorted(att.t_s, g.t_s), 1, max(att.n - 1, 1))
    dist = np.minimum(np.abs(att.t_s[j - 1] - g.t_s), np.abs(att.t_s[j] - g.t_s))
    sampled = dist <= SAMPLED_TOL_S
    meta["sampled_fraction"] = float(sampled.mean())
    return FlightData(g.t_s - g.t_s[0], sticks, np.column_stack([g[n] for n in POSITION]) if has_pos else None,
                      np.column_stack([g[n] for n in EULER]), armed, meta=meta, sampled=sampled)
