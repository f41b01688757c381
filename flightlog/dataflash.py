"""ArduPilot DataFlash logs (binary ``.bin`` and text ``.log``) as a :class:`~flightlog.record.FlightRecord`.

Both forms are opened with pymavlink's DFReader. For the binary form DFReader parses the
format table (FMT, FMTU, UNIT, MULT) and indexes every record by type as it opens the file;
the records of the types needed here are then decoded in bulk with numpy from those offsets
(one gather per field, the ArduPilot scaled types ``c C e E`` divided by 100 and ``L`` by 1e7,
exactly as DFReader applies them). DFReader's own message loop (``recv_match``) costs about
10 us per record and would take several seconds on a ten-minute log. The text form, rarer and
smaller, is read through DFReader_text's message loop.

Signals (all on the vehicle's boot clock, ``TimeUS`` / 1e6 s; old logs' ``TimeMS`` / 1e3):

- **Sticks**: ``RCIN.C1..C14`` (default) or ``RCOU.C1..C14`` (``input="RCOU"``). PWM maps straight
  through, channel by channel, as ArduPilot reads its RC input: the channel map is ``channels``,
  else the log's ``RCMAP_ROLL/PITCH/THROTTLE/YAW`` (TradHeli's collective is its "throttle"),
  else the model's ``[sticks]`` channels; the normalisation uses the log's ``RCn_MIN/TRIM/MAX/REVERSED``
  (for RCOU: ``SERVOn_MIN/TRIM/MAX/REVERSED``) through :class:`flightlog.channels.Calibration`.
- **Attitude**: ``ATT.Roll/Pitch/Yaw`` (deg -> rad; yaw wrapped to [-pi, pi)), or ``ANG``'s where it holds
  more samples (ArduCopter 4.6+ writes ANG at the loop rate with the fast attitude logging, ATT at 10 Hz).
- **Body rates**: ``RATE.R/P/Y`` (deg/s -> rad/s), else the IMU gyro.
- **IMU**: ``IMU.AccX/Y/Z`` (m/s^2) and ``IMU.GyrX/Y/Z`` (rad/s), instance ``I == 0``.
- **Position** (local NED): ``XKF1.PN/PE/PD`` of core ``C == 0`` (EKF3; NKF1 for EKF2), about the
  EKF origin; else ``POS.Lat/Lng`` about the first fix (:func:`sitl.geodesy.ned_from_geodetic`) and
  down = ``-POS.RelHomeAlt`` (``Alt`` - first ``Alt`` when RelHomeAlt is absent).
- **Armed**: ``ARM.ArmState``, else the ``EV`` events 10 (armed) and 11 (disarmed).

``meta["messages"]`` lists every type in the log with its count and its mean rate (records per
second over the type's span, all instances together).
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
import sys
import tempfile

import numpy as np

from flightlog import actuators, vehicle
from flightlog.channels import Calibration, ChannelMap, stick_signals
from flightlog.record import FlightRecord, LogFormatError, Signal, read_head

#: Input sources, default first: the sticks, the servo outputs, the mixer commands (TradHeli; flightlog.actuators).
INPUTS = ("RCIN", "RCOU", "RATE")
#: The record types read (the rest are only counted).
NEEDED = ("PARM", "RCIN", "RCOU", "ATT", "ANG", "RATE", "SIDD", "SIDS", "IMU", "POS", "XKF1", "NKF1", "CTUN", "ARM",
          "EV", "MODE")
_HEAD = b"\xa3\x95"
#: numpy type of each DataFlash format character (LogStructure.h), and the divisor of the scaled ones.
_NP_TYPES = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8", "Q": "<u8",
             "f": "<f4", "d": "<f8", "g": "<f2", "n": "S4", "N": "S16", "Z": "S64", "M": "u1",
             "c": "<i2", "C": "<u2", "e": "<i4", "E": "<u4", "L": "<i4", "a": ("<i2", (32,))}
_DIVISORS = {"c": 100.0, "C": 100.0, "e": 100.0, "E": 100.0, "L": 1e7}
#: What pymavlink's DFReader raises on damaged input (it also raises bare ``Exception`` for an
#: unknown format character); anything else is a bug and propagates.
_DF_ERRORS = (struct.error, ValueError, KeyError, IndexError, TypeError, UnicodeDecodeError, OverflowError,
              AssertionError, OSError)
_EV_ARMED, _EV_DISARMED = 10, 11


def read_dataflash(path, *, input=None, channels: ChannelMap | None = None, params=None) -> FlightRecord:
    """Read an ArduPilot DataFlash log (module docs).

    Parameters
    ----------
    path : path
        A binary ``.bin`` or a text ``.log`` DataFlash log.
    input : str, optional
        ``"RCIN"`` (default) or ``"RCOU"``.
    channels : ChannelMap, optional
        Roll, pitch, collective and yaw channels; default: the log's RCMAP_*, else ``params``, else 1..4.
    params : sitl.params.Params, optional
        The model's parameters (their ``[sticks]`` channels are the fallback channel map).

    Raises
    ------
    LogFormatError
        The file is missing, empty, not a DataFlash log, damaged beyond reading, or lacks the input asked for.
    """
    name = os.fspath(path)
    want = None if input is None else str(input).upper()
    if want is not None and want not in INPUTS:
        raise LogFormatError(f"--input for a DataFlash log must be one of {', '.join(INPUTS)}, got {input!r}")
    kind = _kind(name)
    tables, counts, spans, notes = (_read_binary if kind == "binary" else _read_text)(name)
    if not counts:
        raise LogFormatError(f"{name}: no DataFlash records found (FMT records only, or none)")
    rec = FlightRecord(meta={"format": "dataflash", "path": name, "form": kind,
                             "clock": "vehicle boot time, s (TimeUS)"})
    rec.meta["messages"] = {k: {"count": int(n), "rate_hz": mean_rate(n, spans.get(k))}
                            for k, n in sorted(counts.items())}
    for n in notes:
        rec.note(n)
    logp = _params(tables)
    if "SYSID_THISMAV" in logp:
        rec.meta["vehicle_sysid"] = int(logp["SYSID_THISMAV"])
    _outputs(rec, tables, name)
    chmap = log_channel_map(channels, logp, ("RCMAP_ROLL", "RCMAP_PITCH", "RCMAP_THROTTLE", "RCMAP_YAW"), params)
    _systemid(rec, tables)
    tradheli = "H_SW_TYPE" in logp
    if want == "RATE" and not tradheli:
        raise LogFormatError(f"{name}: --input RATE takes a TradHeli's mixer commands through its swashplate, and this "
                             "log has no H_SW_TYPE (not a helicopter's, or its parameters were not logged)")
    _inputs(rec, tables, logp, None if want == "RATE" or (want == "RCOU" and tradheli) else want, chmap, name)
    if tradheli and want != "RCIN":
        _actuator_inputs(rec, tables, logp, want, params, name)
    actuators.sticks_kind(rec, "RCIN: the pilot's sticks (the log has no swashplate outputs to use instead)"
                          if not tradheli else "asked for with --input RCIN")
    _armed(rec, tables, logp)
    rec.meta.update(vehicle.dataflash_meta(tables, logp))  # log_params, modes (flightlog.vehicle)
    if not rec.names():
        raise LogFormatError(f"{name}: none of {', '.join(NEEDED[1:])} in the log (it holds "
                             f"{', '.join(sorted(counts)) or 'nothing'})")
    return rec


def _kind(name) -> str:
    head = read_head(name)
    if head.startswith(_HEAD):
        return "binary"
    if head.lstrip().startswith(b"FMT,") or b"\nFMT, " in head:
        return "text"
    raise LogFormatError(f"{name}: not a DataFlash log (a binary log starts with the bytes A3 95, a text log "
                         f"with an 'FMT, ' line; this starts with {head[:8].hex(' ')})")


@contextlib.contextmanager
def quiet(notes: list, name: str, reader: str = "DFReader"):
    """Keep a log library's prints (skipped bytes, corruption warnings) off the console; summarise them in
    ``notes``. Both Python's and the C level's stdout / stderr are caught (pymavlink's compiled
    indexer prints from C)."""
    out, err = io.StringIO(), io.StringIO()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    with tempfile.TemporaryFile(mode="w+b") as raw:
        saved = []
        try:
            for fd in (1, 2):
                try:
                    saved.append((fd, os.dup(fd)))
                    os.dup2(raw.fileno(), fd)
                except OSError:  # no such descriptor (embedded interpreters): Python level only
                    pass
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                yield
        finally:
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            raw.seek(0)
            text = raw.read(1 << 16).decode("utf-8", "replace") + out.getvalue() + err.getvalue()
            lines = [ln for ln in text.splitlines() if ln.strip()]
            if lines:
                notes.append(f"{reader} reported problem(s) in {os.path.basename(name)} (damaged or trailing "
                             f"bytes skipped; {len(lines)}{'+' if len(text) >= 1 << 16 else ''} line(s)), "
                             f"first: {lines[0][:120]}")


def _wrap(exc, name) -> LogFormatError:
    return LogFormatError(f"{name}: cannot be read as a DataFlash log ({type(exc).__name__}: {exc})")


def _open(cls, name, notes):
    """A DFReader without its clock search (only TimeUS is used here): open, index, parse the formats."""

    class _Reader(cls):
        def init_clock(self):
            self.init_clock_usec()

    try:
        with quiet(notes, name):
            return _Reader(name)
    except _DF_ERRORS as exc:
        raise _wrap(exc, name) from None
    except Exception as exc:  # DFReader's own "Unsupported format char" and the like
        if type(exc) is Exception:
            raise _wrap(exc, name) from None
        raise


# ----------------------------------------------------------------------------- binary: bulk decode


def record_dtype(fmt) -> np.dtype:
    """numpy dtype of one record's payload (packed, little-endian) from a DFFormat, checking its FMT length."""
    cols = list(fmt.columns)
    fields = []
    for i, c in enumerate(fmt.format):
        if c not in _NP_TYPES:
            raise LogFormatError(f"{fmt.name}: unknown format character {c!r} in {fmt.format!r}")
        col = cols[i] if i < len(cols) and cols[i] and cols[i] not in cols[:i] else f"_{i}"
        fields.append((col, _NP_TYPES[c]))
    dt = np.dtype(fields)
    if dt.itemsize + 3 != fmt.len:
        raise LogFormatError(f"{fmt.name}: its FMT says {fmt.len} bytes but format {fmt.format!r} needs "
                             f"{dt.itemsize + 3}")
    return dt


