"""Which vehicle flew the log, and which flight modes it flew in: what the log itself says.

The flybar model describes one vehicle: a single-rotor helicopter. A multirotor, a
VTOL or a fixed-wing log holds attitude and sticks too, and a fit of the paper's
structures converges on it, to numbers that mean nothing. :func:`vehicle_type`
reads the vehicle from the log, in this order of authority:

1. the tlog's HEARTBEAT ``type`` (MAV_TYPE) of the vehicle (``meta["mav_type"]``);
2. the log's parameters (``meta["log_params"]``): PX4's ``MAV_TYPE``; ArduPilot's
   ``Q_ENABLE`` (a QuadPlane: VTOL), ``FRAME_CLASS`` (6 helicopter, 11 dual, 13 quad
   helicopter, the rest multirotors), the ``H_*`` parameters (a TradHeli build);
   PX4's ``SYS_AUTOSTART`` airframe number (:data:`PX4_AIRFRAMES`);
3. nothing: the log does not say; it is treated as a helicopter, and the answer says so.

Flight modes (``meta["modes"]``, each ``{"t_s", "name", "closed_loop", "why"}``, the
mode from that time on) come from ArduPilot's MODE records, the tlog's HEARTBEAT
``custom_mode`` (ArduPilot's numbers, PX4's encoding, or this project's vehicle:
PX4's encoding with ``MAV_AUTOPILOT_GENERIC``) and the ULog's
``vehicle_status.nav_state``. A mode is ``closed_loop`` when a controller stands
between the sticks and the swashplate: every ArduPilot mode but ACRO with the flybar
passthrough (``H_FLYBAR_MODE`` 1); every PX4 mode (its rate controller runs in all of
them; a ULog is judged so only when the rate controller's topics are in it); every
mode of this project's vehicle but MANUAL.

The readers call :func:`dataflash_meta`, :func:`mavlink_meta` and :func:`ulog_meta`
(one line each) to keep this in ``rec.meta``; nothing here reads a file.
"""

from __future__ import annotations

import numpy as np

#: MAV_TYPE numbers (MAVLink common.xml) by kind.
MAV_TYPES = {
    0: ("unknown", "MAV_TYPE_GENERIC"), 1: ("fixed_wing", "MAV_TYPE_FIXED_WING"),
    2: ("multirotor", "MAV_TYPE_QUADROTOR"), 3: ("multirotor", "MAV_TYPE_COAXIAL"),
    4: ("helicopter", "MAV_TYPE_HELICOPTER"), 7: ("other", "MAV_TYPE_AIRSHIP"),
    8: ("other", "MAV_TYPE_FREE_BALLOON"), 9: ("other", "MAV_TYPE_ROCKET"), 10: ("other", "MAV_TYPE_GROUND_ROVER"),
    11: ("other", "MAV_TYPE_SURFACE_BOAT"), 12: ("other", "MAV_TYPE_SUBMARINE"),
    13: ("multirotor", "MAV_TYPE_HEXAROTOR"), 14: ("multirotor", "MAV_TYPE_OCTOROTOR"),
    15: ("multirotor", "MAV_TYPE_TRICOPTER"), 16: ("fixed_wing", "MAV_TYPE_FLAPPING_WING"),
    17: ("other", "MAV_TYPE_KITE"), 19: ("vtol", "MAV_TYPE_VTOL_TAILSITTER_DUOROTOR"),
    20: ("vtol", "MAV_TYPE_VTOL_TAILSITTER_QUADROTOR"), 21: ("vtol", "MAV_TYPE_VTOL_TILTROTOR"),
    22: ("vtol", "MAV_TYPE_VTOL_FIXEDROTOR"), 23: ("vtol", "MAV_TYPE_VTOL_TAILSITTER"),
    24: ("vtol", "MAV_TYPE_VTOL_TILTWING"), 25: ("vtol", "MAV_TYPE_VTOL_RESERVED5"),
    28: ("other", "MAV_TYPE_PARAFOIL"), 29: ("multirotor", "MAV_TYPE_DODECAROTOR"),
    35: ("multirotor", "MAV_TYPE_DECAROTOR"), 43: ("other", "MAV_TYPE_GENERIC_MULTIROTOR"),
}
#: ArduPilot FRAME_CLASS (ArduCopter) by kind.
FRAME_CLASSES = {1: "quad", 2: "hexa", 3: "octa", 4: "octaquad", 5: "Y6", 6: "heli", 7: "tri", 8: "single copter",
                 9: "coax copter", 10: "bicopter", 11: "heli dual", 12: "dodecahexa", 13: "heli quad", 14: "deca",
                 15: "scripting matrix", 16: "6DoF scripting", 17: "dynamic scripting matrix"}
