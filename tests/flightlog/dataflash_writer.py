"""A small ArduPilot DataFlash writer for the tests, written from the format, and the tests' one simulated flight.

The DataFlash format (ArduPilot ``libraries/AP_Logger``, ``LogStructure.h``)
---------------------------------------------------------------------------
A binary log (``.bin``) is a stream of records, each ``0xA3 0x95 <type>`` followed by the
fields of that type packed little-endian without padding. Type 128 is ``FMT`` (``BBnNZ``:
Type, Length (bytes including the 3-byte header), Name char[4], Format char[16], Columns char[64]),
which defines every other type, itself included. ``UNIT`` (``QbZ``) and ``MULT`` (``Qbd``) name the
unit and multiplier characters and ``FMTU`` (``QBNN``: TimeUS, FmtType, UnitIds, MultIds) gives each
type's units and multipliers, one character per column (``#`` marks an instance column).
Format characters: ``b B h H i I q Q f d`` as in C; ``n N Z`` char[4/16/64]; ``c C e E`` int16 /
uint16 / int32 / uint32 holding value x 100; ``L`` int32 latitude / longitude in 1e-7 deg;
``M`` uint8 flight mode.

The text form (``.log``, what ``mavlogdump`` prints) has one line per record:
``NAME, v1, v2, ...`` with the values in their physical units (the ``x 100`` and ``1e-7``
already applied), FMT lines included.

:func:`write_dataflash` writes either form from ``{message: {column: array}}`` in physical units
(ATT in degrees, RATE in deg/s, IMU in rad/s and m/s^2, POS in degrees and metres, RCIN/RCOU in us),
with ``TimeUS`` in microseconds since boot. Records are interleaved in time order, as the
vehicle's logger writes them.

The simulated flight
--------------------
:func:`truth_flight` flies the real vehicle headless on the roll stand (roll and yaw stick
sines, with a collective step) and reads its tlog through :func:`flightlog.read_log`:
the canonical signals every other format here is written from.
:func:`dataflash_messages` samples them at ArduPilot's usual rates (:data:`DF_RATES_HZ`).
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

HEAD = b"\xa3\x95"
FMT_TYPE = 128

#: struct code and multiplier of each format character (the multiplier is what a reader applies).
FORMAT_CHARS = {
    "b": ("b", None), "B": ("B", None), "h": ("h", None), "H": ("H", None), "i": ("i", None),
    "I": ("I", None), "q": ("q", None), "Q": ("Q", None), "f": ("f", None), "d": ("d", None),
    "n": ("4s", None), "N": ("16s", None), "Z": ("64s", None), "M": ("B", None),
    "c": ("h", 0.01), "C": ("H", 0.01), "e": ("i", 0.01), "E": ("I", 0.01), "L": ("i", 1e-7),
}

#: Unit characters used below (LogStructure.h's log_Units).
UNITS = {"-": "", "#": "instance", "s": "s", "d": "deg", "k": "deg/s", "E": "rad/s", "o": "m/s/s",
         "m": "m", "D": "deglatitude", "U": "deglongitude", "Y": "us", "O": "degC", "z": "Hz"}
#: Multiplier characters used below (log_Multipliers).
MULTS = {"-": 0.0, "?": 1.0, "0": 1.0, "B": 1e-2, "F": 1e-6, "G": 1e-7}

_C14 = ",".join(f"C{i}" for i in range(1, 15))
#: name -> (type id, format, columns, units, multipliers), as ArduPilot 4.x logs them.
FORMATS = {
    "FMT": (FMT_TYPE, "BBnNZ", "Type,Length,Name,Format,Columns", None, None),
    "UNIT": (177, "QbZ", "TimeUS,Id,Label", "s--", "F--"),
    "MULT": (178, "Qbd", "TimeUS,Id,Mult", "s--", "F--"),
    "FMTU": (179, "QBNN", "TimeUS,FmtType,UnitIds,MultIds", "s---", "F---"),
    "MSG": (91, "QZ", "TimeUS,Message", "s-", "F-"),
    "PARM": (64, "QNff", "TimeUS,Name,Value,Default", "s---", "F---"),
    "ARM": (62, "QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method", "s----", "F----"),
    "RCIN": (65, "Q" + "H" * 14, "TimeUS," + _C14, "s" + "Y" * 14, "F" + "-" * 14),
    "RCOU": (66, "Q" + "H" * 14, "TimeUS," + _C14, "s" + "Y" * 14, "F" + "-" * 14),
    # ATT with the classic centidegree fields (c: int16 x 100, C: uint16 x 100)
    "ATT": (35, "QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
            "sddddhhdh-", "F---------"),
    "RATE": (82, "Q" + "f" * 12, "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut",
             "skk-kk-kk-oo-", "F000000000000"),
    "IMU": (27, "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz",
            "s#EEEooo--O--zz", "F--------------"),
    "POS": (88, "QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt", "sDUmmm", "FGG000"),
    # ArduCopter's altitude controller (Alt: its height estimate above home, m)
    "CTUN": (42, "Qffffffefffhh", "TimeUS,ThI,ABst,ThO,ThH,DAlt,Alt,BAlt,DSAlt,SAlt,TAlt,DCRt,CRt",
             "s----mmmmmmnn", "F----00B000BB"),
    "XKF1": (160, "QBccCfffffffccce", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH",
             "s#ddhnnnnmmmkkkm", "F-BBB0000000BBBB"),
}
#: ATT with float fields, as ArduPilot 4.5 and later log it.
ATT_FLOAT = (35, "Q" + "f" * 8 + "B", FORMATS["ATT"][2], FORMATS["ATT"][3], "F" + "-" * 9)


def record_struct(fmt: str) -> struct.Struct:
    return struct.Struct("<" + "".join(FORMAT_CHARS[c][0] for c in fmt))


def _text_value(c: str, v) -> str:
    """One physical value as the text form prints it (quantised like the binary field)."""
    code, mult = FORMAT_CHARS[c]
    if code.endswith("s"):
        return v if isinstance(v, str) else bytes(v).rstrip(b"\0").decode("ascii")
    if mult is not None:
        q = round(float(v) / mult)
        return f"{q * mult:.7f}" if c == "L" else f"{q * mult:.2f}"
    if code == "f":
        return repr(float(np.float32(v)))
    if code == "d":
        return repr(float(v))
    return str(int(v))


def _columns(fmtspec, values: dict, n: int) -> list:
    """Per column, an array or list of n values (missing columns are zero / empty)."""
    _, fmt, cols, _, _ = fmtspec
    out = []
    for c, name in zip(fmt, cols.split(","), strict=True):
        v = values.get(name)
        if v is None:
            v = [""] * n if FORMAT_CHARS[c][0].endswith("s") else np.zeros(n)
        elif not isinstance(v, (list, tuple)) and np.ndim(v) == 0:
            v = [v] * n
        out.append(v)
    return out


def _np_code(c: str) -> str:
    code = FORMAT_CHARS[c][0]
    return {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8", "Q": "<u8",
            "f": "<f4", "d": "<f8"}.get(code, "S" + code[:-1] if code.endswith("s") else code)


def _pack(tid: int, fmt: str, columns: list, n: int) -> np.ndarray:
    """(n, record length) uint8: n records of one type, header included (vectorised)."""
    dt = np.dtype([("h1", "u1"), ("h2", "u1"), ("id", "u1")] + [(f"f{i}", _np_code(c)) for i, c in enumerate(fmt)])
    arr = np.zeros(n, dt)
    arr["h1"], arr["h2"], arr["id"] = HEAD[0], HEAD[1], tid
    for i, (c, v) in enumerate(zip(fmt, columns, strict=True)):
        code, mult = FORMAT_CHARS[c]
        if code.endswith("s"):
            arr[f"f{i}"] = [x.encode("ascii") if isinstance(x, str) else bytes(x) for x in v]
        elif mult is not None:
            arr[f"f{i}"] = np.round(np.asarray(v, float) / mult)
        else:
            arr[f"f{i}"] = np.asarray(v)
    return arr.view(np.uint8).reshape(n, dt.itemsize)


def write_dataflash(path, messages: dict, params: dict | None = None, *, text: bool = False,
                    formats: dict | None = None, message: str = "ArduCopter V4.5.7 (heli-sitl test writer)",
                    fmtu: bool = True) -> None:
    """Write a DataFlash log.

    Parameters
    ----------
    path : path
        Output file.
    messages : dict
        ``{name: {column: array}}``, each with ``TimeUS`` (us since boot); physical units (module docs).
    params : dict, optional
        ``{name: value}`` written as PARM records at the first stamp (as the logger does at start).
    text : bool
        The text ``.log`` form instead of binary.
    formats : dict, optional
        Overrides of :data:`FORMATS` entries (e.g. ``{"ATT": ATT_FLOAT}``).
    fmtu : bool
        Write UNIT, MULT and FMTU records.
    """
    fmts = dict(FORMATS, **(formats or {}))
    t_first = min((int(np.min(m["TimeUS"])) for m in messages.values() if len(m["TimeUS"])), default=0)
    head = ["FMT"] + (["UNIT", "MULT", "FMTU"] if fmtu else []) + ["MSG", "PARM"] + \
        [n for n in messages if n not in ("FMT", "UNIT", "MULT", "FMTU", "MSG", "PARM")]
    # the preamble: formats, units, the firmware message, parameters; then the data in time order
    pre = [("FMT", [fmts[n][0], 3 + record_struct(fmts[n][1]).size, n, fmts[n][1], fmts[n][2]]) for n in head]
    if fmtu:
        pre += [("UNIT", [t_first, ord(k), label]) for k, label in UNITS.items()]
        pre += [("MULT", [t_first, ord(k), mult]) for k, mult in MULTS.items()]
        pre += [("FMTU", [t_first, fmts[n][0], fmts[n][3], fmts[n][4]]) for n in head[1:]]
    pre.append(("MSG", [t_first, message]))
    pre += [("PARM", [t_first, k, float(v), float(v)]) for k, v in (params or {}).items()]
    data = {name: (np.asarray(cols["TimeUS"], np.int64), _columns(fmts[name], cols, len(cols["TimeUS"])))
            for name, cols in messages.items() if name != "PARM"}
    if text:
        rows = [(name, vals) for name, vals in pre]
        order = sorted(((int(t[i]), k, i) for k, (name, (t, _)) in enumerate(data.items()) for i in range(t.size)))
        names = list(data)
        rows += [(names[k], [a[i] for a in data[names[k]][1]]) for _, k, i in order]
        with open(path, "w") as f:
            for name, vals in rows:
                text = [_text_value(c, v) for c, v in zip(fmts[name][1], vals, strict=True)]
                f.write(", ".join([name] + text) + "\n")
        return
    chunks = [_pack(fmts[name][0], fmts[name][1], [[v] for v in vals], 1).reshape(-1) for name, vals in pre]
    blocks = [_pack(fmts[name][0], fmts[name][1], cols, t.size) for name, (t, cols) in data.items()]
    out = interleave(blocks, [t for t, _ in data.values()])
    with open(path, "wb") as f:
        for c in chunks:
            f.write(c.tobytes())
        f.write(out.tobytes())


def interleave(blocks: list, stamps: list) -> np.ndarray:
    """One byte stream of several record types, in time order (ties: block order, then record order).

    ``blocks``: per type, (n, record length) uint8 records; ``stamps``: per type, (n,) int stamps.
    """
    if not blocks:
        return np.zeros(0, np.uint8)
    t = np.concatenate(stamps)
    kind = np.concatenate([np.full(b.shape[0], k) for k, b in enumerate(blocks)])
    lengths = np.concatenate([np.full(b.shape[0], b.shape[1]) for b in blocks])
    order = np.lexsort((np.arange(t.size), kind, t))
    start = np.zeros(t.size, np.int64)
    start[order] = np.concatenate([[0], np.cumsum(lengths[order])[:-1]])
    out = np.zeros(int(lengths.sum()), np.uint8)
    first = 0
    for b in blocks:
        s = start[first:first + b.shape[0]]
        out[s[:, None] + np.arange(b.shape[1])] = b
        first += b.shape[0]
    return out


# ----------------------------------------------------------------------------- the simulated flight

#: ArduPilot-like rates chosen for the written logs (Hz): ATT and RATE at the fast attitude logging
#: rate the source allows (50 Hz: the vehicle's telemetry), IMU 50 Hz, RCIN / RCOU 50 Hz (every
#: frame of the 50 Hz source, so the held sticks lose nothing), POS and XKF1 at 10 Hz.
DF_RATES_HZ = {"RCIN": 50, "RCOU": 50, "ATT": 50, "RATE": 50, "IMU": 50, "POS": 10, "XKF1": 10}
#: The home the vehicle flies from (its DEFAULT_HOME): lat, lon (deg), alt (m AMSL).
HOME = (42.2936, -83.7166, 256.0)
SOURCE_RATE_HZ = 50.0
FLIGHT_S = 6.0

_FLIGHT = {}


def truth_flight(tmp_dir):
    """``(tlog path, FlightRecord, params)`` of one short roll-stand flight of the real vehicle.

    Flown once per process (later calls return the first flight, whatever ``tmp_dir``). Inputs:
    roll stick 0.25 sin(2 pi 0.8 t), yaw stick 0.15 sin(2 pi 0.35 t) about trim, collective trim
    + 0.05 from 3 s. The record is what :func:`flightlog.read_log` gives for its tlog.
    """
    if "flight" not in _FLIGHT:
        import flightlog
        from mavlink_bridge.headless import simulate
        from sitl.params import load_params
        from sitl.sticks import sticks_to_pwm
        from sitl.trim import trim_hover

        params = load_params()
        base = dict(trim_hover(params, stand="roll").sticks)

        def pilot(tel):
            t = tel.time_s
            s = dict(base)
            s["roll"] = base["roll"] + 0.25 * np.sin(2 * np.pi * 0.8 * t)
            s["yaw"] = base["yaw"] + 0.15 * np.sin(2 * np.pi * 0.35 * t)
            s["collective"] = base["collective"] + (0.05 if t >= 3.0 else 0.0)
            return {ch: round(us) for ch, us in sticks_to_pwm(s, params).items()}

        path = f"{tmp_dir}/truth.tlog"
        simulate(params, None, tlog=path, stand="roll", duration_s=FLIGHT_S, input_provider=pilot)
        _FLIGHT["flight"] = (path, flightlog.read_log(path), params)
    return _FLIGHT["flight"]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """The fixture of :func:`truth_flight` (import it into a test module)."""
    return truth_flight(tmp_path_factory.mktemp("flight"))


def values_at(src, t):
    """A source signal's values at stamps ``t``, each of which must be within 1 us of one of its stamps."""
    i = np.clip(np.searchsorted(src.t_s, np.asarray(t) - 1e-6), 0, src.n - 1)
    assert np.max(np.abs(src.t_s[i] - t)) < 1e-6, "stamps not on the source's"
    return src.values[i]


