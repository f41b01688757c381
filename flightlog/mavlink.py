"""A tlog's messages (:func:`flightlog.tlog.read_tlog`) as a :class:`~flightlog.record.FlightRecord`.

Works for this vehicle's own tlogs and for those a ground station (QGroundControl,
MAVProxy) recorded from any MAVLink vehicle:

- **The vehicle** is the system chosen by ``sysid``, else the only system that sends a
  vehicle HEARTBEAT (not a GCS, not a component without an autopilot), else the only system
  sending ATTITUDE. Several vehicles without ``sysid`` is an error that lists them.
- **One clock**: the vehicle's boot clock. Messages with ``time_boot_ms`` use it; the rest
  (RC_CHANNELS_OVERRIDE, MANUAL_CONTROL, epoch ``time_usec``) the tlog record stamp mapped onto
  it by the offsets seen on the vehicle's stamped messages (:class:`ClockMap`). Ground-station
  tlogs stamp in epoch microseconds (and a vehicle run faster than real time has a clock rate
  other than 1); this vehicle's own tlogs in simulation time: all work.
- **Inputs** (:data:`INPUT_ORDER`, or ``input=``): RC_CHANNELS when the vehicle sends it at 20 Hz
  or more, RC_CHANNELS_OVERRIDE (addressed to the vehicle or broadcast), MANUAL_CONTROL, slower
  RC_CHANNELS, RC_CHANNELS_RAW, SERVO_OUTPUT_RAW.
  RC_CHANNELS reports the input *in use* at its stamp, which took effect up to one control
  frame earlier: its stamps are moved one 20 ms frame earlier (or one report period, if that
  is shorter), so that every input's stamp is when it took effect.
- **Outputs**: ATTITUDE (angles and rates), else ATTITUDE_QUATERNION; LOCAL_POSITION_NED, else
  GLOBAL_POSITION_INT (flat earth about the first fix); HIGHRES_IMU, else SCALED_IMU.
- **Calibration**: the log's PARAM_VALUE messages for ``RCn_MIN/MAX/TRIM/REVERSED`` (a ground
  station downloads them at connection) calibrate RC_CHANNELS / RC_CHANNELS_RAW / SERVO_OUTPUT_RAW;
  overrides and MANUAL_CONTROL use the vehicle's 1000/1500/2000 us convention.
"""

from __future__ import annotations

import numpy as np

from flightlog import actuators, vehicle
from flightlog.channels import Calibration, ChannelMap, stick_signals
from flightlog.record import STICKS, FlightRecord, LogFormatError, Signal
from sitl.layout import COMMAND_FIELDS
from sitl.sensors import FRAME_S

#: The stick sources, in the default order in which they are looked for (a stick missing from one, e.g.
#: a channel an override releases, is taken from the next). RC_CHANNELS comes first when the vehicle
#: sends it at least at :data:`RC_CHANNELS_FIRST_HZ`: it is stamped on the vehicle's clock with what the
#: vehicle applied, where a ground station's RC_CHANNELS_OVERRIDE carries the station's send time (the
#: link's latency, a frame or so, off). Slower RC_CHANNELS (4-10 Hz from many autopilots) would
#: quantise the sticks, and comes after the override and MANUAL_CONTROL.
INPUT_ORDER = ("RC_CHANNELS", "RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL", "RC_CHANNELS_RAW", "SERVO_OUTPUT_RAW")
RC_CHANNELS_FIRST_HZ = 20.0
#: One control frame of this vehicle (and the usual 50 Hz of an autopilot's RC loop), s.
CONTROL_FRAME_S = FRAME_S
#: HEARTBEAT types that are not vehicles: GCS, onboard controller, gimbal, ADS-B, camera, ...
_NON_VEHICLE_TYPES = {6, 18, 26, 27, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 45, 46}
_MAV_AUTOPILOT_INVALID = 8
_SAFETY_ARMED = 128
_INT16_MAX = 32767


def _src(m, key="_srcSystem"):
    v = m.get(key)
    return None if v is None else np.asarray(v).astype(int)


