"""PX4 ULogs (``.ulg``) as a :class:`~flightlog.record.FlightRecord`, through pyulog.

pyulog parses the header, the definitions and every message but the data ('D') ones, which are
decoded in bulk into pyulog's own structures (see "bulk reading" below; the tests pin the result
equal to pyulog's own reading), falling back to pyulog for the rest of a file where it is damaged.

Only the topics below are parsed (pyulog's ``message_name_filter_list``), instance
(``multi_id``) 0 of each. Stamps: ``timestamp_sample`` where the topic has it (when the
sensor sampled), else ``timestamp`` (when it was published); both are us since boot, the
record's clock.

- **Sticks** (:data:`INPUTS`, default the first present):

  - ``input_rc.values[0..17]``: PWM, channel n = ``values[n-1]``, mapped straight through; the
    channel map is ``channels``, else the log's ``RC_MAP_ROLL/PITCH/THROTTLE/YAW`` (0 = unassigned:
    then the model's ``[sticks]`` channels, else 1..4); the normalisation uses the log's
    ``RCn_MIN/TRIM/MAX/REV`` (REV -1 = reversed). Samples flagged ``rc_lost`` are dropped.
  - ``manual_control_setpoint``, already normalised by PX4. PX4 v1.14 and later: ``roll`` (+ right),
    ``pitch`` (+ stick forward = nose down, so the record's pitch stick is ``-pitch``), ``yaw``
    (+ nose right), ``throttle`` -1..1 (collective = (throttle + 1) / 2). Earlier PX4: ``x`` (forward
    +: pitch stick ``-x``), ``y`` (roll), ``z`` (throttle 0..1, the collective), ``r`` (yaw).
    NaN (channel not available) samples are dropped.
  - ``actuator_outputs.output[0..15]``: output values (PWM us) taken as sticks channel by channel
    (1000/1500/2000 us; right for an unmixed swashplate only).
- **Attitude**: ``vehicle_attitude.q[0..3]`` (w, x, y, z, body to NED) -> ZYX Euler angles.
- **Body rates**: ``vehicle_angular_velocity.xyz[0..2]`` (rad/s), else ``sensor_combined.gyro_rad``.
- **Position**: ``vehicle_local_position.x/y/z`` (local NED, m, about PX4's local origin); samples
  with ``xy_valid`` / ``z_valid`` false are dropped.
- **IMU**: ``sensor_combined.accelerometer_m_s2[0..2]`` (stamped ``timestamp`` +
  ``accelerometer_timestamp_relative``) and ``gyro_rad[0..2]``.
- **Armed**: ``vehicle_status.arming_state == 2`` (ARMED).
"""

from __future__ import annotations

import functools
import os
import struct

import numpy as np
from numba import njit

from flightlog import vehicle
from flightlog.channels import Calibration, ChannelMap, stick_signals
from flightlog.dataflash import log_channel_map, mean_rate, no_sticks, quiet, use_sticks
from flightlog.mavlink import euler_from_quaternion
from flightlog.record import FlightRecord, LogFormatError, Signal, read_head
from flightlog.tlog import gather_rows

#: Stick sources, in the default order.
INPUTS = ("input_rc", "manual_control_setpoint", "actuator_outputs")
#: The topics parsed.
TOPICS = INPUTS + ("vehicle_attitude", "vehicle_angular_velocity", "vehicle_local_position", "sensor_combined",
                   "vehicle_status")
_MAGIC = b"ULog\x01\x12\x35"
#: sensor_combined's "no accelerometer sample" relative stamp.
_RELATIVE_TIMESTAMP_INVALID = 0x7FFFFFFF
_ARMING_STATE_ARMED = 2