def assert_sticks_match(rec, src, atol):
    """The four sticks of ``rec`` equal the source's at their stamps, within ``atol``."""
    for axis in ("roll", "pitch", "collective", "yaw"):
        s = rec[f"stick_{axis}"]
        np.testing.assert_allclose(s.values, values_at(src[f"stick_{axis}"], s.t_s), atol=atol, err_msg=axis)


def decimate(sig, rate_hz, source_rate_hz=SOURCE_RATE_HZ):
    """(t_s, values) of every k-th sample of a signal, k = source rate / rate (exact samples, no interpolation)."""
    k = max(1, int(round(source_rate_hz / rate_hz)))
    return sig.t_s[::k], sig.values[::k]


def stick_pwm(rec, axis, cal=(1000.0, 1500.0, 2000.0, False)):
    """The PWM (us, integer) that gives a record's normalised stick with calibration (min, trim, max, reversed)."""
    lo, tr, hi, rev = cal
    s = rec[f"stick_{axis}"].values
    s = -s if rev and axis != "collective" else (1.0 - s if rev else s)
    if axis == "collective":
        us = lo + s * (hi - lo)
    else:
        us = np.where(s >= 0, tr + s * (hi - tr), tr + s * (tr - lo))
    return np.round(us)


def _us(t_s):
    return np.round(np.asarray(t_s) * 1e6).astype(np.int64)