def vehicles(log: dict) -> list[int]:
    """System ids that act as vehicles in the log (see the module docs)."""
    hb = log.get("HEARTBEAT")
    found = set()
    if hb and "type" in hb and _src(hb) is not None:
        s, ty = _src(hb), np.asarray(hb["type"], int)
        ap = np.asarray(hb["autopilot"], int) if "autopilot" in hb else np.zeros(s.size, int)
        ok = ~np.isin(ty, list(_NON_VEHICLE_TYPES)) & (ap != _MAV_AUTOPILOT_INVALID)
        found = set(np.unique(s[ok]).tolist())
    if not found:
        att = log.get("ATTITUDE") or log.get("ATTITUDE_QUATERNION")
        if att and _src(att) is not None and len(att["_srcSystem"]):
            found = set(np.unique(_src(att)).tolist())
    return sorted(found)


def _pick_vehicle(log, sysid):
    vs = vehicles(log)
    if sysid is not None:
        sysid = int(sysid)
        if vs and sysid not in vs:
            raise LogFormatError(f"--sysid {sysid}: no vehicle with that system id in the log (vehicles: "
                                 f"{', '.join(map(str, vs)) or 'none'})")
        return sysid
    if len(vs) > 1:
        raise LogFormatError(f"the log holds {len(vs)} vehicles (system ids {', '.join(map(str, vs))}); "
                             "choose one with --sysid")
    return vs[0] if vs else None


def _from(m, vid):
    """Row mask of a message's rows sent by the vehicle (all rows when the log has no source ids)."""
    n = len(next(iter(m.values())))
    s = _src(m)
    if vid is None or s is None or s.size != n:
        return np.ones(n, bool)
    return s == vid


#: The clock map's resolution: one offset per this much vehicle time (s).
CLOCK_BIN_S = 0.5


class ClockMap:
    """Record stamps -> the vehicle's boot clock, from the vehicle's messages that carry both.

    The offset (stamp - boot) is taken as its median over each :data:`CLOCK_BIN_S` of vehicle time
    (robust to delayed packets), and stamps are mapped through those points by linear interpolation
    (extended at the ends with the end intervals' clock rates). This follows a ground station's wall clock
    against a vehicle clock that drifts, or runs faster than real time but not steadily (a simulator
    under load). For this vehicle's own tlogs (stamps are the simulation time) it is the identity.
    """

    def __init__(self, stamps_s, boots_s):
        order = np.argsort(boots_s, kind="stable")
        st, bt = np.asarray(stamps_s, float)[order], np.asarray(boots_s, float)[order]
        bins = np.floor((bt - bt[0]) / CLOCK_BIN_S).astype(int)
        edges = np.flatnonzero(np.diff(bins)) + 1
        boot_pts, stamp_pts = [], []
        for seg_b, seg_s in zip(np.split(bt, edges), np.split(st, edges), strict=True):
            off = float(np.median(seg_s - seg_b))
            bmid = float(np.median(seg_b))
            boot_pts.append(bmid)
            stamp_pts.append(bmid + off)
        self.boot_pts = np.array(boot_pts)
        self.stamp_pts = np.maximum.accumulate(np.array(stamp_pts))
        span_b = self.boot_pts[-1] - self.boot_pts[0]
        self.rate = float((self.stamp_pts[-1] - self.stamp_pts[0]) / span_b) if span_b > 0 else 1.0
        self.offset_s = float(self.stamp_pts[0] - self.rate * self.boot_pts[0])

    def to_boot(self, t_s):
        t = np.asarray(t_s, float)
        if self.boot_pts.size == 1:
            return t - (self.stamp_pts[0] - self.boot_pts[0])
        sp, bp = self.stamp_pts, self.boot_pts
        out = np.interp(t, sp, bp)
        lo, hi = t < sp[0], t > sp[-1]
        # beyond the ends: the slope of the end intervals (the clock rate there)
        r0 = (sp[1] - sp[0]) / (bp[1] - bp[0]) if sp[1] > sp[0] else 1.0
        r1 = (sp[-1] - sp[-2]) / (bp[-1] - bp[-2]) if sp[-1] > sp[-2] else 1.0
        out[lo] = bp[0] + (t[lo] - sp[0]) / r0
        out[hi] = bp[-1] + (t[hi] - sp[-1]) / r1
        return out

    def describe(self) -> dict:
        return {"mean_rate": self.rate, "offset_s": self.offset_s, "points": int(self.boot_pts.size)}