def read_ulog(path, *, input=None, channels: ChannelMap | None = None, params=None) -> FlightRecord:
    """Read a PX4 ULog (module docs).

    Parameters
    ----------
    path : path
        The ``.ulg`` file.
    input : str, optional
        One of :data:`INPUTS`; default: the first present in that order.
    channels : ChannelMap, optional
        Roll, pitch, collective, yaw channels of input_rc / actuator_outputs; default: the log's
        RC_MAP_*, else ``params``, else 1..4.
    params : sitl.params.Params, optional
        The model's parameters (their ``[sticks]`` channels are the fallback channel map).

    Raises
    ------
    LogFormatError
        The file is missing, empty, not a ULog, damaged beyond reading, or lacks the input asked for.
    """
    name = os.fspath(path)
    want = None if input is None else str(input).lower()
    if want is not None and want not in INPUTS:
        raise LogFormatError(f"--input for a ULog must be one of {', '.join(INPUTS)}, got {input!r}")
    head = read_head(name, 16)
    if not head.startswith(_MAGIC):
        raise LogFormatError(f"{name}: not a ULog (a ULog starts with 'ULog' 01 12 35; this starts with "
                             f"{head[:8].hex(' ')})")
    if len(head) < 16:
        raise LogFormatError(f"{name}: ULog header cut short ({len(head)} of 16 bytes)")
    ulog, notes = _parse(name)
    data = {(d.name, d.multi_id): d.data for d in ulog.data_list}
    rec = FlightRecord(meta={"format": "ulog", "path": name, "clock": "vehicle boot time, s (timestamp us)"})
    for n in notes:
        rec.note(n)
    if ulog.file_corruption:
        rec.note("pyulog found corrupt data in the file and skipped it")
    rec.meta["messages"] = {}
    for (topic, multi), d in sorted(data.items()):
        t = np.asarray(d["timestamp"], float) / 1e6
        key = topic if multi == 0 else f"{topic}[{multi}]"
        rec.meta["messages"][key] = {"count": int(t.size),
                                     "rate_hz": mean_rate(t.size, (t.min(), t.max()) if t.size else None)}
    others = sorted(set(ulog.message_formats) - set(TOPICS))
    if others:
        rec.meta["formats_not_read"] = others
    multi = sorted({f"{t}[{m}]" for t, m in data if m})
    if multi:
        rec.note(f"instance 0 used; other instances in the log: {', '.join(multi)}")
    logp = {str(k): v for k, v in ulog.initial_parameters.items()}
    if ulog.changed_parameters:
        rec.note(f"{len(ulog.changed_parameters)} parameter change(s) during the log; the initial values are used")
    if "MAV_SYS_ID" in logp:
        rec.meta["vehicle_sysid"] = int(logp["MAV_SYS_ID"])
    _outputs(rec, data)
    chmap = log_channel_map(channels, logp, ("RC_MAP_ROLL", "RC_MAP_PITCH", "RC_MAP_THROTTLE", "RC_MAP_YAW"), params)
    _inputs(rec, data, logp, want, chmap, name)
    _armed(rec, data)
    rec.meta.update(vehicle.ulog_meta(data, logp, ulog.message_formats))  # log_params, modes (flightlog.vehicle)
    if not rec.names():
        raise LogFormatError(f"{name}: none of the topics {', '.join(TOPICS)} in the log (its formats: "
                             f"{', '.join(sorted(ulog.message_formats)) or 'none'})")
    return rec


def _parse(name):
    from pyulog.exceptions import ULogException  # start-up time

    notes = []
    try:
        with quiet(notes, name, "pyulog"):
            ulog = _bulk_ulog_class()(name, list(TOPICS))
    except ULogException as exc:
        raise LogFormatError(f"{name}: cannot be read as a ULog ({exc})") from None
    except (struct.error, ValueError, KeyError, IndexError, TypeError, UnicodeDecodeError, OverflowError,
            MemoryError) as exc:
        raise LogFormatError(f"{name}: cannot be read as a ULog ({type(exc).__name__}: {exc})") from None
    return ulog, notes


def _stamps(d, topic):
    """(t_s, stamp source) of a topic's samples: timestamp_sample where present and set, else timestamp."""
    if "timestamp_sample" in d and np.any(d["timestamp_sample"] > 0):
        return np.asarray(d["timestamp_sample"], float) / 1e6, f"{topic}.timestamp_sample"
    return np.asarray(d["timestamp"], float) / 1e6, f"{topic}.timestamp"


def _vector(d, field, n):
    """The (n,) components ``field[0..n-1]`` of an array field, or None when absent."""
    keys = [f"{field}[{i}]" for i in range(n)]
    return [np.asarray(d[k], float) for k in keys] if all(k in d for k in keys) else None