def decode_columns(buf, offs, fmt, columns=None) -> dict:
    """``{column: ndarray}`` of one record type, in physical units (scaled types divided as DFReader does).

    ``buf``: the log as a uint8 array; ``offs``: the byte offsets of the type's records (header
    included); ``columns``: the columns wanted (default all). One gather of whole payloads through a
    sliding-window view, then a structured view. Strings come back as ``str`` object arrays, NUL-stripped.
    """
    dt = record_dtype(fmt)
    chars = dict(zip(dt.names, fmt.format, strict=True))
    if columns is not None:  # only the leading bytes up to the last wanted column
        last = max((dt.fields[c][1] + dt.fields[c][0].itemsize for c in columns if c in dt.fields), default=0)
        if not last:
            return {}
        dt = np.dtype({"names": [c for c in dt.names if c in columns],
                       "formats": [dt.fields[c][0] for c in dt.names if c in columns],
                       "offsets": [dt.fields[c][1] for c in dt.names if c in columns], "itemsize": last})
    windows = np.lib.stride_tricks.sliding_window_view(buf, dt.itemsize)
    recs = windows[np.asarray(offs, np.int64) + 3].copy().view(dt).reshape(-1)
    out = {}
    for col in dt.names:
        v, c = recs[col], chars[col]
        if v.dtype.kind == "S":
            v = np.array([x.split(b"\0", 1)[0].decode("utf-8", "replace") for x in v.tolist()], dtype=object)
        elif c in _DIVISORS:
            v = v.astype(float) / _DIVISORS[c]
        out[col] = v
    return out