def _clock_offset(log, vid):
    """The :class:`ClockMap` of the log's vehicle; ``None`` when no message carries both stamps."""
    stamps, boots = [], []
    for m in log.values():
        if not isinstance(m, dict) or "_time_s" not in m or "time_boot_ms" not in m or not len(m["_time_s"]):
            continue
        keep = _from(m, vid)
        stamps.append(np.asarray(m["_time_s"], float)[keep])
        boots.append(np.asarray(m["time_boot_ms"], float)[keep] / 1e3)
    if not stamps or not sum(a.size for a in stamps):
        return None
    return ClockMap(np.concatenate(stamps), np.concatenate(boots))


def _stamps(m, keep, offset, name):
    """(t_s on the vehicle clock, stamp description) of a message's kept rows."""
    if "time_boot_ms" in m:
        return np.asarray(m["time_boot_ms"], float)[keep] / 1e3, f"{name}.time_boot_ms"
    if "time_usec" in m:
        us = np.asarray(m["time_usec"], float)[keep]
        if us.size and np.median(us) < 1e15:  # since boot (MAVLink: > ~31 years means Unix epoch)
            return us / 1e6, f"{name}.time_usec"
    t = np.asarray(m["_time_s"], float)[keep]
    if offset is None:
        return t, "tlog record stamp"
    return _to_boot(t, offset), "tlog record stamp on the vehicle clock"


def _to_boot(t, clock):
    return clock.to_boot(t)


def from_messages(log: dict, *, sysid=None, input=None, channels: ChannelMap | None = None, params=None,
                  path=None) -> FlightRecord:
    """Build the record from ``{message: {field: ndarray}}`` (see the module docs).

    Parameters
    ----------
    log : dict
        What :func:`flightlog.tlog.read_tlog` returns (``_time_s``, ``_srcSystem`` per message).
    sysid : int, optional
        The vehicle's system id (needed when the log holds several vehicles).
    input : str, optional
        One of :data:`INPUT_ORDER`; default: the first present in that order.
    channels : ChannelMap, optional
        Default: ``params``' ``[sticks]`` channels, else 1, 2, 3, 4.
    params : sitl.params.Params, optional
        The model's parameters (channel map only).
    """
    if not isinstance(log, dict) or not log:
        raise LogFormatError("the log is empty (no MAVLink messages)")
    vid = _pick_vehicle(log, sysid)
    clock = _clock_offset(log, vid)
    rec = FlightRecord(meta={"format": "tlog", "path": None if path is None else str(path), "vehicle_sysid": vid,
                             "clock": "vehicle boot time, s" if clock is not None else "tlog record stamps, s",
                             "clock_map": None if clock is None else clock.describe()})
    rec.meta["messages"] = {k: {"count": int(len(v["_time_s"])), "rate_hz": _rate(v["_time_s"])}
                            for k, v in sorted(log.items()) if isinstance(v, dict) and "_time_s" in v}
    _outputs(rec, log, vid, clock)
    chmap = channels or (ChannelMap.from_params(params) if params is not None else ChannelMap())
    want = None if input is None else str(input).upper()
    logp = _param_values(log, vid)
    mixed = want == "SERVO_OUTPUT_RAW" and "H_SW_TYPE" in logp
    _inputs(rec, log, vid, clock, None if want == "DEBUG_FLOAT_ARRAY" or mixed else input, chmap, logp)
    if want not in ("RC_CHANNELS", "RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL", "RC_CHANNELS_RAW"):
        _actuator_inputs(rec, log, vid, clock, want, params, logp)
    actuators.sticks_kind(rec, f"{rec.meta.get('input')}: the pilot's sticks" + (
        "" if rec.meta.get("servo_outputs") else " (the log has no actuator commands to use instead)"))
    _armed(rec, log, vid, clock)
    rec.meta.update(vehicle.mavlink_meta(log, vid, None if clock is None else clock.to_boot))  # flightlog.vehicle
    return rec