def _outputs(rec, data):
    att = data.get(("vehicle_attitude", 0))
    q = _vector(att, "q", 4) if att else None
    if q:
        t, st = _stamps(att, "vehicle_attitude")
        for sig, v in zip(("roll_rad", "pitch_rad", "yaw_rad"), euler_from_quaternion(*q), strict=True):
            rec.add(Signal.from_samples(sig, t, v, "vehicle_attitude.q[0..3]", st))
    sc = data.get(("sensor_combined", 0))
    av = data.get(("vehicle_angular_velocity", 0))
    xyz = _vector(av, "xyz", 3) if av else None
    if xyz:
        t, st = _stamps(av, "vehicle_angular_velocity")
        for i, sig in enumerate(("p_B_rad_s", "q_B_rad_s", "r_B_rad_s")):
            rec.add(Signal.from_samples(sig, t, xyz[i], f"vehicle_angular_velocity.xyz[{i}]", st))
    lp = data.get(("vehicle_local_position", 0))
    if lp and all(k in lp for k in ("x", "y", "z")):
        t, st = _stamps(lp, "vehicle_local_position")
        for sig, f, flag in (("x_I_m", "x", "xy_valid"), ("y_I_m", "y", "xy_valid"), ("z_I_m", "z", "z_valid")):
            keep = np.asarray(lp[flag], bool) if flag in lp else np.ones(t.size, bool)
            rec.add(Signal.from_samples(sig, t[keep], np.asarray(lp[f], float)[keep],
                                        f"vehicle_local_position.{f}", st))
        if "xy_valid" in lp and "z_valid" in lp and not np.all(np.asarray(lp["xy_valid"], bool)
                                                                & np.asarray(lp["z_valid"], bool)):
            rec.note("vehicle_local_position: samples with xy_valid / z_valid false dropped")
    if sc:
        t = np.asarray(sc["timestamp"], float) / 1e6
        gyro, acc = _vector(sc, "gyro_rad", 3), _vector(sc, "accelerometer_m_s2", 3)
        if gyro:
            for i, sig in enumerate(("gyro_x_B_rad_s", "gyro_y_B_rad_s", "gyro_z_B_rad_s")):
                rec.add(Signal.from_samples(sig, t, gyro[i], f"sensor_combined.gyro_rad[{i}]",
                                            "sensor_combined.timestamp"))
            if not xyz:
                for i, sig in enumerate(("p_B_rad_s", "q_B_rad_s", "r_B_rad_s")):
                    rec.add(Signal.from_samples(sig, t, gyro[i], f"sensor_combined.gyro_rad[{i}]",
                                                "sensor_combined.timestamp"))
                rec.note("body rates from sensor_combined.gyro_rad (no vehicle_angular_velocity)")
        if acc:
            rel = np.asarray(sc.get("accelerometer_timestamp_relative", np.zeros(t.size)), float)
            ok = rel != _RELATIVE_TIMESTAMP_INVALID
            ta = t + rel / 1e6
            for i, sig in enumerate(("accel_x_B_m_s2", "accel_y_B_m_s2", "accel_z_B_m_s2")):
                rec.add(Signal.from_samples(sig, ta[ok], acc[i][ok], f"sensor_combined.accelerometer_m_s2[{i}]",
                                            "sensor_combined.timestamp + accelerometer_timestamp_relative"))


def _inputs(rec, data, logp, want, chmap, name):
    tried = []
    rec.meta["servo_outputs"] = bool(data.get(("actuator_outputs", 0)))
    # actuator_outputs only when asked for: a multirotor's are motor outputs, and a helicopter's are mixed
    # (CA_SP0_* swashplate geometry, not mapped back here), so by default they are never taken as sticks
    for topic in (want,) if want else INPUTS[:2]:
        d = data.get((topic, 0))
        if not d:
            tried.append(f"{topic}: not in the log")
            continue
        t, st = _stamps(d, topic)
        cal = None
        if topic == "manual_control_setpoint":
            sigs = _manual_sticks(d, t, st)
            if sigs is None:
                tried.append(f"{topic}: neither roll/pitch/yaw/throttle nor x/y/z/r fields")
                continue
        else:
            field, count = ("values", 18) if topic == "input_rc" else ("output", 16)
            keep = ~np.asarray(d["rc_lost"], bool) if "rc_lost" in d else np.ones(t.size, bool)
            pwm = {i + 1: np.asarray(d[f"{field}[{i}]"], float)[keep] for i in range(count) if f"{field}[{i}]" in d}
            cal = Calibration.from_log_params(logp) if topic == "input_rc" else Calibration()
            try:
                sigs = stick_signals(t[keep], pwm, chmap, cal, f"{topic}.{field}[{{ch}}-1]", st)
            except LogFormatError as exc:
                tried.append(f"{topic}: {exc}")
                continue
            if not keep.all():
                rec.note(f"input_rc: {int((~keep).sum())} sample(s) flagged rc_lost dropped")
        if not all(s.n for s in sigs):
            tried.append(f"{topic}: no valid value on {', '.join(s.name for s in sigs if not s.n)}")
            continue
        use_sticks(rec, sigs, topic, chmap, cal)
        if topic == "manual_control_setpoint":
            rec.meta["channels"] = {"origin": "manual_control_setpoint (normalised by PX4; no channels)"}
        if topic == "actuator_outputs":
            rec.note("input from actuator_outputs: outputs taken as sticks channel by channel "
                     "(right for an unmixed swashplate only)")
            rec.meta["input_kind"] = "servo_outputs"
            rec.meta["input_reason"] = ("asked for with --input actuator_outputs: taken channel by channel (PX4's "
                                        "CA_SP0_* swashplate mix is not mapped back)")
        else:
            rec.meta["input_kind"] = "sticks"
            rec.meta["input_reason"] = f"{topic}: the pilot's sticks"
        return
    no_sticks(rec, name, want, tried)