def _read_binary(name):
    notes = []
    from pymavlink.DFReader import DFReader_binary  # start-up time

    df = _open(DFReader_binary, name, notes)
    try:
        buf = np.frombuffer(df.data_map, np.uint8)
        n_bytes = buf.size
        tables, counts, spans = {}, {}, {}
        for mtype, fmt in sorted(df.formats.items(), key=lambda kv: str(kv[0])):
            if not isinstance(mtype, int) or fmt.name == "FMT":
                continue
            offs = np.asarray(df.offsets[mtype] if mtype < len(df.offsets) else [], np.int64)
            if not offs.size:
                continue
            whole = offs + fmt.len <= n_bytes
            if not whole.all():
                notes.append(f"{fmt.name}: {int((~whole).sum())} record(s) cut off at the end of the file dropped")
                offs = offs[whole]
            try:
                if fmt.name in NEEDED:
                    tables[fmt.name] = decode_columns(buf, offs, fmt)
                    t = _time_s(tables[fmt.name])
                else:
                    t = _time_s(decode_columns(buf, offs, fmt, ("TimeUS", "TimeMS")))
            except LogFormatError as exc:
                raise LogFormatError(f"{name}: {exc}") from None
            counts[fmt.name] = int(offs.size)
            if t is not None and t.size:
                spans[fmt.name] = (float(np.min(t)), float(np.max(t)))
        return tables, counts, spans, notes
    finally:
        _close(df)