def _rate(t):
    t = np.sort(np.asarray(t, float))
    if t.size < 2:
        return 0.0
    p = float(np.median(np.diff(t)))
    return 1.0 / p if p > 0 else float("inf")


def _outputs(rec, log, vid, offset):
    att = log.get("ATTITUDE")
    if att and len(att.get("roll", ())):
        keep = _from(att, vid)
        t, st = _stamps(att, keep, offset, "ATTITUDE")
        for name, f in (("roll_rad", "roll"), ("pitch_rad", "pitch"), ("yaw_rad", "yaw"),
                        ("p_B_rad_s", "rollspeed"), ("q_B_rad_s", "pitchspeed"), ("r_B_rad_s", "yawspeed")):
            if f in att:
                rec.add(Signal.from_samples(name, t, np.asarray(att[f], float)[keep], f"ATTITUDE.{f}", st))
    else:
        aq = log.get("ATTITUDE_QUATERNION")
        if aq and len(aq.get("q1", ())):
            keep = _from(aq, vid)
            t, st = _stamps(aq, keep, offset, "ATTITUDE_QUATERNION")
            q = [np.asarray(aq[f"q{i}"], float)[keep] for i in range(1, 5)]
            for name, v in zip(("roll_rad", "pitch_rad", "yaw_rad"), euler_from_quaternion(*q), strict=True):
                rec.add(Signal.from_samples(name, t, v, "ATTITUDE_QUATERNION.q1..q4", st))
            for name, f in (("p_B_rad_s", "rollspeed"), ("q_B_rad_s", "pitchspeed"), ("r_B_rad_s", "yawspeed")):
                if f in aq:
                    rec.add(Signal.from_samples(name, t, np.asarray(aq[f], float)[keep],
                                                f"ATTITUDE_QUATERNION.{f}", st))
    lp = log.get("LOCAL_POSITION_NED")
    if lp and len(lp.get("x", ())):
        keep = _from(lp, vid)
        t, st = _stamps(lp, keep, offset, "LOCAL_POSITION_NED")
        for name, f in (("x_I_m", "x"), ("y_I_m", "y"), ("z_I_m", "z")):
            rec.add(Signal.from_samples(name, t, np.asarray(lp[f], float)[keep], f"LOCAL_POSITION_NED.{f}", st))
    else:
        gp = log.get("GLOBAL_POSITION_INT")
        if gp and len(gp.get("lat", ())):
            from sitl.geodesy import ned_from_geodetic

            keep = _from(gp, vid) & (np.asarray(gp["lat"]) != 0)
            if keep.any():
                t, st = _stamps(gp, keep, offset, "GLOBAL_POSITION_INT")
                lat = np.asarray(gp["lat"], float)[keep] / 1e7
                lon = np.asarray(gp["lon"], float)[keep] / 1e7
                n, e = ned_from_geodetic(lat, lon, lat[0], lon[0])
                z = -np.asarray(gp["relative_alt"], float)[keep] / 1e3
                for name, v, f in (("x_I_m", n, "lat"), ("y_I_m", e, "lon"), ("z_I_m", z, "relative_alt")):
                    rec.add(Signal.from_samples(name, t, v, f"GLOBAL_POSITION_INT.{f}", st))
                rec.note(f"position from GLOBAL_POSITION_INT about the first fix ({lat[0]:.7f}, {lon[0]:.7f})")
    _imu(rec, log, vid, offset)