#: PX4 SYS_AUTOSTART airframe number ranges (PX4's ROMFS/px4fmu_common/init.d/airframes) by kind.
PX4_AIRFRAMES = ((1000, 1999, "other", "simulation"), (2000, 2999, "fixed_wing", "standard plane"),
                 (3000, 3999, "fixed_wing", "flying wing"), (4000, 4999, "multirotor", "quadrotor x"),
                 (5000, 5999, "multirotor", "quadrotor +"), (6000, 6999, "multirotor", "hexarotor x"),
                 (7000, 7999, "multirotor", "hexarotor +"), (8000, 8999, "multirotor", "octorotor x"),
                 (9000, 9999, "multirotor", "octorotor +"), (10000, 10999, "multirotor", "quadrotor wide"),
                 (11000, 11999, "multirotor", "hexarotor coaxial"), (12000, 12999, "multirotor", "octorotor coaxial"),
                 (13000, 13999, "vtol", "VTOL"), (14000, 14999, "multirotor", "tricopter y+"),
                 (15000, 15999, "multirotor", "tricopter y-"), (16000, 16999, "helicopter", "helicopter"),
                 (17000, 17999, "other", "autogyro"), (50000, 59999, "other", "rover"),
                 (60000, 60999, "other", "boat"))
#: The kinds the flybar model describes ("unknown": the log does not say; treated as a helicopter).
DESCRIBED = ("helicopter", "unknown")
KIND_WORDS = {"helicopter": "a helicopter", "multirotor": "a multirotor", "vtol": "a VTOL",
              "fixed_wing": "a fixed-wing aircraft", "other": "not a helicopter", "unknown": "not said"}

#: MAV_AUTOPILOT numbers.
AUTOPILOT_GENERIC, AUTOPILOT_ARDUPILOT, AUTOPILOT_PX4 = 0, 3, 12
#: ArduCopter mode numbers (ArduCopter/mode.h).
ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
                    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
                    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL",
                    22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
                    28: "TURTLE"}
#: PX4 main modes of custom_mode byte 2 (px4_custom_mode.h); AUTO's sub modes in byte 3.
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
            8: "RATTITUDE"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET",
                9: "PRECLAND"}
#: This project's vehicle names the PX4 encoding its own way (docs/vehicle.md, "Flight modes").
OWN_NAMES = {"MANUAL": "MANUAL", "STABILIZED": "STABILIZE", "ALTCTL": "ALT_HOLD", "POSCTL": "POSITION",
             "OFFBOARD": "GUIDED", "AUTO.LOITER": "HOLD", "AUTO.TAKEOFF": "TAKEOFF", "AUTO.MISSION": "AUTO",
             "AUTO.RTL": "RTL", "AUTO.LAND": "LAND"}
#: PX4 vehicle_status.nav_state (vehicle_status.msg).
PX4_NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER", 5: "AUTO_RTL",
                  10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD", 15: "STAB", 17: "AUTO_TAKEOFF",
                  18: "AUTO_LAND", 19: "AUTO_FOLLOW_TARGET", 20: "AUTO_PRECLAND", 21: "ORBIT",
                  22: "AUTO_VTOL_TAKEOFF"}