def _close(df):
    for attr in ("data_map", "filehandle"):
        obj = getattr(df, attr, None)
        if obj is not None:
            with contextlib.suppress(Exception):
                obj.close()


# ----------------------------------------------------------------------------- text: DFReader loop


def _read_text(name):
    notes = []
    from pymavlink.DFReader import DFReader_text  # start-up time

    df = _open(DFReader_text, name, notes)
    try:
        rows, columns = {}, {}
        counts = {str(k): int(v) for k, v in df.counts.items() if k != "FMT" and v}
        with quiet(notes, name):
            while True:
                try:
                    m = df.recv_match(type=list(NEEDED))
                except _DF_ERRORS as exc:
                    raise _wrap(exc, name) from None
                if m is None:
                    break
                t = m.get_type()
                if t not in NEEDED:
                    continue
                columns.setdefault(t, list(m.fmt.columns))
                rows.setdefault(t, []).append([getattr(m, c) for c in columns[t]])
        tables = {}
        for t, cols in columns.items():
            tables[t] = {}
            for i, c in enumerate(cols):
                vals = [r[i] for r in rows[t]]
                tables[t][c] = np.array(vals, dtype=object if isinstance(vals[0], str) else float)
        spans = {}
        for t, tab in tables.items():
            ts = _time_s(tab)
            if ts is not None and ts.size:
                spans[t] = (float(ts.min()), float(ts.max()))
        return tables, counts, spans, notes
    finally:
        _close(df)


# ----------------------------------------------------------------------------- the record


def _time_s(tab):
    if "TimeUS" in tab:
        return np.asarray(tab["TimeUS"], float) / 1e6
    if "TimeMS" in tab:
        return np.asarray(tab["TimeMS"], float) / 1e3
    return None


def _stamp_name(tab, msg):
    return f"{msg}.TimeUS" if "TimeUS" in tab else f"{msg}.TimeMS"


def mean_rate(n, span) -> float:
    """Records per second over ``span`` = (first, last) stamp, s (0 for fewer than two records)."""
    if span is None or n < 2 or span[1] <= span[0]:
        return 0.0
    return float((n - 1) / (span[1] - span[0]))


def _params(tables) -> dict:
    p = tables.get("PARM")
    if not p or "Name" not in p:
        return {}
    return {str(k): float(v) for k, v in zip(p["Name"], p["Value"], strict=True)}  # the last value logged wins