def _imu(rec, log, vid, offset):
    hi = log.get("HIGHRES_IMU")
    if hi and len(hi.get("zacc", ())):
        keep = _from(hi, vid)
        if "id" in hi and len(hi["id"]) == keep.size:
            ids = np.asarray(hi["id"])[keep]
            if ids.size:
                vals, counts = np.unique(ids, return_counts=True)
                keep &= np.asarray(hi["id"]) == vals[np.argmax(counts)]
        t, st = _stamps(hi, keep, offset, "HIGHRES_IMU")
        for name, f in (("accel_x_B_m_s2", "xacc"), ("accel_y_B_m_s2", "yacc"), ("accel_z_B_m_s2", "zacc"),
                        ("gyro_x_B_rad_s", "xgyro"), ("gyro_y_B_rad_s", "ygyro"), ("gyro_z_B_rad_s", "zgyro")):
            if f in hi:
                rec.add(Signal.from_samples(name, t, np.asarray(hi[f], float)[keep], f"HIGHRES_IMU.{f}", st))
        return
    si = log.get("SCALED_IMU")
    if si and len(si.get("zacc", ())):
        keep = _from(si, vid)
        t, st = _stamps(si, keep, offset, "SCALED_IMU")
        for name, f, k in (("accel_x_B_m_s2", "xacc", 9.80665e-3), ("accel_y_B_m_s2", "yacc", 9.80665e-3),
                           ("accel_z_B_m_s2", "zacc", 9.80665e-3), ("gyro_x_B_rad_s", "xgyro", 1e-3),
                           ("gyro_y_B_rad_s", "ygyro", 1e-3), ("gyro_z_B_rad_s", "zgyro", 1e-3)):
            if f in si:
                rec.add(Signal.from_samples(name, t, np.asarray(si[f], float)[keep] * k, f"SCALED_IMU.{f}", st))


def _param_values(log, vid) -> dict:
    pv = log.get("PARAM_VALUE")
    if not pv or "param_id" not in pv:
        return {}
    keep = _from(pv, vid)
    out = {}
    for name, v in zip(np.asarray(pv["param_id"])[keep], np.asarray(pv["param_value"], float)[keep], strict=True):
        out[str(name).strip("\x00")] = float(v)  # the last value sent wins
    return out


def _inputs(rec, log, vid, offset, want, chmap, logp):
    order = INPUT_ORDER if want is None else (str(want).upper(),)
    if want is not None and order[0] not in INPUT_ORDER:
        raise LogFormatError(f"--input must be one of {', '.join(INPUT_ORDER + ('DEBUG_FLOAT_ARRAY',))}, "
                             f"got {want!r}")
    rc = log.get("RC_CHANNELS")
    if (want is None and rc and len(rc.get("_time_s", ()))
            and _rate(np.asarray(rc["_time_s"])[_from(rc, vid)]) < RC_CHANNELS_FIRST_HZ):
        order = ("RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL", "RC_CHANNELS", "RC_CHANNELS_RAW", "SERVO_OUTPUT_RAW")
    cal_log = Calibration.from_log_params(logp)
    tried = []
    for name in order:
        m = log.get(name)
        if not m or not len(m.get("_time_s", ())):
            tried.append(f"{name}: not in the log")
            continue
        if name == "MANUAL_CONTROL":
            keep = np.isin(np.asarray(m["target"], int), (0, vid)) if vid is not None and "target" in m \
                else np.ones(len(m["_time_s"]), bool)
            if not keep.any():
                tried.append(f"{name}: none addressed to system {vid}")
                continue
            t, st = _stamps(m, keep, offset, name)
            sigs = _manual_control_sticks(m, keep, t, st)
        else:
            if name == "RC_CHANNELS_OVERRIDE":
                keep = np.ones(len(m["_time_s"]), bool)
                if vid is not None and "target_system" in m:
                    keep &= np.isin(np.asarray(m["target_system"], int), (0, vid))
                cal = Calibration()
            else:
                keep = _from(m, vid)
                cal = cal_log
            if not keep.any():
                tried.append(f"{name}: none from/for system {vid}")
                continue
            t, st = _stamps(m, keep, offset, name)
            if name in ("RC_CHANNELS", "RC_CHANNELS_RAW") and t.size > 1:
                shift = min(CONTROL_FRAME_S, float(np.median(np.diff(np.sort(t)))))
                t = np.maximum(t - shift, np.minimum(t, 0.0))  # not before the vehicle's boot
                st += f" - {1e3 * shift:.3g} ms (input in use at the stamp took effect one frame earlier)"
            key = "servo{ch}_raw" if name == "SERVO_OUTPUT_RAW" else "chan{ch}_raw"
            pwm = {c: np.asarray(m[key.format(ch=c)], float)[keep] for c in range(1, 19) if key.format(ch=c) in m}
            try:
                sigs = stick_signals(t, pwm, chmap, cal, f"{name}.{key}", st)
            except LogFormatError as exc:
                tried.append(f"{name}: {exc}")
                continue
            rec.meta.setdefault("calibration", cal.describe(chmap))
        fresh = [sg for sg in sigs if sg.n and sg.name not in rec]
        empty = [sg.name for sg in sigs if not sg.n]
        if empty:
            tried.append(f"{name}: no valid value on {', '.join(empty)} (released or unused channels)")
        if not fresh:
            continue
        for sg in fresh:
            rec.add(sg)
        by_axis = rec.meta.setdefault("input_by_stick", {})
        by_axis.update({sg.name: name for sg in fresh})
        rec.meta.setdefault("input", name)
        rec.meta["channels"] = dict(zip(("roll", "pitch", "collective", "yaw"), chmap.as_tuple(), strict=True),
                                    origin=chmap.origin)
        if name == "SERVO_OUTPUT_RAW":
            rec.note("input from SERVO_OUTPUT_RAW: servo outputs taken as sticks channel by channel "
                     "(right for an unmixed swashplate only)")
        if all(n in rec for n in STICKS):
            break
    if len(set(rec.meta.get("input_by_stick", {}).values())) > 1:
        rec.note("sticks from several sources: " + ", ".join(f"{k} {v}" for k, v in rec.meta["input_by_stick"].items()))
    if not any(n in rec for n in STICKS):
        rec.meta["input"] = None
    if tried:
        rec.meta["input_tried"] = tried


