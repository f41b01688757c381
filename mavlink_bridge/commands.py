"""The commands (COMMAND_LONG / COMMAND_INT), one handler each, in one dispatch table (:data:`COMMANDS`).

Each handler takes ``(vehicle, params, msg)`` with ``params`` the seven command
parameters as floats (COMMAND_INT's x, y as the raw integers, z as is) and returns
``(MAV_RESULT, reason, replies)``: the reason goes into the log and, for a refused
flight command, into a STATUSTEXT (the protocol's requests, :data:`REQUESTS`, are
only logged); the replies are sent after the COMMAND_ACK.

Semantics (docs/vehicle.md, "Commands"): a manoeuvre (take-off, land, RTL,
reposition, mission) is ACCEPTED when it starts; its progress shows in
CURRENT_MODE / HEARTBEAT and EXTENDED_SYS_STATE.landed_state, its end in a
STATUSTEXT and the mode that follows it.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as M

from mavlink_bridge import modes as md

#: param2 of COMPONENT_ARM_DISARM that forces a disarm in flight (the value PX4 and ArduPilot use).
FORCE_DISARM = 21196.0


def _finite(*xs) -> bool:
    return all(math.isfinite(x) for x in xs)


def _arm_disarm(v, p, msg):
    if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
        return M.MAV_RESULT_DENIED, "param1 must be 0 or 1", []
    arm = p[0] == 1.0
    if not arm and v.sim.armed and v._refresh_state() and not v._truth.landed and p[1] != FORCE_DISARM:
        return M.MAV_RESULT_DENIED, "disarm refused in flight: LAND first, or force with param2 21196", []
    v.set_armed(arm, f"by {msg.get_srcSystem()}/{msg.get_srcComponent()}")
    return M.MAV_RESULT_ACCEPTED, "", []


def takeoff_height_m(v, p, msg) -> float:
    """Height above home a NAV_TAKEOFF asks for (m); NaN if it asks for none.

    COMMAND_INT says its frame: GLOBAL is AMSL, the relative frames are above home.
    COMMAND_LONG (no frame): ArduPilot clients (MAVProxy's ``takeoff 2``) send a
    height above home, PX4 clients an altitude AMSL, so a param7 above
    :data:`~mavlink_bridge.modes.MAX_HEIGHT_M` is read as AMSL.
    """
    alt = p[6]
    if not math.isfinite(alt):
        return math.nan
    frame = getattr(msg, "frame", None)
    amsl = frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT) if frame is not None else alt > md.MAX_HEIGHT_M
    return alt - v.home[2] if amsl else alt


def _takeoff(v, p, msg):
    fm = v.modes
    if v.sim.stand != "free":
        return M.MAV_RESULT_DENIED, f"on the {v.sim.stand} stand only MANUAL flies", []
    if not v.sim.armed:
        return M.MAV_RESULT_DENIED, "arm first", []
    if not v._refresh_state() or not v._truth.landed:
        return M.MAV_RESULT_DENIED, "already flying", []
    h = takeoff_height_m(v, p, msg)
    if math.isnan(h):
        h = v.params.values["MIS_TAKEOFF_ALT"]
    if not 0.3 <= h <= md.MAX_HEIGHT_M:
        return M.MAV_RESULT_DENIED, f"take-off height {h:.1f} m outside 0.3..{md.MAX_HEIGHT_M:g} m", []
    fm.prepare()
    fm.after_takeoff = "GUIDED" if fm.mode.name == "GUIDED" else "HOLD"
    fm.takeoff_height_m = float(h)
    fm.spool_t_s = None
    if fm.stab.p0 is None:
        fm.frame_filter_only()
    old = fm.mode
    fm.mode = md.BY_NAME["TAKEOFF"]
    fm._enter(fm.mode, old)
    v.statustext(M.MAV_SEVERITY_INFO, f"take-off to {h:.1f} m")
    v.broadcast(fm.current_mode_msg())
    return M.MAV_RESULT_ACCEPTED, f"to {h:.1f} m", []


def _land(v, p, msg):
    if not v.sim.armed:
        return M.MAV_RESULT_DENIED, "not armed", []
    r, why = v.modes.set_mode(md.BY_NAME["LAND"], "commanded")
    return r, why, []


def _rtl(v, p, msg):
    if not v.sim.armed or not v._refresh_state() or v._truth.landed:
        return M.MAV_RESULT_DENIED, "not flying", []
    r, why = v.modes.set_mode(md.BY_NAME["RTL"], "commanded")
    return r, why, []


def _loiter(v, p, msg):
    r, why = v.modes.set_mode(md.BY_NAME["HOLD"], "commanded")
    return r, why, []


def _set_mode(v, p, msg):
    if not _finite(p[0]):
        return M.MAV_RESULT_DENIED, "param1 not finite", []
    base = int(p[0])
    custom = int(p[1]) if math.isfinite(p[1]) and 0 <= p[1] < 2**32 else -1
    sub = int(p[2]) if math.isfinite(p[2]) and 0 <= p[2] < 256 else 0
    px4_numbers = not any(math.isfinite(x) for x in p[3:7])     # MAVSDK leaves the unused params NaN
    mode = v.modes.resolve(base, custom, sub, px4_numbers) if base >= 0 and custom >= 0 else None
    if mode is None:
        return M.MAV_RESULT_DENIED, f"unknown mode (base {p[0]:g}, custom {p[1]:g}, sub {p[2]:g})", []
    r, why = v.modes.set_mode(mode, "commanded")
    return r, why, []


def _set_standard_mode(v, p, msg):
    std = int(p[0]) if math.isfinite(p[0]) else -1
    mode = next((m for m in md.MODES if std > 0 and m.standard == std), None)
    if mode is None:
        return M.MAV_RESULT_DENIED, f"no mode for standard mode {p[0]:g}", []
    if mode.name == "TAKEOFF":
        return _takeoff(v, [math.nan] * 7, msg)
    r, why = v.modes.set_mode(mode, "commanded")
    return r, why, []


def local_from_global(v, lat_deg: float, lon_deg: float, alt_m_amsl: float) -> np.ndarray:
    """NED position (m) of a geodetic point relative to home (flat earth, as the vehicle's GLOBAL_POSITION_INT)."""
    from sitl.geodesy import ned_from_geodetic

    lat0, lon0, alt0 = v.home
    n, e = ned_from_geodetic(lat_deg, lon_deg, lat0, lon0)
    return np.array([float(n), float(e), alt0 - alt_m_amsl])


def global_target(v, x, y, z, frame, is_int: bool):
    """NED position (m) of a command's or mission item's (x, y, z) in ``frame``; None if unusable."""
    lat = x * 1e-7 if is_int else x
    lon = y * 1e-7 if is_int else y
    if not _finite(lat, lon, z) or not (-90 <= lat <= 90 and -180 <= lon <= 180):
        return None
    rel = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    pos = local_from_global(v, lat, lon, z + v.home[2] if rel else z)
    pos[2] += v.modes._ground_z() if v.modes.stab is not None and v.modes.stab.p0 is not None else 0.0
    if float(np.hypot(pos[0], pos[1])) > 1000.0:
        return None
    return pos


def _reposition(v, p, msg):
    fm = v.modes
    if not v.sim.armed or not v._refresh_state() or v._truth.landed:
        return M.MAV_RESULT_DENIED, "not flying", []
    is_int = msg.get_msgId() == M.MAVLink_command_int_message.id
    frame = msg.frame if is_int else M.MAV_FRAME_GLOBAL
    pos = global_target(v, p[4], p[5], p[6], frame, is_int)
    if pos is None:
        return M.MAV_RESULT_DENIED, "target not finite or more than 1 km from home", []
    if not -md.MAX_HEIGHT_M <= pos[2] - fm._ground_z() <= 0.0:
        return M.MAV_RESULT_DENIED, "target below ground or too high", []
    if fm.mode.name != "GUIDED":
        r, why = fm.set_mode(md.BY_NAME["HOLD"], "reposition")
        if r != M.MAV_RESULT_ACCEPTED:
            return r, why, []
    speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else md.GUIDED_SPEED_M_S
    fm.goto(pos, min(speed, md.MAX_SPEED_M_S))
    return M.MAV_RESULT_ACCEPTED, f"to N {pos[0]:.1f} E {pos[1]:.1f} D {pos[2]:.1f} m", []


def _mission_start(v, p, msg):
    if not v.sim.armed:
        return M.MAV_RESULT_DENIED, "arm first", []
    r, why = v.modes.set_mode(md.BY_NAME["AUTO"], "mission start")
    return r, why, []


def _protocol_version(v, p, msg):
    return M.MAV_RESULT_ACCEPTED, "", [md.ProtocolVersionMessage()]


# ---- the protocol's requests (about messages and the vehicle)

#: AVAILABLE_MODES (development.xml): answered by REQUEST_MESSAGE, one message per mode.
AVAILABLE_MODES_ID = 435


def _params_finite(v, p, n: int) -> bool:
    """The first ``n`` command parameters (the ones the command reads) are finite; else counted."""
    if all(math.isfinite(x) for x in p[:n]):
        return True
    v.counters["nonfinite"] += 1
    return False


def _set_message_interval(v, p, msg):
    if not _params_finite(v, p, 2):
        return M.MAV_RESULT_DENIED, "", []
    msg_id, interval = int(p[0]), int(p[1])
    detail = f"message {msg_id}, {interval} us"
    if v.scheduler.known(msg_id) and msg_id in v._builders and interval >= -1:
        v.scheduler.set_interval_us(msg_id, interval, v.time_us)
        return M.MAV_RESULT_ACCEPTED, detail, []
    return M.MAV_RESULT_DENIED, detail, []


def _get_message_interval(v, p, msg):
    if not _params_finite(v, p, 1):
        return M.MAV_RESULT_DENIED, "", []
    msg_id = int(p[0])
    if not v.scheduler.known(msg_id):
        return M.MAV_RESULT_DENIED, "", []
    return M.MAV_RESULT_ACCEPTED, "", [M.MAVLink_message_interval_message(msg_id, v.scheduler.get_interval_us(msg_id))]


def _request_message(v, p, msg):
    if not _params_finite(v, p, 1):
        return M.MAV_RESULT_DENIED, "", []
    msg_id = int(p[0])
    detail = f"message {msg_id}"
    if msg_id == AVAILABLE_MODES_ID:       # param2 = mode index (1..n), 0 all
        index = int(p[1]) if math.isfinite(p[1]) else -1
        replies = v.modes.available_modes_msgs(index) if index >= 0 else []
        return (M.MAV_RESULT_ACCEPTED if replies else M.MAV_RESULT_DENIED), detail, replies
    if msg_id in v._builders and v._refresh_state():
        reply = v._builders[msg_id]()
        if reply is not None:
            return M.MAV_RESULT_ACCEPTED, detail, [reply]
    return M.MAV_RESULT_DENIED, detail, []


def _autopilot_capabilities(v, p, msg):
    return M.MAV_RESULT_ACCEPTED, "", [v._autopilot_version()]


def _home_position(v, p, msg):
    return M.MAV_RESULT_ACCEPTED, "", [v._home_position()]


#: MAV_CMD -> handler(vehicle, params, msg) -> (MAV_RESULT, reason, replies)
COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: _takeoff,
    M.MAV_CMD_NAV_LAND: _land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _rtl,
    M.MAV_CMD_NAV_LOITER_UNLIM: _loiter,
    M.MAV_CMD_DO_SET_MODE: _set_mode,
    262: _set_standard_mode,                 # MAV_CMD_DO_SET_STANDARD_MODE (development.xml)
    M.MAV_CMD_DO_REPOSITION: _reposition,
    M.MAV_CMD_MISSION_START: _mission_start,
    519: _protocol_version,                  # MAV_CMD_REQUEST_PROTOCOL_VERSION
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: _request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _autopilot_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: _home_position,
}

#: Requests whose refusal is only logged (a manoeuvre's refusal is also announced in a STATUSTEXT).
REQUESTS = frozenset({M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
                      M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION})