def log_channel_map(channels, logp: dict, keys, params) -> ChannelMap:
    """The channel map: ``channels``, else the log's four map parameters ``keys`` (roll, pitch,
    collective, yaw), else the model's ``[sticks]`` channels, else 1..4."""
    if channels is not None:
        return channels
    vals = [logp.get(k) for k in keys]
    if all(v is not None and float(v).is_integer() and 1 <= v <= 18 for v in vals):
        try:
            return ChannelMap(*(int(v) for v in vals), origin=f"log parameters {', '.join(keys)}")
        except LogFormatError:
            pass  # e.g. two axes on one channel: fall through to the defaults
    return ChannelMap.from_params(params) if params is not None else ChannelMap()


def _instance(tab, field, msg, rec):
    """Row mask of instance 0 of a multi-instance type (all rows without the instance column)."""
    n = len(next(iter(tab.values())))
    if field not in tab:
        return np.ones(n, bool)
    inst = np.asarray(tab[field])
    if np.unique(inst).size > 1:
        rec.note(f"{msg}: instances {sorted(set(np.unique(inst).astype(int).tolist()))} in the log; "
                 f"{msg}.{field} == 0 used")
    return inst == 0


#: SID_AXIS of Copter's SYSTEMID mode (mode_systemid.h) -> the axis it excites.
SID_AXES = {1: "roll (input)", 2: "pitch (input)", 3: "yaw (input)", 4: "roll (recovery)", 5: "pitch (recovery)",
            6: "yaw (recovery)", 7: "roll (rate)", 8: "pitch (rate)", 9: "yaw (rate)", 10: "roll", 11: "pitch",
            12: "yaw", 13: "collective"}


def _systemid(rec, tables):
    """ArduPilot SYSTEMID's chirp (SIDD: time, injected signal, frequency; SIDS: the settings) as
    ``meta["systemid"]``: the stamps of each SIDD record's frequency, for the analyses to pick a window."""
    sidd = tables.get("SIDD")
    if not sidd or "F" not in sidd or not len(sidd["F"]):
        return
    t, f = _time_s(sidd), np.asarray(sidd["F"], float)
    keep = np.isfinite(f) & (f > 0)
    if not keep.any():
        return
    info = {"t_s": t[keep], "f_hz": f[keep], "source": "SIDD.F"}
    sids = tables.get("SIDS")
    if sids and "Ax" in sids and len(sids["Ax"]):
        ax = int(np.asarray(sids["Ax"])[-1])
        info["sid_axis"] = ax
        info["axis"] = SID_AXES.get(ax, f"SID_AXIS {ax}")
    rec.meta["systemid"] = info
    rec.note(f"ArduPilot SYSTEMID chirp {f[keep].min():.2g}-{f[keep].max():.2g} Hz over {t[keep][0]:.1f}-"
             f"{t[keep][-1]:.1f} s" + (f" on {info['axis']}" if "axis" in info else ""))


#: The accuracy of ArduPilot's estimator outputs (ANG/ATT attitude, XKF1 position) against the truth, as a
#: least noise floor for the analyses: its outputs are smooth, so first differences cannot measure it.
#: Measured over this project's physics (docs/ardupilot.md, "The hidden-effect loop"): the true model's
#: 1 s replays leave 0.07-0.08 deg RMS in attitude and 0.05-0.29 cm in position on ArduPilot's logs.
ESTIMATOR_FLOOR = {"attitude_deg": 0.1, "position_m": 0.005,
                   "source": "ArduPilot's EKF/AHRS outputs (flightlog.dataflash.ESTIMATOR_FLOOR)"}


def _attitude_table(tables):
    """ATT, or ANG where it holds more samples: ArduCopter 4.6 and later write the attitude controller's
    ANG at the loop rate with the fast attitude logging, and ATT (the AHRS's) at 10 Hz only."""
    best = None
    for msg in ("ATT", "ANG"):
        tab = tables.get(msg)
        if tab and all(c in tab for c in ("Roll", "Pitch", "Yaw")) and len(tab["Roll"]):
            if best is None or len(tab["Roll"]) > len(best[1]["Roll"]):
                best = (msg, tab)
    return best