def _manual_sticks(d, t, st):
    """The sticks of manual_control_setpoint in the record's convention (module docs), or None."""
    topic = "manual_control_setpoint"
    if all(k in d for k in ("roll", "pitch", "yaw", "throttle")):
        spec = (("stick_roll", "roll", 1.0, 0.0, -1.0), ("stick_pitch", "pitch", -1.0, 0.0, -1.0),
                ("stick_collective", "throttle", 0.5, 0.5, 0.0), ("stick_yaw", "yaw", 1.0, 0.0, -1.0))
    elif all(k in d for k in ("x", "y", "z", "r")):
        spec = (("stick_roll", "y", 1.0, 0.0, -1.0), ("stick_pitch", "x", -1.0, 0.0, -1.0),
                ("stick_collective", "z", 1.0, 0.0, 0.0), ("stick_yaw", "r", 1.0, 0.0, -1.0))
    else:
        return None
    return [Signal.from_samples(sig, t, np.clip(np.asarray(d[f], float) * k + b, lo, 1.0), f"{topic}.{f}", st)
            for sig, f, k, b, lo in spec]


def _armed(rec, data):
    vs = data.get(("vehicle_status", 0))
    if vs and "arming_state" in vs:
        t = np.asarray(vs["timestamp"], float) / 1e6
        armed = (np.asarray(vs["arming_state"], int) == _ARMING_STATE_ARMED).astype(float)
        rec.add(Signal.from_samples("armed", t, armed, "vehicle_status.arming_state == ARMED",
                                    "vehicle_status.timestamp"))


# --- bulk reading of the data section -----------------------------------------------------------------------------
#
# pyulog decodes the data section one message at a time in Python (about 1 s of CPU for a 10-minute
# log). _BulkULog keeps pyulog for everything but the 'D' messages: the header and the definitions
# section are pyulog's own code; in the data section the message boundaries are found by one compiled
# walk, every non-'D' message goes through pyulog's own handlers in file order, and the 'D' messages
# are sorted into their subscriptions (as an 'A' message in effect at that point of the file assigns
# them) and appended to each subscription's buffer in bulk, so that pyulog's ``ULog.Data`` builds the
# same arrays from the same bytes. At the first thing this does not handle (a message with a corrupt
# header, which pyulog resynchronises on byte by byte or at a sync sequence; a 'D' message too short
# to hold a message id; a subscription without a uint64 ``timestamp``) it hands the rest of the file,
# from that message on, to pyulog's own reader.

_MSG_D, _MSG_A, _MSG_P, _MSG_O = ord("D"), ord("A"), ord("P"), ord("O")
_HANDLED = {ord(c) for c in "IMQLCSDAPO"}
#: pyulog's limit on a sane message size (larger, zero-sized or type-0 messages are corruption).
_MAX_MSG_SIZE = 10000


@njit(cache=True)
def _walk(buf):
    """Offsets (of the 3-byte header), sizes and types of the whole messages in ``buf``."""
    n = buf.size
    count = 0
    pos = 0
    while pos + 3 <= n:  # first count them (the shortest message is 3 bytes: no room to guess big)
        nxt = pos + 3 + (np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8))
        if nxt > n:
            break
        count += 1
        pos = nxt
    offs = np.empty(count, np.int64)
    sizes = np.empty(count, np.int64)
    types = np.empty(count, np.uint8)
    pos = 0
    for k in range(count):
        offs[k] = pos
        sizes[k] = np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8)
        types[k] = buf[pos + 2]
        pos += 3 + sizes[k]
    return offs, sizes, types


