"""Writing a record in a canonical form: ``heli-sitl log convert LOG --to tlog|csv OUT``.

- **csv**: :func:`flightlog.csvlog.write_csv`, every signal at its native stamps.
- **tlog**: MAVLink 2 from system 1 (the vehicle) and 255 (the sticks, as a ground station's
  RC_CHANNELS_OVERRIDE): ATTITUDE (angles and rates) at the attitude's stamps, LOCAL_POSITION_NED at
  the position's, HIGHRES_IMU at the IMU's, RC_CHANNELS_OVERRIDE wherever a stick changes or at least
  at the attitude's rate, HEARTBEAT at 1 Hz with the armed flag. Sticks are written as PWM in this
  vehicle's 1000/1500/2000 us convention (the calibration was applied when the log was read). Stamps
  are the record's clock in microseconds, and ``time_boot_ms`` carries the same clock, so reading the
  tlog back gives the same signals (within the message fields' precision: float32 angles, ms stamps).
"""

from __future__ import annotations

import os
import struct

import numpy as np
from pymavlink.dialects.v20 import common as M

import flightlog
from flightlog.record import ACCEL, EULER, GYRO, POSITION, RATES, STICKS, FlightRecord, LogFormatError
from sitl.sticks import stick_to_pwm

_STAMP = struct.Struct(">Q")
VEHICLE_SYSID, GCS_SYSID = 1, 255


def _on(rec, name, t):
    """Signal ``name`` at stamps ``t`` (hold for sticks/armed, linear otherwise); zeros if absent."""
    if name not in rec:
        return np.zeros(t.size)
    s = rec[name]
    if s.kind == "hold":
        return s.values[np.clip(np.searchsorted(s.t_s, t + 1e-9, side="right") - 1, 0, s.n - 1)]
    v = np.unwrap(s.values) if s.kind == "angle" else s.values
    return np.interp(t, s.t_s, v)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def write_tlog(rec: FlightRecord, path) -> int:
    """Write the record as a tlog (module docs); returns the number of records."""
    if not rec.names():
        raise LogFormatError("the record holds no signals to write")
    t0 = min(0.0, rec.span_s()[0])  # stamps must not be negative
    veh = M.MAVLink(None, srcSystem=VEHICLE_SYSID, srcComponent=1)
    gcs = M.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
    out = []

    def emit(t, link, msg):
        out.append((float(t) - t0, len(out), _STAMP.pack(int(round((float(t) - t0) * 1e6))) + msg.pack(link)))

    def ms(t):
        return int(round((t - t0) * 1e3)) & 0xFFFFFFFF

    if "roll_rad" in rec:
        t = rec["roll_rad"].t_s
        e = [_on(rec, n, t) for n in EULER]
        e[2] = _wrap(e[2])
        w = [_on(rec, n, t) for n in RATES]
        for k in range(t.size):
            emit(t[k], veh, M.MAVLink_attitude_message(ms(t[k]), e[0][k], e[1][k], e[2][k], w[0][k], w[1][k], w[2][k]))
    if "x_I_m" in rec:
        t = rec["x_I_m"].t_s
        p = [_on(rec, n, t) for n in POSITION]
        v = [np.gradient(c, t) if t.size > 1 else np.zeros(t.size) for c in p]
        for k in range(t.size):
            emit(t[k], veh, M.MAVLink_local_position_ned_message(ms(t[k]), p[0][k], p[1][k], p[2][k],
                                                                 v[0][k], v[1][k], v[2][k]))
    if "accel_z_B_m_s2" in rec:
        t = rec["accel_z_B_m_s2"].t_s
        a = [_on(rec, n, t) for n in ACCEL]
        g = [_on(rec, n, t) for n in GYRO]
        for k in range(t.size):
            emit(t[k], veh, M.MAVLink_highres_imu_message(int(round((t[k] - t0) * 1e6)), a[0][k], a[1][k], a[2][k],
                                                          g[0][k], g[1][k], g[2][k], 0, 0, 0, 0, 0, 0, 0, 0x3F, 0))
    if all(n in rec for n in STICKS):
        t = np.unique(np.concatenate([rec[n].t_s for n in STICKS]))
        st = [_on(rec, n, t) for n in STICKS]
        pwm = [stick_to_pwm(v, centred=n != "stick_collective") for n, v in zip(STICKS, st, strict=True)]
        for k in range(t.size):
            ch = [int(round(c[k])) for c in pwm] + [65535] * 4 + [0] * 10
            emit(t[k], gcs, M.MAVLink_rc_channels_override_message(VEHICLE_SYSID, 1, *ch))
    a0, a1 = rec.span_s()
    for t in np.arange(np.floor(a0), a1 + 1e-9, 1.0):
        armed = bool(_on(rec, "armed", np.array([t]))[0] > 0.5) if "armed" in rec else True
        base = M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        emit(t, veh, M.MAVLink_heartbeat_message(M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_GENERIC, base, 0,
                                                 M.MAV_STATE_ACTIVE, 3))
    out.sort(key=lambda r: (r[0], r[1]))
    try:
        with open(path, "wb") as f:
            f.write(b"".join(r[2] for r in out))
    except OSError as exc:
        raise LogFormatError(f"cannot write {os.fspath(path)}: {exc.strerror or exc}") from None
    return len(out)


def convert(path_in, to: str, path_out, **read_options) -> dict:
    """Read any log and write it as ``to`` (``tlog`` or ``csv``); returns what was written."""
    from flightlog.csvlog import write_csv

    if to not in ("tlog", "csv"):
        raise LogFormatError(f"--to must be tlog or csv, got {to!r}")
    if os.path.exists(path_out) and os.path.samefile(path_in, path_out):
        raise LogFormatError(f"{os.fspath(path_out)} is the input log; choose another output path")
    rec = flightlog.read_log(path_in, **read_options)
    n = write_tlog(rec, path_out) if to == "tlog" else write_csv(rec, path_out)
    return {"input": os.fspath(path_in), "format": rec.meta.get("format"), "output": os.fspath(path_out),
            "to": to, "records" if to == "tlog" else "rows": n, "signals": rec.names()}