def _outputs(rec, tables, name):
    found = _attitude_table(tables)
    if found:
        msg, att = found
        t, st = _time_s(att), _stamp_name(att, msg)
        for sig, col in (("roll_rad", "Roll"), ("pitch_rad", "Pitch"), ("yaw_rad", "Yaw")):
            v = np.radians(np.asarray(att[col], float))
            if sig == "yaw_rad":
                v = (v + np.pi) % (2 * np.pi) - np.pi
            rec.add(Signal.from_samples(sig, t, v, f"{msg}.{col}", st))
        rec.meta["estimator_floor"] = dict(ESTIMATOR_FLOOR)
    imu = tables.get("IMU")
    keep = _instance(imu, "I", "IMU", rec) if imu else None
    rate = tables.get("RATE")
    if rate and "R" in rate:
        t, st = _time_s(rate), _stamp_name(rate, "RATE")
        for sig, col in (("p_B_rad_s", "R"), ("q_B_rad_s", "P"), ("r_B_rad_s", "Y")):
            rec.add(Signal.from_samples(sig, t, np.radians(np.asarray(rate[col], float)), f"RATE.{col}", st))
    elif imu and "GyrX" in imu:
        t, st = _time_s(imu)[keep], _stamp_name(imu, "IMU")
        for sig, col in (("p_B_rad_s", "GyrX"), ("q_B_rad_s", "GyrY"), ("r_B_rad_s", "GyrZ")):
            rec.add(Signal.from_samples(sig, t, np.asarray(imu[col], float)[keep], f"IMU.{col}", st))
        rec.note("body rates from the IMU gyro (no RATE messages)")
    if imu:
        t, st = _time_s(imu)[keep], _stamp_name(imu, "IMU")
        for sig, col in (("accel_x_B_m_s2", "AccX"), ("accel_y_B_m_s2", "AccY"), ("accel_z_B_m_s2", "AccZ"),
                         ("gyro_x_B_rad_s", "GyrX"), ("gyro_y_B_rad_s", "GyrY"), ("gyro_z_B_rad_s", "GyrZ")):
            if col in imu:
                rec.add(Signal.from_samples(sig, t, np.asarray(imu[col], float)[keep], f"IMU.{col}", st))
    _position(rec, tables)


def _position(rec, tables):
    for msg in ("XKF1", "NKF1"):
        kf = tables.get(msg)
        if kf and "PN" in kf:
            keep = _instance(kf, "C", msg, rec)
            t, st = _time_s(kf)[keep], _stamp_name(kf, msg)
            for sig, col in (("x_I_m", "PN"), ("y_I_m", "PE"), ("z_I_m", "PD")):
                rec.add(Signal.from_samples(sig, t, np.asarray(kf[col], float)[keep], f"{msg}.{col}", st))
            rec.note(f"position from {msg} (EKF core 0), local NED about the EKF origin")
            return
    from sitl.geodesy import ned_from_geodetic

    pos = tables.get("POS")
    lat = np.asarray(pos["Lat"], float) if pos and "Lat" in pos else np.zeros(0)
    lon = np.asarray(pos["Lng"], float) if lat.size else np.zeros(0)
    keep = (lat != 0) | (lon != 0)  # no fix yet
    if not keep.any():  # no POS, or no fix in it
        _ctun_height(rec, tables)
        return
    t, st = _time_s(pos)[keep], _stamp_name(pos, "POS")
    lat, lon = lat[keep], lon[keep]
    n, e = ned_from_geodetic(lat, lon, lat[0], lon[0])
    if "RelHomeAlt" in pos:
        z, zsrc = -np.asarray(pos["RelHomeAlt"], float)[keep], "POS.RelHomeAlt"
    else:
        alt = np.asarray(pos["Alt"], float)[keep]
        z, zsrc = -(alt - alt[0]), "POS.Alt"
    for sig, v, src in (("x_I_m", n, "POS.Lat"), ("y_I_m", e, "POS.Lng"), ("z_I_m", z, zsrc)):
        rec.add(Signal.from_samples(sig, t, v, src, st))
    rec.note(f"position from POS about the first fix ({lat[0]:.7f}, {lon[0]:.7f}); down = -{zsrc.split('.')[1]}")