#: ULog topics that only PX4's rate controller publishes: their formats in a log say it ran.
PX4_RATE_TOPICS = ("vehicle_rates_setpoint", "rate_ctrl_status")
#: MAV_TYPEs that are not the vehicle (ground stations, gimbals, ...): skipped among HEARTBEATs.
NON_VEHICLE_TYPES = {6, 18, 26, 27, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 45, 46}


def _mode(t_s, name, closed_loop, why):
    return {"t_s": float(t_s), "name": str(name), "closed_loop": closed_loop, "why": why}


def _changes(t, keys):
    """Indices where ``keys`` changes (the first sample included)."""
    keys = list(keys)
    return [i for i in range(len(keys)) if i == 0 or keys[i] != keys[i - 1]]


def ardupilot_mode(t_s, number: int, log_params: dict) -> dict:
    """One ArduCopter mode change: closed loop unless ACRO with the flybar passthrough."""
    name = ARDUCOPTER_MODES.get(int(number), f"mode {int(number)}")
    if name == "ACRO" and log_params.get("H_FLYBAR_MODE") == 1:
        return _mode(t_s, name, False, "ACRO with H_FLYBAR_MODE 1: the sticks pass through to the swashplate")
    if name == "ACRO":
        return _mode(t_s, name, True, "ArduPilot's ACRO flies a rate loop (H_FLYBAR_MODE is not 1)")
    return _mode(t_s, name, True, f"ArduPilot's {name} flies the attitude (or more) from the sticks")


def px4_custom_mode(t_s, custom: int, own: bool) -> dict:
    """One PX4-encoded custom_mode: every mode closed loop, but MANUAL of this project's own vehicle
    (``own``: MAV_AUTOPILOT_GENERIC)."""
    main, sub = (int(custom) >> 16) & 0xFF, (int(custom) >> 24) & 0xFF
    if main not in PX4_MAIN:  # (custom_mode 0: a writer that names no mode, e.g. flightlog.convert's tlog)
        return _mode(t_s, f"custom_mode {int(custom)}", None, "a custom_mode that names no PX4 mode: not judged")
    name = PX4_MAIN[main]
    if name == "AUTO":
        name += "." + PX4_AUTO_SUB.get(sub, str(sub))
    if own:
        name = OWN_NAMES.get(name, name)
        if name == "MANUAL":
            return _mode(t_s, name, False, "MANUAL: the sticks go straight to the swashplate")
        return _mode(t_s, name, True, f"{name}: the vehicle's onboard stabiliser flies it from the sticks")
    return _mode(t_s, name, True, f"PX4's {name}: PX4's rate controller runs in every mode of a rotorcraft")


def dataflash_meta(tables: dict, log_params: dict) -> dict:
    """``log_params`` and ``modes`` of a DataFlash log (its PARM and MODE records)."""
    out = {"log_params": dict(log_params)}
    m = tables.get("MODE")
    if m and "ModeNum" in m and len(m["ModeNum"]):
        t = np.asarray(m["TimeUS"], float) / 1e6 if "TimeUS" in m else np.arange(len(m["ModeNum"]), dtype=float)
        nums = [int(v) for v in m["ModeNum"]]
        out["modes"] = [ardupilot_mode(t[i], nums[i], log_params) for i in _changes(t, nums)]
    return out


