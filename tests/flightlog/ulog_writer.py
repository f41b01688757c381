"""A small PX4 ULog writer for the tests, written from PX4's published ULog file format.

The format (docs.px4.io, "ULog File Format"), little-endian throughout
---------------------------------------------------------------------
- **Header**, 16 bytes: the magic ``55 4C 6F 67 01 12 35`` ("ULog" 01 12 35), the version byte
  (1), and the uint64 start time in us.
- Then **messages**, each ``uint16 msg_size`` (the payload's size, header excluded), ``uint8 msg_type``
  and the payload:

  - ``B`` flag bits (first message): ``uint8 compat_flags[8]``, ``uint8 incompat_flags[8]``,
    ``uint64 appended_offsets[3]`` (all zero here: no appended data);
  - ``F`` format: ``"name:type field;type field;..."``, types ``int8_t .. uint64_t``, ``float``,
    ``double``, ``bool``, ``char``, arrays ``type[n]``, or another format's name; fields named
    ``_padding*`` are padding;
  - ``I`` info and ``P`` parameter: ``uint8 key_len``, ``key`` = ``"type name"`` (``"int32_t RC_MAP_ROLL"``,
    ``"float RC1_MIN"``, ``"char[n] sys_name"``), then the value's bytes;
  - ``A`` add logged message: ``uint8 multi_id``, ``uint16 msg_id``, the format name (the
    definitions end at the first ``A``);
  - ``D`` data: ``uint16 msg_id`` and one packed instance of the format (the first field is
    ``uint64_t timestamp``, us since boot), without a trailing padding field (the spec: a last
    ``_padding`` field is not logged).

:func:`write_ulog` takes ``{(topic, multi_id): {field: array}}`` in the topics' own units and writes
every sample as one ``D`` message, interleaved in time order. :data:`TOPIC_FORMATS` holds the
topics' definitions (subsets of PX4 v1.14's uORB messages, with their padding);
:func:`ulog_topics` samples a flight record at PX4's logging rates (:data:`ULOG_RATES_HZ`).
"""

from __future__ import annotations

import struct

import numpy as np
from dataflash_writer import SOURCE_RATE_HZ, interleave, stick_pwm

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
#: uORB field types -> numpy.
TYPES = {"int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4",
         "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4", "double": "<f8",
         "bool": "u1", "char": "S1"}

#: Topic definitions: name -> "type field;..." (PX4 v1.14 names and types; fields kept to what a
#: reader needs plus some neighbours, with the logger's trailing padding).
TOPIC_FORMATS = {
    "input_rc": "uint64_t timestamp;uint64_t timestamp_last_signal;uint32_t channel_count;int32_t rssi;"
                "uint16_t rc_lost_frame_count;uint16_t rc_total_frame_count;uint16_t rc_ppm_frame_length;"
                "uint16_t[18] values;bool rc_failsafe;bool rc_lost;uint8_t input_source;int8_t link_quality;"
                "uint8_t[6] _padding0",
    "manual_control_setpoint": "uint64_t timestamp;uint64_t timestamp_sample;float roll;float pitch;float yaw;"
                               "float throttle;float flaps;float aux1;float aux2;uint16_t buttons;bool valid;"
                               "uint8_t data_source;bool sticks_moving;uint8_t[7] _padding0",
    "actuator_outputs": "uint64_t timestamp;uint32_t noutputs;float[16] output;uint8_t[4] _padding0",
    "vehicle_attitude": "uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;"
                        "uint8_t quat_reset_counter;uint8_t[7] _padding0",
    "vehicle_angular_velocity": "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;float[3] xyz_derivative",
    "vehicle_local_position": "uint64_t timestamp;uint64_t timestamp_sample;float x;float y;float z;float vx;"
                              "float vy;float vz;float heading;bool xy_valid;bool z_valid;bool v_xy_valid;"
                              "bool v_z_valid;uint8_t[4] _padding0",
    "sensor_combined": "uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
                       "int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;"
                       "uint32_t accelerometer_integral_dt;uint8_t accelerometer_clipping;uint8_t gyro_clipping;"
                       "uint8_t accel_calibration_count;uint8_t gyro_calibration_count",
    "vehicle_status": "uint64_t timestamp;uint64_t armed_time;uint8_t arming_state;uint8_t nav_state;"
                      "uint8_t vehicle_type;uint8_t[5] _padding0",
}
#: manual_control_setpoint before PX4 v1.14: x (pitch, forward +), y (roll), z (throttle 0..1), r (yaw).
MANUAL_CONTROL_LEGACY = ("uint64_t timestamp;uint64_t timestamp_sample;float x;float y;float z;float r;"
                         "float flaps;float aux1;float aux2;bool valid;uint8_t data_source;uint8_t[6] _padding0")