def _ctun_height(rec, tables):
    """Without XKF1/NKF1 or a POS fix: the height alone from CTUN.Alt (the altitude controller's
    estimate above home, m), down = -Alt, so that heave and attitude-and-height analyses still run."""
    ctun = tables.get("CTUN")
    if not ctun or "Alt" not in ctun:
        return
    t, st = _time_s(ctun), _stamp_name(ctun, "CTUN")
    rec.add(Signal.from_samples("z_I_m", t, -np.asarray(ctun["Alt"], float), "CTUN.Alt", st))
    rec.note("no position (XKF1/NKF1/POS): height only, from CTUN.Alt (down = -Alt)")


def _servo_params(logp) -> dict:
    """SERVOn_MIN/MAX/TRIM/REVERSED renamed RCn_* (the calibration of the servo outputs)."""
    out = {}
    for k, v in logp.items():
        if k.startswith("SERVO") and "_" in k:
            ch, _, what = k[5:].partition("_")
            if ch.isdigit() and what in ("MIN", "MAX", "TRIM", "REVERSED"):
                out[f"RC{ch}_{what}"] = v
    return out


def _inputs(rec, tables, logp, want, chmap, name):
    tried = []
    for msg in (want,) if want else INPUTS:
        tab = tables.get(msg)
        if not tab or "C1" not in tab:
            tried.append(f"{msg}: not in the log")
            continue
        cal = Calibration.from_log_params(logp if msg == "RCIN" else _servo_params(logp))
        pwm = {c: np.asarray(tab[f"C{c}"], float) for c in range(1, 19) if f"C{c}" in tab}
        try:
            sigs = stick_signals(_time_s(tab), pwm, chmap, cal, f"{msg}.C{{ch}}", _stamp_name(tab, msg))
        except LogFormatError as exc:
            tried.append(f"{msg}: {exc}")
            continue
        if not all(s.n for s in sigs):
            tried.append(f"{msg}: no valid PWM on {', '.join(s.name for s in sigs if not s.n)}")
            continue
        use_sticks(rec, sigs, msg, chmap, cal)
        if msg == "RCOU":
            rec.note("input from RCOU: servo outputs taken as sticks channel by channel "
                     "(right for an unmixed swashplate only)")
        return
    no_sticks(rec, name, want, tried)


#: The mixer commands of RATE (TradHeli): roll, pitch, collective, yaw.
_RATE_OUTPUTS = ("ROut", "POut", "AOut", "YOut")