def dataflash_messages(rec, rates_hz=None, channels=(1, 2, 3, 4), cal=None, xkf1=False, imu_instances=1,
                       pos=True, ctun=False):
    """``{message: {column: array}}`` of a record at ArduPilot's rates (:data:`DF_RATES_HZ`).

    ``channels``: RCIN channels of roll, pitch, collective, yaw. ``cal``: ``{axis: (min, trim, max,
    reversed)}`` used to turn the sticks into PWM (default 1000/1500/2000). RCOU carries the same
    PWM + 10 us. ``imu_instances`` > 1 adds IMU instances whose values are offset by 100 x instance.
    ``pos=False`` leaves POS out; ``ctun`` adds CTUN (at the POS rate) with Alt = height above home.
    """
    r = dict(DF_RATES_HZ, **(rates_hz or {}))
    cal = cal or {}
    out = {}
    k = max(1, int(round(SOURCE_RATE_HZ / r["RCIN"])))
    t_rc = rec["stick_roll"].t_s[::k]
    rcin = {"TimeUS": _us(t_rc)}
    rcou = {"TimeUS": _us(t_rc)}
    for axis, ch in zip(("roll", "pitch", "collective", "yaw"), channels, strict=True):
        pwm = stick_pwm(rec, axis, cal.get(axis, (1000.0, 1500.0, 2000.0, False)))[::k]
        rcin[f"C{ch}"] = pwm
        rcou[f"C{ch}"] = pwm + 10
    for ch in range(1, 15):
        rcin.setdefault(f"C{ch}", np.full(t_rc.size, 1500.0))
        rcou.setdefault(f"C{ch}", np.zeros(t_rc.size))
    out["RCIN"], out["RCOU"] = rcin, rcou
    t, roll = decimate(rec["roll_rad"], r["ATT"])
    _, pitch = decimate(rec["pitch_rad"], r["ATT"])
    _, yaw = decimate(rec["yaw_rad"], r["ATT"])
    out["ATT"] = {"TimeUS": _us(t), "Roll": np.degrees(roll), "Pitch": np.degrees(pitch),
                  "Yaw": np.degrees(yaw) % 360.0, "DesRoll": np.degrees(roll)}
    t, p = decimate(rec["p_B_rad_s"], r["RATE"])
    out["RATE"] = {"TimeUS": _us(t), "R": np.degrees(p),
                   "P": np.degrees(decimate(rec["q_B_rad_s"], r["RATE"])[1]),
                   "Y": np.degrees(decimate(rec["r_B_rad_s"], r["RATE"])[1])}
    t, _ = decimate(rec["accel_x_B_m_s2"], r["IMU"])
    imu = {"TimeUS": _us(t), "I": np.zeros(t.size)}
    for col, name in (("GyrX", "gyro_x_B_rad_s"), ("GyrY", "gyro_y_B_rad_s"), ("GyrZ", "gyro_z_B_rad_s"),
                      ("AccX", "accel_x_B_m_s2"), ("AccY", "accel_y_B_m_s2"), ("AccZ", "accel_z_B_m_s2")):
        imu[col] = decimate(rec[name], r["IMU"])[1]
    if imu_instances > 1:  # instances interleaved at the same stamps, as the logger writes them
        parts = [{c: (v + 100.0 * i if c not in ("TimeUS", "I") else (np.full(t.size, i) if c == "I" else v))
                  for c, v in imu.items()} for i in range(imu_instances)]
        imu = {c: np.stack([p[c] for p in parts], axis=1).reshape(-1) for c in imu}
    out["IMU"] = imu
    from sitl.geodesy import geodetic_from_ned

    t, x = decimate(rec["x_I_m"], r["POS"])
    y = decimate(rec["y_I_m"], r["POS"])[1]
    z = decimate(rec["z_I_m"], r["POS"])[1]
    lat, lon = geodetic_from_ned(x, y, HOME[0], HOME[1])
    if pos:
        out["POS"] = {"TimeUS": _us(t), "Lat": lat, "Lng": lon, "Alt": HOME[2] - z, "RelHomeAlt": -z,
                      "RelOriginAlt": -z}
    if ctun:
        zeros = np.zeros(t.size)
        out["CTUN"] = {"TimeUS": _us(t), "ThI": zeros, "ABst": zeros, "ThO": zeros, "ThH": zeros, "DAlt": -z,
                       "Alt": -z, "BAlt": -z, "DSAlt": zeros, "SAlt": zeros, "TAlt": zeros, "DCRt": zeros,
                       "CRt": zeros}
    if xkf1:
        t, x = decimate(rec["x_I_m"], r["XKF1"])
        out["XKF1"] = {"TimeUS": np.repeat(_us(t), 2), "C": np.tile([0, 1], t.size),
                       "PN": np.repeat(x, 2) + np.tile([0.0, 50.0], t.size),
                       "PE": np.repeat(decimate(rec["y_I_m"], r["XKF1"])[1], 2),
                       "PD": np.repeat(decimate(rec["z_I_m"], r["XKF1"])[1], 2)}
    out["ARM"] = {"TimeUS": _us([rec["roll_rad"].t_s[0]]), "ArmState": [1]}
    return out


def dataflash_params(channels=(1, 2, 3, 4), cal=None, rcmap=True):
    """PARM values: RCn_MIN/TRIM/MAX/REVERSED per ``cal`` ({axis: (min, trim, max, reversed)}), RCMAP_*."""
    out = {"SYSID_THISMAV": 1.0, "LOG_BITMASK": 176126.0}
    for axis, ch in zip(("roll", "pitch", "collective", "yaw"), channels, strict=True):
        lo, tr, hi, rev = (cal or {}).get(axis, (1000.0, 1500.0, 2000.0, False))
        out.update({f"RC{ch}_MIN": lo, f"RC{ch}_TRIM": tr, f"RC{ch}_MAX": hi, f"RC{ch}_REVERSED": float(rev)})
    if rcmap:
        out.update(RCMAP_ROLL=channels[0], RCMAP_PITCH=channels[1], RCMAP_THROTTLE=channels[2],
                   RCMAP_YAW=channels[3])
    return out