def _fields(fmt: str) -> list:
    """[(name, numpy dtype)] of a format string."""
    out = []
    for item in filter(None, fmt.split(";")):
        typ, name = item.split(" ")
        n = 0
        if "[" in typ:
            typ, n = typ[:typ.index("[")], int(typ[typ.index("[") + 1:-1])
        out.append((name, (TYPES[typ], (n,)) if n else TYPES[typ]))
    return out


def _message(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _keyed(kind: bytes, typ: str, name: str, value: bytes) -> bytes:
    key = f"{typ} {name}".encode()
    return _message(kind, bytes((len(key),)) + key + value)


def write_ulog(path, topics: dict, params: dict | None = None, *, formats: dict | None = None,
               info: dict | None = None, start_us: int = 0) -> None:
    """Write a ULog.

    Parameters
    ----------
    path : path
        Output file.
    topics : dict
        ``{(topic, multi_id): {field: array}}``; ``timestamp`` (us since boot) required; array fields
        as (n, size) arrays; missing fields are zero.
    params : dict, optional
        ``{name: value}``: ``int`` values as ``int32_t`` parameters, others as ``float``.
    formats : dict, optional
        Overrides of :data:`TOPIC_FORMATS` (e.g. ``{"manual_control_setpoint": MANUAL_CONTROL_LEGACY}``).
    info : dict, optional
        ``{key: str}`` info messages (default: sys_name "PX4", ver_hw "HELI_SITL_TEST").
    """
    fmts = dict(TOPIC_FORMATS, **(formats or {}))
    out = [MAGIC, bytes((VERSION,)), struct.pack("<Q", start_us)]
    out.append(_message(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0)))
    for k, v in (info or {"sys_name": "PX4", "ver_hw": "HELI_SITL_TEST"}).items():
        b = v.encode()
        out.append(_keyed(b"I", f"char[{len(b)}]", k, b))
    for name in dict.fromkeys(t for t, _ in topics):
        out.append(_message(b"F", f"{name}:{fmts[name]}".encode()))
    for k, v in (params or {}).items():
        if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
            out.append(_keyed(b"P", "int32_t", k, struct.pack("<i", int(v))))
        else:
            out.append(_keyed(b"P", "float", k, struct.pack("<f", float(v))))
    blocks, stamps = [], []
    for msg_id, ((name, multi_id), cols) in enumerate(topics.items()):
        out.append(_message(b"A", struct.pack("<BH", multi_id, msg_id) + name.encode()))
        fields = _fields(fmts[name])
        while fields and fields[-1][0].startswith("_padding"):
            fields.pop()
        dt = np.dtype([("size", "<u2"), ("kind", "u1"), ("msg_id", "<u2")] + fields)
        n = len(cols["timestamp"])
        arr = np.zeros(n, dt)
        arr["size"], arr["kind"], arr["msg_id"] = dt.itemsize - 3, ord("D"), msg_id
        for field, v in cols.items():
            arr[field] = v
        blocks.append(arr.view(np.uint8).reshape(n, dt.itemsize))
        stamps.append(np.asarray(cols["timestamp"], np.int64))
    with open(path, "wb") as f:
        f.write(b"".join(out))
        f.write(interleave(blocks, stamps).tobytes())