@functools.lru_cache(maxsize=None)
def _bulk_ulog_class():
    """pyulog's ULog with the data section read in bulk (see above), or plain ULog if its internals differ."""
    from pyulog import ULog  # start-up time

    needed = ("_read_file_data", "_MessageAddLogged", "_MessageInfo", "MessageDropout", "_subscriptions",
              "_filtered_message_ids", "_missing_message_ids", "_add_message_info_multiple",
              "_add_parameter_default", "SYNC_BYTES")
    probe = ULog(None)
    if not all(hasattr(probe, a) for a in needed):  # pragma: no cover - pyulog changed
        return ULog

    class BulkULog(ULog):
        def _read_file_data(self, message_name_filter_list, read_until=None):
            fh = self._file_handle
            start = fh.tell()
            raw = fh.read() if read_until is None else fh.read(max(0, read_until - start))
            buf = np.frombuffer(raw, np.uint8)
            offs, sizes, types = _walk(buf)
            stop = _data_section(self, raw, buf, offs, sizes, types, message_name_filter_list)
            if stop is not None:  # hand the rest to pyulog, from the message it has to deal with
                fh.seek(start + int(offs[stop]))
                return ULog._read_file_data(self, message_name_filter_list, read_until)
            while self._subscriptions:  # pyulog's own final step
                _, value = self._subscriptions.popitem()
                if len(value.buffer) > 0:
                    self._data_list.append(ULog.Data(value))
            self.data_list.sort(key=lambda ds: (ds.name, ds.multi_id))
            return None

    return BulkULog


class _Header:
    """What pyulog's handlers read of a message header."""

    def __init__(self, size, kind):
        self.msg_size, self.msg_type = size, kind