def _actuator_inputs(rec, tables, logp, want, params, name):
    """A TradHeli log's swashplate commands as the input (flightlog.actuators): RATE's mixer commands, else
    RCOU demixed through the log's swashplate; ``want`` RATE or RCOU asks for one of them."""
    from sitl.swashplate import LinkageError, linkage_from_ardupilot, mixer_arrays_to_commands, servo_arrays_to_commands

    try:
        linkage = linkage_from_ardupilot(logp)
    except LinkageError as exc:
        if want in ("RATE", "RCOU"):
            raise LogFormatError(f"{name}: --input {want}: {exc}") from None
        rec.note(f"the swashplate outputs are not used: {exc}")
        return
    rate, rcou = tables.get("RATE"), tables.get("RCOU")
    tried = []
    if want in (None, "RATE"):
        if rate and all(c in rate for c in _RATE_OUTPUTS) and len(rate["ROut"]):
            cmd = mixer_arrays_to_commands(*(np.asarray(rate[c], float) for c in _RATE_OUTPUTS), logp, linkage)
            sigs = actuators.command_sticks(_time_s(rate), cmd, params, "RATE.ROut/POut/AOut/YOut",
                                            _stamp_name(rate, "RATE"))
            actuators.use_actuators(rec, sigs, "RATE", "the attitude controller's mixer commands ROut, POut, AOut, "
                                    "YOut through H_CYC_MAX, H_COL_* and H_COL2YAW", forced=want == "RATE")
            return
        tried.append("RATE: no ROut/POut/AOut/YOut in the log")
    if want in (None, "RCOU"):
        need = [*linkage.swash_channels, linkage.tail_channel]
        if rcou and all(f"C{c}" in rcou for c in need) and len(rcou[f"C{need[0]}"]):
            cmd = servo_arrays_to_commands({c: np.asarray(rcou[f"C{c}"], float) for c in need}, linkage)
            sigs = actuators.command_sticks(_time_s(rcou), cmd, params, "RCOU.C*", _stamp_name(rcou, "RCOU"))
            chans = ", ".join(str(c) for c in linkage.swash_channels)
            actuators.use_actuators(rec, sigs, "RCOU", f"the servo outputs of channels {chans} demixed through the "
                                    f"log's swashplate (H_SW_TYPE {int(logp.get('H_SW_TYPE', 3))}) and the tail "
                                    f"channel {linkage.tail_channel}", forced=want == "RCOU")
            return
        tried.append(f"RCOU: not in the log, or without channels {', '.join(map(str, need))}")
    if want:
        raise LogFormatError(f"{name}: --input {want}: {'; '.join(tried)}")
    rec.note("no swashplate commands in this TradHeli log (" + "; ".join(tried) + "): the sticks are the input")


def use_sticks(rec, sigs, source, chmap, cal=None):
    """Add the four stick signals and say where they came from (meta ``input``, ``channels``, ``calibration``)."""
    for s in sigs:
        rec.add(s)
    rec.meta["input"] = source
    rec.meta["channels"] = dict(zip(("roll", "pitch", "collective", "yaw"), chmap.as_tuple(), strict=True),
                                origin=chmap.origin)
    if cal is not None:
        rec.meta["calibration"] = cal.describe(chmap)


def no_sticks(rec, name, want, tried):
    """No input found: an error naming each source tried when one was asked for, else ``meta["input_tried"]``."""
    if want:
        raise LogFormatError(f"{name}: --input {want}: {'; '.join(tried)}")
    rec.meta["input"] = None
    rec.meta["input_tried"] = tried


def _armed(rec, tables, logp):
    arm = tables.get("ARM")
    if arm and "ArmState" in arm and len(arm["ArmState"]):
        t, v = _time_s(arm), (np.asarray(arm["ArmState"], float) > 0).astype(float)
        src = "ARM.ArmState"
        start = min((s.t_s[0] for s in rec.signals.values() if s.n), default=None)
        if float(logp.get("LOG_DISARMED", 1)) == 0 and v[0] == 0 and start is not None and start < t[0]:
            # logging only while armed (LOG_DISARMED 0): the log opens after the arming's ARM record is
            # written, so a disarm is its first; the vehicle was armed from the log's start
            t, v = np.concatenate(([start], t)), np.concatenate(([1.0], v))
            src += " (armed from the log's start: LOG_DISARMED 0 logs only while armed)"
        rec.add(Signal.from_samples("armed", t, v, src, _stamp_name(arm, "ARM")))
        return
    ev = tables.get("EV")
    if ev and "Id" in ev:
        ids = np.asarray(ev["Id"], int)
        keep = np.isin(ids, (_EV_ARMED, _EV_DISARMED))
        if keep.any():
            rec.add(Signal.from_samples("armed", _time_s(ev)[keep], (ids[keep] == _EV_ARMED).astype(float),
                                        "EV.Id (10 armed, 11 disarmed)", _stamp_name(ev, "EV")))


__all__ = ["INPUTS", "NEEDED", "decode_columns", "log_channel_map", "mean_rate", "no_sticks", "quiet", "read_dataflash",
           "record_dtype", "use_sticks"]