def mavlink_meta(log: dict, vid, to_boot=None) -> dict:
    """``mav_type``, ``autopilot``, ``modes`` (from the vehicle's HEARTBEATs) and ``log_params`` (its
    PARAM_VALUEs) of a tlog. ``to_boot``: maps tlog stamps to the record's clock (None: as they are)."""
    out: dict = {}
    pv = log.get("PARAM_VALUE")
    if pv and "param_id" in pv and "param_value" in pv:
        keep = _rows_of(pv, vid)
        ids = [v.decode(errors="replace") if isinstance(v, bytes) else str(v) for v in np.asarray(pv["param_id"])[keep]]
        values = np.asarray(pv["param_value"], float)[keep]
        out["log_params"] = {k.rstrip("\x00"): float(v) for k, v in zip(ids, values, strict=True)}
    hb = log.get("HEARTBEAT")
    if not hb or "type" not in hb:
        return out
    keep = _rows_of(hb, vid) & ~np.isin(np.asarray(hb["type"], int), list(NON_VEHICLE_TYPES))
    if not keep.any():
        return out
    types = np.asarray(hb["type"], int)[keep]
    out["mav_type"] = int(np.bincount(types).argmax())
    if "autopilot" in hb:
        out["autopilot"] = int(np.bincount(np.asarray(hb["autopilot"], int)[keep]).argmax())
    if "custom_mode" not in hb or "_time_s" not in hb:
        return out
    t = np.asarray(hb["_time_s"], float)[keep]
    t = to_boot(t) if to_boot is not None else t
    custom = [int(v) for v in np.asarray(hb["custom_mode"])[keep]]
    ap = out.get("autopilot")
    lp = out.get("log_params", {})
    if ap == AUTOPILOT_ARDUPILOT:
        out["modes"] = [ardupilot_mode(t[i], custom[i], lp) for i in _changes(t, custom)]
    elif ap in (AUTOPILOT_PX4, AUTOPILOT_GENERIC):
        out["modes"] = [px4_custom_mode(t[i], custom[i], own=ap == AUTOPILOT_GENERIC) for i in _changes(t, custom)]
    return out


def ulog_meta(data: dict, log_params: dict, formats=()) -> dict:
    """``log_params``, ``modes`` (vehicle_status.nav_state) and ``px4_rate_controller`` of a ULog.

    ``data``: ``{(topic, multi_id): {field: ndarray}}``; ``formats``: the log's message formats."""
    out = {"log_params": {str(k): float(v) for k, v in log_params.items()
                          if isinstance(v, (int, float, np.integer, np.floating))}}
    rate_ctrl = [t for t in PX4_RATE_TOPICS if t in set(formats)]
    out["px4_rate_controller"] = bool(rate_ctrl)
    vs = data.get(("vehicle_status", 0))
    if vs and "nav_state" in vs and len(vs["nav_state"]):
        t = np.asarray(vs["timestamp"], float) / 1e6
        nav = [int(v) for v in vs["nav_state"]]
        modes = []
        for i in _changes(t, nav):
            name = PX4_NAV_STATES.get(nav[i], f"nav_state {nav[i]}")
            if rate_ctrl:
                modes.append(_mode(t[i], name, True, f"PX4's {name}: PX4's rate controller ran "
                                   f"({', '.join(rate_ctrl)} in the log), in every mode of a rotorcraft"))
            else:
                modes.append(_mode(t[i], name, None, "the log does not show PX4's rate controller"))
        out["modes"] = modes
    return out


def _rows_of(m: dict, vid) -> np.ndarray:
    n = len(m["_time_s"]) if "_time_s" in m else len(next(iter(m.values())))
    src = m.get("_srcSystem")
    if vid is None or src is None or len(src) != n:
        return np.ones(n, bool)
    return np.asarray(src) == vid