def _data_section(ulog, raw, buf, offs, sizes, types, filters):
    """Read the messages ``offs`` of ``raw`` into ``ulog`` (see above); the index of the first message
    left to pyulog, or None when all were read."""
    n_msg = offs.size
    stop = None
    short_d = np.flatnonzero((types == _MSG_D) & (sizes < 2))
    limit = int(short_d[0]) if short_d.size else n_msg
    subs = ulog._subscriptions
    lut = np.full(1 << 16, -1, np.int64)  # msg_id -> index into objs
    objs = []
    for msg_id, sub in subs.items():
        lut[msg_id] = len(objs)
        objs.append(sub)
    filtered_before = set(ulog._filtered_message_ids)
    changes = []  # (message index, msg_id, obj index or None for "filtered")
    deferred = []  # (message index, P's index in changed_parameters or the O's dropout): they take the last stamp
    sync = ulog.SYNC_BYTES
    for k in np.flatnonzero(types[:limit] != _MSG_D).tolist():
        kind, size, ofs = int(types[k]), int(sizes[k]), int(offs[k])
        data = raw[ofs + 3:ofs + 3 + size]
        if kind not in _HANDLED:
            if kind == 0 or size == 0 or size > _MAX_MSG_SIZE or sync in data:
                stop = k  # corruption or a sync sequence: pyulog resynchronises
                break
            continue  # a message type pyulog skips ('R', ...)
        try:
            header = _Header(size, kind)
            if kind == _MSG_A:
                sub = ulog._MessageAddLogged(data, header, ulog._message_formats)
                if filters is None or sub.message_name in filters:
                    if not _bulk_ok(sub):
                        stop = k
                        break
                    subs[sub.msg_id] = sub
                    changes.append((k, sub.msg_id, len(objs)))
                    objs.append(sub)
                else:
                    ulog._filtered_message_ids.add(sub.msg_id)
                    changes.append((k, sub.msg_id, None))
            elif kind == _MSG_P:
                info = ulog._MessageInfo(data, header)
                deferred.append((k, len(ulog._changed_parameters)))
                ulog._changed_parameters.append((None, info.key, info.value))  # the stamp is set below
            elif kind == _MSG_O:
                deferred.append((k, ulog.MessageDropout(data, header, None)))
                ulog._dropouts.append(deferred[-1][1])
            else:
                _other(ulog, kind, data, header)
        except UnicodeDecodeError:
            raise
        except struct.error:  # pyulog's reading ends here ("read past the end of the file")
            stop = k
            break
        except (IndexError, KeyError, ValueError, OverflowError):
            _corrupt(ulog)
    if stop is None and limit < n_msg:
        stop = limit
    end = n_msg if stop is None else stop

    d = np.flatnonzero(types[:end] == _MSG_D)
    d_ofs = offs[d]
    d_ids = buf[d_ofs + 3].astype(np.int64) | (buf[d_ofs + 4].astype(np.int64) << 8)
    owner = np.full(d.size, -1, np.int64)
    filtered = np.zeros(1 << 16, bool)
    filtered[list(filtered_before)] = True
    # the subscription each 'D' message goes to: the one in effect at its place in the file
    cut = np.searchsorted(d, [c[0] for c in changes]) if changes else np.zeros(0, np.int64)
    lo = 0
    missing = np.zeros(d.size, bool)
    for (_, msg_id, obj), hi in zip(changes + [(None, None, None)], list(cut) + [d.size], strict=True):
        owner[lo:hi] = lut[d_ids[lo:hi]]
        missing[lo:hi] = (owner[lo:hi] < 0) & ~filtered[d_ids[lo:hi]]
        if msg_id is not None:
            if obj is None:
                filtered[msg_id] = True
            else:
                lut[msg_id] = obj
        lo = hi
    for msg_id in np.unique(d_ids[missing]).tolist():
        if msg_id not in ulog._missing_message_ids:
            ulog._missing_message_ids.add(msg_id)
            print(f"Warning: no subscription found for message id {msg_id}. Continuing, but file is most likely "
                  "corrupt")
    if missing.any():
        ulog._file_corrupt = True

    stamp_at = np.zeros(d.size, np.uint64)
    stamped = np.zeros(d.size, bool)
    for i, sub in enumerate(objs):
        rows = np.flatnonzero(owner == i)
        if not rows.size:
            continue
        size = sub.dtype.itemsize
        data_size = sizes[d[rows]] - 2
        ok = (data_size >= size) & (data_size <= sub.max_data_size)
        if not ok.all():
            ulog._file_corrupt = True
            rows = rows[ok]
        block = gather_rows(buf, d_ofs[rows] + 5, np.full(rows.size, size, np.int32), size)
        sub.buffer += block.tobytes()
        t_off = sub.timestamp_offset
        stamp_at[rows] = block[:, t_off:t_off + 8].copy().view("<u8").reshape(-1)
        stamped[rows] = True

    # pyulog's last timestamp: the largest data stamp so far (P and O messages take it)
    last = np.maximum.accumulate(np.where(stamped, stamp_at, 0)) if d.size else np.zeros(0, np.uint64)
    at = np.searchsorted(d, [k for k, _ in deferred]) if deferred else []
    first = ulog._last_timestamp
    for (_, item), j in zip(deferred, at, strict=True):
        ts = first if j == 0 else max(first, int(last[j - 1]))
        if isinstance(item, int):
            ulog._changed_parameters[item] = (ts,) + ulog._changed_parameters[item][1:]
        else:
            item.timestamp = ts
    if d.size:
        ulog._last_timestamp = max(first, int(last[-1]))
    return stop


def _corrupt(ulog):
    """pyulog's reaction to a message its handler cannot parse."""
    if not ulog._file_corrupt:
        print("File corruption detected while reading file data!")
        ulog._file_corrupt = True


def _bulk_ok(sub) -> bool:
    """A subscription the bulk path reads as pyulog does: a uint64 ``timestamp`` field."""
    return 0 <= sub.timestamp_idx and sub.field_data[sub.timestamp_idx].type_str == "uint64_t"


def _other(ulog, kind, data, header):
    """pyulog's handling of an 'I', 'M', 'Q', 'L', 'C' or 'S' message of the data section."""
    if kind == ord("I"):
        info = ulog._MessageInfo(data, header)
        ulog._msg_info_dict[info.key] = info.value
        ulog._msg_info_dict_types[info.key] = info.type
    elif kind == ord("M"):
        ulog._add_message_info_multiple(ulog._MessageInfo(data, header, is_info_multiple=True))
    elif kind == ord("Q"):
        ulog._add_parameter_default(ulog._MessageParameterDefault(data, header))
    elif kind == ord("L"):
        ulog._logged_messages.append(ulog.MessageLogging(data, header))
    elif kind == ord("C"):
        msg = ulog.MessageLoggingTagged(data, header)
        ulog._logged_messages_tagged.setdefault(msg.tag, []).append(msg)
    elif kind == ord("S"):
        ulog._sync_seq_cnt += 1