#: Actuator-command inputs (flightlog.actuators): an ArduPilot TradHeli's servo outputs, this vehicle's commands.
ACTUATOR_INPUTS = ("SERVO_OUTPUT_RAW", "DEBUG_FLOAT_ARRAY")
#: DEBUG_FLOAT_ARRAY "ROTOR" (array_id 1) of this vehicle: indices of the commands in use
#: (mavlink_bridge.telemetry.ROTOR_ARRAY_FIELDS: delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg).
ROTOR_ARRAY_ID, ROTOR_COMMANDS = 1, slice(6, 10)


def _actuator_inputs(rec, log, vid, offset, want, params, logp):
    """The commands that reached the swashplate (flightlog.actuators): this vehicle's DEBUG_FLOAT_ARRAY "ROTOR"
    commands in use, else an ArduPilot TradHeli's SERVO_OUTPUT_RAW demixed through its swashplate parameters."""
    tried = []
    dfa = log.get("DEBUG_FLOAT_ARRAY")
    if want in (None, "DEBUG_FLOAT_ARRAY") and dfa and "data" in dfa and "array_id" in dfa:
        keep = _from(dfa, vid) & (np.asarray(dfa["array_id"], int) == ROTOR_ARRAY_ID)
        if keep.any():
            t, st = _stamps(dfa, keep, offset, "DEBUG_FLOAT_ARRAY")
            if t.size > 1:      # the commands in use at the stamp took effect one frame earlier, as RC_CHANNELS
                shift = min(CONTROL_FRAME_S, float(np.median(np.diff(np.sort(t)))))
                t = np.maximum(t - shift, np.minimum(t, 0.0))
                st += f" - {1e3 * shift:.3g} ms (commands in use at the stamp took effect one frame earlier)"
            data = np.asarray(dfa["data"], float)[keep][:, ROTOR_COMMANDS]
            cmd = dict(zip(COMMAND_FIELDS, data.T, strict=True))
            sigs = actuators.command_sticks(t, cmd, params, "DEBUG_FLOAT_ARRAY.ROTOR[6..9]", st)
            actuators.use_actuators(rec, sigs, "DEBUG_FLOAT_ARRAY", "the commands in use (this vehicle's ROTOR "
                                    "array: the stabiliser's output in its modes)", forced=want == "DEBUG_FLOAT_ARRAY")
            return
        tried.append("DEBUG_FLOAT_ARRAY: no ROTOR array")
    elif want == "DEBUG_FLOAT_ARRAY":
        tried.append("DEBUG_FLOAT_ARRAY: not in the log")
    sor = log.get("SERVO_OUTPUT_RAW")
    if want in (None, "SERVO_OUTPUT_RAW") and sor and len(sor.get("_time_s", ())) and "H_SW_TYPE" in logp:
        from sitl.swashplate import LinkageError, linkage_from_ardupilot, servo_arrays_to_commands

        try:
            linkage = linkage_from_ardupilot(logp)
        except LinkageError as exc:
            tried.append(f"SERVO_OUTPUT_RAW: {exc}")
        else:
            keep = _from(sor, vid)
            need = [*linkage.swash_channels, linkage.tail_channel]
            if keep.any() and all(f"servo{c}_raw" in sor for c in need):
                t, st = _stamps(sor, keep, offset, "SERVO_OUTPUT_RAW")
                cmd = servo_arrays_to_commands({c: np.asarray(sor[f"servo{c}_raw"], float)[keep] for c in need},
                                               linkage)
                sigs = actuators.command_sticks(t, cmd, params, "SERVO_OUTPUT_RAW.servo*_raw", st)
                actuators.use_actuators(rec, sigs, "SERVO_OUTPUT_RAW", "the servo outputs demixed through the "
                                        f"vehicle's swashplate (H_SW_TYPE {int(logp['H_SW_TYPE'])})",
                                        forced=want == "SERVO_OUTPUT_RAW")
                return
            tried.append(f"SERVO_OUTPUT_RAW: none from system {vid} on channels {', '.join(map(str, need))}")
    elif want == "SERVO_OUTPUT_RAW":
        if rec.meta.get("input") == "SERVO_OUTPUT_RAW":         # read channel by channel by _inputs
            rec.meta["servo_outputs"] = True
            rec.meta["input_kind"] = "servo_outputs"
            rec.meta["input_reason"] = ("asked for with --input SERVO_OUTPUT_RAW; no swashplate parameters "
                                        "(H_SW_TYPE) in the log, so taken channel by channel (an unmixed swashplate)")
            return
        tried.append("SERVO_OUTPUT_RAW: not in the log")
    if want in ACTUATOR_INPUTS:
        raise LogFormatError(f"--input {want}: {'; '.join(tried)}")