# ----------------------------------------------------------------------------- from a flight record

#: PX4-like logging rates (Hz) for the written logs. The default logger profile logs input_rc at
#: 2 Hz and actuator_outputs at 10 Hz, too slow to identify anything; the system-identification
#: profile logs at full rate, which for the 50 Hz source is 50 Hz for every topic here;
#: vehicle_local_position 50 Hz (PX4 logs it at 10 Hz by default, 100 Hz with that profile).
ULOG_RATES_HZ = {"input_rc": 50, "manual_control_setpoint": 50, "actuator_outputs": 50, "vehicle_attitude": 50,
                 "vehicle_angular_velocity": 50, "vehicle_local_position": 50, "sensor_combined": 50}
#: sample time = timestamp - this (us): the publication comes a little after the sample.
SAMPLE_LAG_US = 1000


def quaternion_from_euler(roll, pitch, yaw):
    """Unit quaternions (w, x, y, z), body to NED, of ZYX Euler angles (rad), as (n, 4)."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


def _take(sig, rate_hz):
    k = max(1, int(round(SOURCE_RATE_HZ / rate_hz)))
    return sig.t_s[::k], sig.values[::k]


def _us(t_s):
    return np.round(np.asarray(t_s) * 1e6).astype(np.int64)


def ulog_topics(rec, rates_hz=None, channels=(1, 2, 3, 4), cal=None, legacy_manual=False, second_instance=False):
    """``{(topic, multi_id): {field: array}}`` of a flight record at :data:`ULOG_RATES_HZ`.

    Stamps: ``timestamp_sample`` = the source stamp, ``timestamp`` = it + :data:`SAMPLE_LAG_US`
    (sensor_combined: ``timestamp`` = the source stamp, accelerometer relative stamp 0). input_rc
    carries the sticks as PWM on ``channels`` with ``cal`` ({axis: (min, trim, max, reversed)});
    actuator_outputs the same PWM + 10 us; manual_control_setpoint the sticks in PX4's convention
    (v1.14: pitch = -stick_pitch, throttle = 2 collective - 1; ``legacy_manual``: x = -stick_pitch,
    y, z = collective, r). ``second_instance`` adds multi_id 1 of vehicle_attitude and
    actuator_outputs holding other values.
    """
    r = dict(ULOG_RATES_HZ, **(rates_hz or {}))
    cal = cal or {}
    out = {}
    t, _ = _take(rec["stick_roll"], r["input_rc"])
    n = t.size
    vals = np.full((n, 18), 1500, np.uint16)
    outs = np.zeros((n, 16))
    k = max(1, int(round(SOURCE_RATE_HZ / r["input_rc"])))
    for axis, ch in zip(("roll", "pitch", "collective", "yaw"), channels, strict=True):
        pwm = stick_pwm(rec, axis, cal.get(axis, (1000.0, 1500.0, 2000.0, False)))[::k]
        vals[:, ch - 1] = pwm
        outs[:, ch - 1] = pwm + 10
    out[("input_rc", 0)] = {"timestamp": _us(t), "timestamp_last_signal": _us(t), "channel_count": np.full(n, 18),
                            "values": vals, "rssi": np.full(n, 100), "input_source": np.full(n, 3)}
    out[("actuator_outputs", 0)] = {"timestamp": _us(t), "noutputs": np.full(n, 8), "output": outs}
    if second_instance:
        out[("actuator_outputs", 1)] = {"timestamp": _us(t) + 1, "noutputs": np.full(n, 8),
                                        "output": np.full((n, 16), 900.0)}
    sticks = {a: rec[f"stick_{a}"].values[::k] for a in ("roll", "pitch", "collective", "yaw")}
    if legacy_manual:
        mc = {"x": -sticks["pitch"], "y": sticks["roll"], "z": sticks["collective"], "r": sticks["yaw"]}
    else:
        mc = {"roll": sticks["roll"], "pitch": -sticks["pitch"], "yaw": sticks["yaw"],
              "throttle": 2.0 * sticks["collective"] - 1.0}
    out[("manual_control_setpoint", 0)] = dict(mc, timestamp=_us(t) + SAMPLE_LAG_US, timestamp_sample=_us(t),
                                               valid=np.ones(n), data_source=np.ones(n))
    t, roll = _take(rec["roll_rad"], r["vehicle_attitude"])
    q = quaternion_from_euler(roll, _take(rec["pitch_rad"], r["vehicle_attitude"])[1],
                              _take(rec["yaw_rad"], r["vehicle_attitude"])[1])
    out[("vehicle_attitude", 0)] = {"timestamp": _us(t) + SAMPLE_LAG_US, "timestamp_sample": _us(t), "q": q}
    if second_instance:
        out[("vehicle_attitude", 1)] = {"timestamp": _us(t) + SAMPLE_LAG_US, "timestamp_sample": _us(t),
                                        "q": np.tile([0.0, 1.0, 0.0, 0.0], (t.size, 1))}
    t, p = _take(rec["p_B_rad_s"], r["vehicle_angular_velocity"])
    xyz = np.stack([p, _take(rec["q_B_rad_s"], r["vehicle_angular_velocity"])[1],
                    _take(rec["r_B_rad_s"], r["vehicle_angular_velocity"])[1]], axis=1)
    out[("vehicle_angular_velocity", 0)] = {"timestamp": _us(t) + SAMPLE_LAG_US, "timestamp_sample": _us(t),
                                            "xyz": xyz}
    t, x = _take(rec["x_I_m"], r["vehicle_local_position"])
    out[("vehicle_local_position", 0)] = {
        "timestamp": _us(t) + SAMPLE_LAG_US, "timestamp_sample": _us(t), "x": x,
        "y": _take(rec["y_I_m"], r["vehicle_local_position"])[1],
        "z": _take(rec["z_I_m"], r["vehicle_local_position"])[1], "xy_valid": np.ones(t.size),
        "z_valid": np.ones(t.size)}
    t, _ = _take(rec["gyro_x_B_rad_s"], r["sensor_combined"])
    g = np.stack([_take(rec[f"gyro_{a}_B_rad_s"], r["sensor_combined"])[1] for a in "xyz"], axis=1)
    a = np.stack([_take(rec[f"accel_{a}_B_m_s2"], r["sensor_combined"])[1] for a in "xyz"], axis=1)
    out[("sensor_combined", 0)] = {"timestamp": _us(t), "gyro_rad": g, "accelerometer_m_s2": a,
                                   "accelerometer_timestamp_relative": np.zeros(t.size),
                                   "gyro_integral_dt": np.full(t.size, 20000),
                                   "accelerometer_integral_dt": np.full(t.size, 20000)}
    t0 = _us([rec["roll_rad"].t_s[0]])
    out[("vehicle_status", 0)] = {"timestamp": t0, "armed_time": t0, "arming_state": [2], "vehicle_type": [2]}
    return out


def ulog_params(channels=(1, 2, 3, 4), cal=None, rcmap=True):
    """PX4 parameters: RCn_MIN/TRIM/MAX (float), RCn_REV (float, -1 reversed), RC_MAP_* (int32)."""
    out = {"MAV_SYS_ID": 1, "SDLOG_PROFILE": 1 | 8}
    for axis, ch in zip(("roll", "pitch", "collective", "yaw"), channels, strict=True):
        lo, tr, hi, rev = (cal or {}).get(axis, (1000.0, 1500.0, 2000.0, False))
        out.update({f"RC{ch}_MIN": float(lo), f"RC{ch}_TRIM": float(tr), f"RC{ch}_MAX": float(hi),
                    f"RC{ch}_REV": -1.0 if rev else 1.0})
    if rcmap:
        out.update(RC_MAP_ROLL=int(channels[0]), RC_MAP_PITCH=int(channels[1]), RC_MAP_THROTTLE=int(channels[2]),
                   RC_MAP_YAW=int(channels[3]))
    return out