# ----------------------------------------------------------------------
# The vehicle
# ----------------------------------------------------------------------
def vehicle_type(meta: dict) -> dict:
    """``{"type", "described", "assumed", "source", "text"}`` of a record's ``meta`` (module docs)."""
    lp = meta.get("log_params") or {}
    mt = meta.get("mav_type")
    if mt is not None and mt in MAV_TYPES and MAV_TYPES[mt][0] != "unknown":
        kind, name = MAV_TYPES[mt]
        return _vehicle(kind, f"HEARTBEAT.type {mt} ({name})")
    if "MAV_TYPE" in lp and int(lp["MAV_TYPE"]) in MAV_TYPES and MAV_TYPES[int(lp["MAV_TYPE"])][0] != "unknown":
        kind, name = MAV_TYPES[int(lp["MAV_TYPE"])]
        src = f"the parameter MAV_TYPE {int(lp['MAV_TYPE'])} ({name})"
        auto = lp.get("SYS_AUTOSTART")
        if kind == "multirotor" and auto is not None and _airframe(auto)[0] == "vtol":
            kind, src = "vtol", src + f" and SYS_AUTOSTART {int(auto)} (a VTOL airframe)"
        return _vehicle(kind, src)
    if lp.get("Q_ENABLE", 0) >= 1:
        return _vehicle("vtol", f"the parameter Q_ENABLE {lp['Q_ENABLE']:g} (an ArduPilot QuadPlane)")
    if "FRAME_CLASS" in lp:
        fc = int(lp["FRAME_CLASS"])
        name = FRAME_CLASSES.get(fc, f"class {fc}")
        kind = "helicopter" if fc in (6, 11, 13) else "multirotor"
        what = f"the parameter FRAME_CLASS {fc} ({name}" + (", two or four rotors: not the single-rotor model)"
                                                            if fc in (11, 13) else ")")
        return _vehicle(kind, what)
    heli = sorted(k for k in lp if k.startswith("H_"))
    if heli:
        return _vehicle("helicopter", f"ArduPilot's helicopter parameters ({', '.join(heli[:3])}, ...)")
    if "Q_ENABLE" in lp:
        return _vehicle("fixed_wing", f"the parameter Q_ENABLE {lp['Q_ENABLE']:g} (an ArduPlane without VTOL)")
    if "SYS_AUTOSTART" in lp and int(lp["SYS_AUTOSTART"]) > 0:
        kind, name = _airframe(lp["SYS_AUTOSTART"])
        if kind is not None:
            return _vehicle(kind, f"the parameter SYS_AUTOSTART {int(lp['SYS_AUTOSTART'])} (PX4 airframe: {name})")
    return {"type": "unknown", "described": True, "assumed": True, "source": None,
            "text": "not said by the log (no HEARTBEAT type, MAV_TYPE, FRAME_CLASS or SYS_AUTOSTART): treated as "
                    "a helicopter"}


def _airframe(number):
    n = int(number)
    for lo, hi, kind, name in PX4_AIRFRAMES:
        if lo <= n <= hi:
            return kind, name
    return None, None


def _vehicle(kind: str, source: str) -> dict:
    described = kind == "helicopter" and "not the single-rotor model" not in source
    text = f"{KIND_WORDS[kind]}, from {source}"
    if not described:
        text += ": the flybar model does not describe it; black-box models only"
    return {"type": kind, "described": described, "assumed": False, "source": source, "text": text}


def modes_over(meta: dict, t0: float, t1: float) -> dict:
    """Seconds of ``[t0, t1]`` in each mode of ``meta["modes"]``, and the closed-loop share.

    Returns ``{"seconds": {name: s}, "closed_loop_s", "open_loop_s", "unknown_s", "closed": [names], "why"}``;
    None when the log names no mode."""
    modes = meta.get("modes") or []
    if not modes or not t1 > t0:
        return None
    starts = [m["t_s"] for m in modes]
    ends = starts[1:] + [np.inf]
    sec: dict = {}
    tot = {True: 0.0, False: 0.0, None: 0.0}
    why = {}
    for m, a, b in zip(modes, starts, ends, strict=True):
        a = t0 if m is modes[0] else a  # the first mode known holds from the record's start
        d = max(0.0, min(b, t1) - max(a, t0))
        if d <= 0:
            continue
        sec[m["name"]] = sec.get(m["name"], 0.0) + d
        tot[m["closed_loop"]] += d
        why[m["name"]] = m["why"]
    closed = [n for n in sec if any(mm["name"] == n and mm["closed_loop"] for mm in modes)]
    return {"seconds": sec, "closed_loop_s": tot[True], "open_loop_s": tot[False], "unknown_s": tot[None],
            "closed": closed, "why": "; ".join(why[n] for n in closed)}


__all__ = ["DESCRIBED", "dataflash_meta", "mavlink_meta", "modes_over", "ulog_meta", "vehicle_type"]