def _manual_control_sticks(m, keep, t, st):
    """MANUAL_CONTROL as the vehicle reads it: x forward (= -pitch), y roll, z collective 0..1000, r yaw."""
    out = []
    for name, f, scale, lo in (("stick_pitch", "x", -1e-3, -1.0), ("stick_roll", "y", 1e-3, -1.0),
                               ("stick_collective", "z", 1e-3, 0.0), ("stick_yaw", "r", 1e-3, -1.0)):
        raw = np.asarray(m[f], float)[keep]
        ok = raw != _INT16_MAX  # "axis not used"
        out.append(Signal.from_samples(name, t[ok], np.clip(raw[ok] * scale, lo, 1.0), f"MANUAL_CONTROL.{f}", st))
    return out


def _armed(rec, log, vid, offset):
    hb = log.get("HEARTBEAT")
    if not hb or "base_mode" not in hb:
        return
    keep = _from(hb, vid)
    if "type" in hb:
        keep &= ~np.isin(np.asarray(hb["type"], int), list(_NON_VEHICLE_TYPES))
    if not keep.any():
        return
    t = np.asarray(hb["_time_s"], float)[keep]
    t = _to_boot(t, offset) if offset is not None else t
    armed = (np.asarray(hb["base_mode"], int)[keep] & _SAFETY_ARMED) > 0
    rec.add(Signal.from_samples("armed", t, armed.astype(float), "HEARTBEAT.base_mode & SAFETY_ARMED",
                                "tlog record stamp on the vehicle clock"))


def euler_from_quaternion(w, x, y, z):
    """ZYX Euler angles (roll, pitch, yaw), rad, of unit quaternions (w, x, y, z) rotating body to NED."""
    w, x, y, z = (np.asarray(v, float) for v in (w, x, y, z))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
