"""A simple mission: the MAVLink mission protocol (MISSION_ITEM_INT) and its flight in AUTO.

Upload: MISSION_COUNT -> the vehicle asks for each item with MISSION_REQUEST_INT
-> MISSION_ITEM_INT ... -> MISSION_ACK. Download: MISSION_REQUEST_LIST ->
MISSION_COUNT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT. Only the plain
mission (MAV_MISSION_TYPE_MISSION) is stored; fences and rally points are
answered with an empty list.

Flown in AUTO: NAV_TAKEOFF (climb to its height, if on the ground), NAV_WAYPOINT
(fly to it at 1 m/s, hold param1 s), NAV_LAND (land where it is, or at its
position if given), NAV_RETURN_TO_LAUNCH; anything else is skipped with a
STATUSTEXT. At the end of the list the vehicle holds (HOLD).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as M

from mavlink_bridge import modes as md

#: Longest mission accepted.
MAX_ITEMS = 200

FLOWN = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)


class Missions:
    """The stored mission of one vehicle and the upload in progress."""

    def __init__(self, vehicle):
        self.v = vehicle
        self.items: list = []
        self._upload: list | None = None
        self._upload_n = 0
        self.current = 0
        self._hold_until = None

    # ------------------------------------------------------------------ protocol
    def on_message(self, msg, link) -> None:
        v = self.v
        if not v._for_us(msg.target_system, msg.target_component):
            v.counters["other_target"] += 1
            return
        t = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        if t == "MISSION_REQUEST_LIST":
            n = len(self.items) if mtype == M.MAV_MISSION_TYPE_MISSION else 0
            v.reply(link, M.MAVLink_mission_count_message(*src, n, mtype))
        elif t == "MISSION_CLEAR_ALL":
            if mtype in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
                self.items = []
            v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_ACCEPTED, mtype))
        elif t == "MISSION_COUNT":
            if mtype != M.MAV_MISSION_TYPE_MISSION:
                v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_UNSUPPORTED, mtype))
            elif msg.count > MAX_ITEMS:
                v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_NO_SPACE, mtype))
            elif msg.count == 0:
                self.items = []
                v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_ACCEPTED, mtype))
            else:
                self._upload, self._upload_n = [], int(msg.count)
                v.reply(link, M.MAVLink_mission_request_int_message(*src, 0, mtype))
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(msg, link, src, mtype)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mtype == M.MAV_MISSION_TYPE_MISSION and 0 <= msg.seq < len(self.items):
                it = self.items[msg.seq]
                v.reply(link, M.MAVLink_mission_item_int_message(
                    *src, msg.seq, it.frame, it.command, int(msg.seq == self.current), it.autocontinue,
                    it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype))
            else:
                v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_INVALID_SEQUENCE, mtype))
        elif t == "MISSION_SET_CURRENT":
            if 0 <= msg.seq < len(self.items):
                self.current = int(msg.seq)
                v.broadcast(self.current_msg())

    def _on_item(self, msg, link, src, mtype) -> None:
        v = self.v
        if self._upload is None or mtype != M.MAV_MISSION_TYPE_MISSION:
            v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_DENIED, mtype))
            return
        if msg.seq != len(self._upload):
            if msg.seq < len(self._upload):
                return                 # a repeat: ignore
            v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_INVALID_SEQUENCE, mtype))
            return
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        if msg.command in FLOWN and msg.command != M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ok = math.isfinite(msg.z) and (not is_int or msg.frame in (
                M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_MISSION))
            if not ok:
                self._upload = None
                v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_INVALID, mtype))
                return
        self._upload.append(_Item(msg, is_int))
        if len(self._upload) == self._upload_n:
            self.items, self._upload = self._upload, None
            self.current = 0
            v.statustext(M.MAV_SEVERITY_INFO, f"mission of {len(self.items)} items received")
            v.reply(link, M.MAVLink_mission_ack_message(*src, M.MAV_MISSION_ACCEPTED, mtype))
        else:
            v.reply(link, M.MAVLink_mission_request_int_message(*src, len(self._upload), mtype))

    def current_msg(self):
        return M.MAVLink_mission_current_message(self.current)

    # ------------------------------------------------------------------ flight
    def start(self, fm) -> None:
        self.current = min(self.current, max(len(self.items) - 1, 0))
        self._begin(fm)

    def _begin(self, fm) -> None:
        v = self.v
        self._hold_until = None
        if self.current >= len(self.items):
            return
        it = self.items[self.current]
        v.broadcast(self.current_msg())
        if it.command == M.MAV_CMD_NAV_WAYPOINT:
            pos = self._pos(fm, it)
            if pos is not None:
                fm.goto(pos)
        elif it.command == M.MAV_CMD_NAV_TAKEOFF:
            h = it.z if it.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) \
                else it.z - v.home[2]
            here = fm._here()
            fm.goto([here[0], here[1], fm._ground_z() - min(max(h, 0.3), md.MAX_HEIGHT_M)], 0.5)

    def _pos(self, fm, it):
        from mavlink_bridge.commands import global_target

        if it.frame == M.MAV_FRAME_MISSION or (it.x == 0 and it.y == 0):
            here = fm._here()           # no position: here, at the item's height
            h = it.z if it.frame != M.MAV_FRAME_GLOBAL_INT else it.z - self.v.home[2]
            return np.array([here[0], here[1], fm._ground_z() - h])
        return global_target(self.v, it.x, it.y, it.z, it.frame, it.is_int)

    def step(self, fm, dt: float) -> None:
        """Advance the mission by one frame (called in AUTO)."""
        v = self.v
        if self.current >= len(self.items):
            fm.set_mode(md.BY_NAME["HOLD"], "mission complete")
            return
        it = self.items[self.current]
        if it.command == M.MAV_CMD_NAV_LAND:
            fm.set_mode(md.BY_NAME["LAND"], "mission")
            self.current = len(self.items)
            return
        if it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            fm.set_mode(md.BY_NAME["RTL"], "mission")
            self.current = len(self.items)
            return
        if it.command not in FLOWN:
            v.statustext(M.MAV_SEVERITY_WARNING, f"mission item {self.current}: command {it.command} skipped")
            self._next(fm)
            return
        if fm._target is not None and np.allclose(fm.sp.pos_ned_m, fm._target[0]) and \
                float(np.linalg.norm(fm._here() - fm._target[0])) < 0.3:
            if self._hold_until is None:
                self._hold_until = v.time_s + (it.param1 if it.command == M.MAV_CMD_NAV_WAYPOINT
                                               and math.isfinite(it.param1) else 0.0)
            if v.time_s >= self._hold_until:
                v.broadcast(M.MAVLink_mission_item_reached_message(self.current))
                self._next(fm)

    def _next(self, fm) -> None:
        self.current += 1
        self._begin(fm)


class _Item:
    """One stored mission item (the fields of MISSION_ITEM_INT)."""

    __slots__ = ("frame", "command", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z",
                 "is_int")

    def __init__(self, msg, is_int: bool):
        self.frame, self.command, self.autocontinue = msg.frame, msg.command, msg.autocontinue
        self.param1, self.param2, self.param3, self.param4 = msg.param1, msg.param2, msg.param3, msg.param4
        self.is_int = is_int
        if is_int:
            self.x, self.y = msg.x, msg.y
        else:
            self.x, self.y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
            self.is_int = True
        self.z = msg.z
