"""Flight data for the discrepancy workflow: a struct of arrays on the 50 Hz frame grid.

:class:`FlightData` is what the workflow consumes; :func:`from_tlog` builds one from
a tlog (read with :func:`mavlink_bridge.tlog.read_tlog`), and
:func:`sysid.discrepancy_flight.fly` from a headless closed-loop flight of the
simulator (the tests' synthetic data).

Time convention: ``pos_I_m[k]`` and ``euler_rad[k]`` are tracker readings at
``t_s[k]``; ``sticks[k]`` are the normalised sticks sent after reading k, held until
the next frame (what the vehicle applies over ``[t_s[k], t_s[k+1])``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sitl.errors import HeliSitlError

FRAME_S = 0.02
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
    """Vectorised :func:`sitl.sticks.sticks_to_commands` (same mapping, incl. revo mix)."""
    from sitl.sticks import pwm_arrays_to_commands

    s = np.asarray(sticks, float)
    pwm = {
        params["sticks.ch_roll"]: 1500.0 + 500.0 * np.clip(s[:, 0], -1, 1),
        params["sticks.ch_pitch"]: 1500.0 + 500.0 * np.clip(s[:, 1], -1, 1),
        params["sticks.ch_collective"]: 1000.0 + 1000.0 * np.clip(s[:, 2], 0, 1),
        params["sticks.ch_yaw"]: 1500.0 + 500.0 * np.clip(s[:, 3], -1, 1),
    }
    c = pwm_arrays_to_commands(pwm, params)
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


def from_tlog(path_or_log, params=None) -> FlightData:
    """A :class:`FlightData` from a tlog path, file object or an already-read log dict.

    Measurements: ``LOCAL_POSITION_NED`` (x, y, z) and ``ATTITUDE`` (roll, pitch,
    yaw), on the vehicle clock ``time_boot_ms``. Sticks: ``RC_CHANNELS_OVERRIDE``
    (sent by the pilot; channel map from the parameters) or else ``RC_CHANNELS``,
    held (zero-order) onto the frame grid: the sticks of frame k are the last ones
    stamped at or before reading k + 1 frame (the pilot answers each reading
    within the frame). Raises :class:`DiscrepancyError` when a stream is missing.
    """
    from sitl.params import load_params

    p = params if params is not None else load_params()
    log = path_or_log
    if not isinstance(log, dict):
        try:
            from mavlink_bridge.tlog import read_tlog
        except ImportError as exc:  # pragma: no cover - the bridge ships with the project
            raise DiscrepancyError("the tlog reader (mavlink_bridge.tlog) is not available") from exc
        try:
            log = read_tlog(path_or_log)
        except HeliSitlError as exc:
            raise DiscrepancyError(f"cannot read the log: {exc}") from None
        except FileNotFoundError:
            raise DiscrepancyError(f"no such file: {path_or_log}") from None
        except (OSError, ValueError) as exc:
            raise DiscrepancyError(f"cannot read {path_or_log}: {exc}") from None
        if not log:
            from sysid.identify import _empty_log_message

            raise DiscrepancyError(_empty_log_message(path_or_log))
    att = log.get("ATTITUDE")
    lpn = log.get("LOCAL_POSITION_NED")
    if not att or not len(att.get("roll", ())):
        raise DiscrepancyError("the log has no ATTITUDE messages (the tracker attitude)")
    if not lpn or not len(lpn.get("x", ())):
        raise DiscrepancyError("the log has no LOCAL_POSITION_NED messages (the tracker position)")

    def clock(m):
        if "time_boot_ms" in m and len(m["time_boot_ms"]):
            return np.asarray(m["time_boot_ms"], float) / 1000.0
        return np.asarray(m["_time_s"], float)

    ta, tp = clock(att), clock(lpn)
    t0 = max(ta.min(), tp.min())
    t1 = min(ta.max(), tp.max())
    if not t1 > t0:
        raise DiscrepancyError("ATTITUDE and LOCAL_POSITION_NED do not overlap in time")
    grid = t0 + FRAME_S * np.arange(int(np.floor((t1 - t0) / FRAME_S + 1e-6)) + 1)

    def nearest(t, v):
        order = np.argsort(t, kind="stable")
        t, v = t[order], np.asarray(v, float)[order]
        i = np.clip(np.searchsorted(t, grid - 0.005), 0, t.size - 1)
        return v[i]

    yaw = np.unwrap(np.asarray(att["yaw"], float)[np.argsort(ta, kind="stable")])
    euler = np.column_stack([nearest(ta, att["roll"]), nearest(ta, att["pitch"]),
                             nearest(np.sort(ta), yaw)])
    pos = np.column_stack([nearest(tp, lpn["x"]), nearest(tp, lpn["y"]), nearest(tp, lpn["z"])])

    chans = {a: int(p[f"sticks.ch_{a}"]) for a in STICK_NAMES}
    src = None
    for msg in ("RC_CHANNELS_OVERRIDE", "RC_CHANNELS"):
        m = log.get(msg)
        if m and all(f"chan{c}_raw" in m and len(m[f"chan{c}_raw"]) for c in chans.values()):
            src = (msg, m)
            break
    if src is None:
        raise DiscrepancyError("the log has no stick input (RC_CHANNELS_OVERRIDE or RC_CHANNELS with channels "
                               f"{sorted(chans.values())})")
    msg, m = src
    tr = np.asarray(m["_time_s"], float)
    # tlog stamps -> vehicle clock: median offset of the measurement streams
    if "time_boot_ms" in att and "_time_s" in att:
        off = float(np.median(np.asarray(att["_time_s"], float) - ta))
        tr = tr - off
    if msg == "RC_CHANNELS" and "time_boot_ms" in m:
        tr = np.asarray(m["time_boot_ms"], float) / 1000.0
    order = np.argsort(tr, kind="stable")
    tr = tr[order]
    sticks = np.zeros((grid.size, 4))
    valid_any = np.zeros(grid.size, bool)
    for j, a in enumerate(STICK_NAMES):
        pwm = np.asarray(m[f"chan{chans[a]}_raw"], float)[order]
        ok = (pwm >= 800) & (pwm <= 2200)
        tt, pw = tr[ok], np.clip(pwm[ok], 1000, 2000)
        if tt.size == 0:
            raise DiscrepancyError(f"{msg}: channel {chans[a]} ({a}) has no valid PWM value")
        i = np.searchsorted(tt, grid + FRAME_S - 1e-4, side="right") - 1
        have = i >= 0
        valid_any |= have
        v = np.where(have, pw[np.clip(i, 0, None)], 1000.0 if a == "collective" else 1500.0)
        sticks[:, j] = (v - 1000.0) / 1000.0 if a == "collective" else (v - 1500.0) / 500.0
    armed = valid_any & (sticks[:, 2] > 0.05)
    hb = log.get("HEARTBEAT")
    if hb and "base_mode" in hb and len(hb["base_mode"]):
        thb = np.asarray(hb["_time_s"], float)
        if "time_boot_ms" in att:
            thb = thb - float(np.median(np.asarray(att["_time_s"], float) - ta))
        o = np.argsort(thb, kind="stable")
        bm = np.asarray(hb["base_mode"], int)[o]
        i = np.searchsorted(thb[o], grid, side="right") - 1
        armed &= np.where(i >= 0, (bm[np.clip(i, 0, None)] & 128) > 0, True)
    return FlightData(grid - grid[0], sticks, pos, euler, armed,
                      meta={"source": str(path_or_log) if not isinstance(path_or_log, dict) else "<log dict>",
                            "stick_message": msg})
