"""The vehicle's protocol handlers: one per received message, dispatched by message id.

:class:`ProtocolHandlers` is a part of :class:`mavlink_bridge.vehicle.Vehicle` (a
mixin: ``Vehicle.handle`` looks the message id up in :meth:`ProtocolHandlers._handler_table`).
Commands are dispatched again by command number, through the table of
:data:`mavlink_bridge.commands.COMMANDS` (flight commands and the protocol's
requests: message intervals, REQUEST_MESSAGE, capabilities, home).
Parameters (PARAM_* and PARAM_EXT_*), legacy stream control, set points, SET_MODE,
FTP (NAK), PING, TIMESYNC and the lockstep grant (SYSTEM_TIME) are here too; RC
input is :mod:`mavlink_bridge.rc_input`, missions :mod:`mavlink_bridge.missions`.
"""

from __future__ import annotations

import logging
import math
import struct
from collections import deque

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import commands as cmds

log = logging.getLogger("heli_sitl.vehicle")

M = mavlink2

#: REQUEST_DATA_STREAM stream ids -> the messages they switch (as ArduPilot groups them).
DATA_STREAMS = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_SCALED_IMU),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                                        M.MAVLINK_MSG_ID_MISSION_CURRENT, M.MAVLINK_MSG_ID_BATTERY_STATUS),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_RC_CHANNELS,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_SIM_STATE),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY),
}

#: MAV_PARAM_ERROR_TYPE_MISMATCH: in current common.xml (and MAVSDK's), not yet in pymavlink's (values 0-5).
MAV_PARAM_ERROR_TYPE_MISMATCH = 7

#: Distinct (system, component) pairs whose first HEARTBEAT is logged (a flood of ids stops there).
MAX_SYSTEMS_LOGGED = 64

#: Byte offset of PARAM_EXT_SET.param_value in its payload (target_system, target_component, param_id[16]).
PARAM_EXT_SET_VALUE_OFFSET = 18


def _char_field_bytes(msg, offset: int, length: int, decoded) -> bytes:
    """The raw bytes of a ``char[length]`` field at ``offset`` in ``msg``'s payload.

    pymavlink decodes char arrays as text cut at the first NUL, which loses a binary
    value (PARAM_EXT_SET carries a float's 4 bytes: 0.5 is ``00 00 00 3f``), so the
    bytes come from the packet as received (MAVLink 2 drops trailing zeros: padded
    back). A message built in-process and never packed has no packet: its field as given.
    """
    buf = msg.get_msgbuf()
    if not buf:
        data = decoded.encode("latin-1") if isinstance(decoded, str) else bytes(decoded)
        return data[:length] + bytes(length - min(len(data), length))
    buf = bytes(buf)
    header = 10 if buf[0] == M.PROTOCOL_MARKER_V2 else 6
    payload = buf[header:header + buf[1]]
    field = payload[offset:offset + length]
    return field + bytes(length - len(field))


class ProtocolHandlers:
    """The handlers of received messages (part of :class:`~mavlink_bridge.vehicle.Vehicle`)."""

    def _handler_table(self) -> dict:
        """``{message id: handler(msg, link)}``, the dispatch of :meth:`Vehicle.handle`."""
        handlers = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            M.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: self._on_rc_override,
            M.MAVLINK_MSG_ID_MANUAL_CONTROL: self._on_manual_control,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command,
            M.MAVLINK_MSG_ID_COMMAND_INT: self._on_command,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            M.MAVLINK_MSG_ID_PARAM_EXT_REQUEST_LIST: self._on_param_ext_request_list,
            M.MAVLINK_MSG_ID_PARAM_EXT_REQUEST_READ: self._on_param_ext_request_read,
            M.MAVLINK_MSG_ID_PARAM_EXT_SET: self._on_param_ext_set,
            M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream,
            M.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_setpoint,
            M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_setpoint,
            M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: self._on_ftp,
            M.MAVLINK_MSG_ID_PING: self._on_ping,
            M.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._on_system_time,
        }
        for mid in (M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
                    M.MAVLINK_MSG_ID_MISSION_COUNT, M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM,
                    M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, M.MAVLINK_MSG_ID_MISSION_REQUEST,
                    M.MAVLINK_MSG_ID_MISSION_SET_CURRENT):
            handlers[mid] = self.missions.on_message
        return handlers

    def _on_heartbeat(self, msg, link) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        if key not in self.gcs_seen and len(self.gcs_seen) < MAX_SYSTEMS_LOGGED:
            name = getattr(link, "name", "headless")
            self.gcs_seen[key] = name
            log.info("t=%.2f s system %d/%d (type %d) connected on %s", self.time_s, key[0], key[1], msg.type, name)

    def _on_set_mode(self, msg, link) -> None:
        if msg.target_system not in (0, self.sysid):
            self.counters["other_target"] += 1
            return
        mode = self.modes.resolve(int(msg.base_mode), int(msg.custom_mode))
        if mode is None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"SET_MODE refused: unknown mode {msg.custom_mode}")
            return
        result, why = self.modes.set_mode(mode, "SET_MODE")
        if result != M.MAV_RESULT_ACCEPTED:
            self.statustext(M.MAV_SEVERITY_WARNING, f"SET_MODE {mode.name} refused: {why}")

    def _on_setpoint(self, msg, link) -> None:
        if not self._from_our_gcs(msg):
            return
        if self.modes.stab is None or self.modes.stab.p0 is None:
            why = "not in GUIDED"
        elif msg.get_msgId() == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            why = self.modes.on_attitude_target(msg)
        else:
            why = self.modes.on_position_target(msg)
        if why is not None:
            if "finite" in why:
                self.counters["nonfinite"] += 1
            if why != "not in GUIDED":    # set points streamed before the mode switch are normal
                self.statustext(M.MAV_SEVERITY_WARNING, f"{msg.get_type()} ignored: {why}")

    def _on_request_data_stream(self, msg, link) -> None:
        """Legacy stream control: a stream group onto the intervals of its messages (as ArduPilot)."""
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return
        groups = DATA_STREAMS.keys() if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else (
            [msg.req_stream_id] if msg.req_stream_id in DATA_STREAMS else [])
        for g in groups:
            for msg_id in DATA_STREAMS[g]:
                if msg.start_stop == 0 or msg.req_message_rate == 0:
                    self.scheduler.set_rate(msg_id, 0, self.time_us)
                else:
                    self.scheduler.set_rate(msg_id, float(msg.req_message_rate), self.time_us)
        self._chatty(logging.INFO, "t=%.2f s REQUEST_DATA_STREAM %d at %d Hz (%s) from %d/%d", self.time_s,
                     msg.req_stream_id, msg.req_message_rate, "start" if msg.start_stop else "stop",
                     msg.get_srcSystem(), msg.get_srcComponent())

    def _ack(self, link, msg, command: int, result: int) -> None:
        self.reply(link, M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                       msg.get_srcComponent()))

    def _on_command(self, msg, link) -> None:
        """COMMAND_LONG / COMMAND_INT: dispatched on the command number through
        :data:`mavlink_bridge.commands.COMMANDS`, acknowledged, then the handler's replies."""
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return
        cmd = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_msgId() == M.MAVLINK_MSG_ID_COMMAND_LONG:
            p += [msg.param5, msg.param6, msg.param7]
        else:
            p += [float(msg.x), float(msg.y), msg.z]
        who = f"{msg.get_srcSystem()}/{msg.get_srcComponent()}"
        name = M.enums["MAV_CMD"][cmd].name if cmd in M.enums["MAV_CMD"] else str(cmd)
        handler = cmds.COMMANDS.get(cmd)
        if handler is None:
            result, detail, replies = M.MAV_RESULT_UNSUPPORTED, "", []
        else:
            result, detail, replies = handler(self, p, msg)
        # a refused manoeuvre is announced (the reason a pilot needs); a refused request only logged
        if cmd not in cmds.REQUESTS and result not in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS) and detail:
            self.statustext(M.MAV_SEVERITY_WARNING, f"{name.replace('MAV_CMD_', '')} refused: {detail}")
        detail = f" ({detail})" if detail else ""
        self._chatty(logging.INFO, "t=%.2f s command %s%s from %s: %s", self.time_s, name, detail, who,
                     M.enums["MAV_RESULT"][result].name if result in M.enums["MAV_RESULT"] else result)
        self._ack(link, msg, cmd, result)
        for r in replies:
            self.reply(link, r)

    def param_value(self, index: int):
        name = self.params.names[index]
        return M.MAVLink_param_value_message(name.encode("ascii"), self.params.get(name),
                                             M.MAV_PARAM_TYPE_REAL32, len(self.params), index)

    def _on_param_request_list(self, msg, link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return
        self._chatty(logging.INFO, "t=%.2f s parameter list requested by %d/%d", self.time_s, msg.get_srcSystem(),
                 msg.get_srcComponent())
        if link is None:
            for i in range(len(self.params)):
                self.reply(None, self.param_value(i))
        else:
            link.param_queue = deque(range(len(self.params)))

    def service_links(self, budget: int = 40) -> None:
        """Send queued PARAM_VALUEs (a few per call, so the stream keeps its rate)."""
        for link in self.links:
            q = getattr(link, "param_queue", None)
            n = 0
            while q and n < budget:
                self.reply(link, self.param_value(q.popleft()))
                n += 1

    def _on_param_request_read(self, msg, link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return
        idx = msg.param_index
        if idx < 0:
            idx = self.params.index.get(msg.param_id, -1)
        if 0 <= idx < len(self.params):
            self.reply(link, self.param_value(idx))
        else:
            self.counters["param_rejected"] += 1
            self._param_error(link, msg, msg.param_id if msg.param_index < 0 else "", msg.param_index,
                              M.MAV_PARAM_ERROR_DOES_NOT_EXIST)

    def _param_error(self, link, msg, name: str, index: int, error: int) -> None:
        """PARAM_ERROR (MAV_PARAM_ERROR ``error``) to the client whose request failed.

        MAVSDK's parameter client ends the request with the matching result
        (DOES_NOT_EXIST, VALUE_OUT_OF_RANGE, READ_ONLY, TYPE_MISMATCH) instead of
        retrying and timing out (docs/vehicle.md, "Parameters").
        """
        self.reply(link, M.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                       name.encode("ascii", "replace")[:16], int(index), error))

    def _on_param_set(self, msg, link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return
        name = msg.param_id
        value = float(msg.param_value)
        if msg.param_type != M.MAV_PARAM_TYPE_REAL32 and name in self.params.index:
            reason = f"{name} is REAL32 (type 9), not type {msg.param_type}"
            error = MAV_PARAM_ERROR_TYPE_MISMATCH
        else:
            reason = self.params.set(name, value)
            error = (M.MAV_PARAM_ERROR_DOES_NOT_EXIST if name not in self.params.index else
                     M.MAV_PARAM_ERROR_READ_ONLY if self.params.read_only(name) else
                     M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
        who = f"{msg.get_srcSystem()}/{msg.get_srcComponent()}"
        if reason is not None:
            self.counters["param_rejected"] += 1
            if not math.isfinite(value):
                self.counters["nonfinite"] += 1
            self._chatty(logging.WARNING, "t=%.2f s PARAM_SET %s=%r from %s rejected: %s", self.time_s, name, value,
                         who, reason)
            self.statustext(M.MAV_SEVERITY_WARNING, f"param rejected: {reason}")
            # the refusal first (MAVSDK ends the request on it), then the value in force (the classic
            # answer, which MAVProxy and QGroundControl read as "not changed")
            self._param_error(link, msg, name, -1, error)
            if name not in self.params.index:
                return
        else:
            self._chatty(logging.INFO, "t=%.2f s PARAM_SET %s=%g from %s", self.time_s, name, self.params.get(name),
                         who)
            if name.startswith("RC_CH_"):     # the channel map changed: fly the new channels
                self._apply_pwm()
        self.broadcast(self.param_value(self.params.index[name]))

    def param_ext_value(self, index: int):
        name = self.params.names[index]
        raw = struct.pack("<f", self.params.get(name)) + bytes(124)
        return M.MAVLink_param_ext_value_message(name.encode("ascii"), raw, M.MAV_PARAM_EXT_TYPE_REAL32,
                                                 len(self.params), index)

    def _on_param_ext_request_list(self, msg, link) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            for i in range(len(self.params)):
                self.reply(link, self.param_ext_value(i))

    def _on_param_ext_request_read(self, msg, link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        idx = msg.param_index if msg.param_index >= 0 else self.params.index.get(msg.param_id, -1)
        if 0 <= idx < len(self.params):
            self.reply(link, self.param_ext_value(idx))
        else:
            self.counters["param_rejected"] += 1

    def _on_param_ext_set(self, msg, link) -> None:
        """PARAM_EXT_SET: answered by PARAM_EXT_ACK (ACCEPTED, VALUE_UNSUPPORTED or FAILED)."""
        if not self._for_us(msg.target_system, msg.target_component):
            return
        name = msg.param_id
        raw = _char_field_bytes(msg, PARAM_EXT_SET_VALUE_OFFSET, 128, msg.param_value)
        if msg.param_type != M.MAV_PARAM_EXT_TYPE_REAL32:
            reason, result = f"{name} is REAL32, not ext type {msg.param_type}", M.PARAM_ACK_VALUE_UNSUPPORTED
        else:
            value = struct.unpack("<f", raw[:4])[0]
            reason = self.params.set(name, value)
            result = M.PARAM_ACK_ACCEPTED if reason is None else (
                M.PARAM_ACK_FAILED if name not in self.params.index else M.PARAM_ACK_VALUE_UNSUPPORTED)
            if reason is not None and not math.isfinite(value):
                self.counters["nonfinite"] += 1
        if reason is not None:
            self.counters["param_rejected"] += 1
            self.statustext(M.MAV_SEVERITY_WARNING, f"param rejected: {reason}")
        elif name.startswith("RC_CH_"):
            self._apply_pwm()
        current = struct.pack("<f", self.params.get(name)) if name in self.params.index else raw[:4]
        self.reply(link, M.MAVLink_param_ext_ack_message(name.encode("ascii")[:16], current + bytes(124),
                                                         M.MAV_PARAM_EXT_TYPE_REAL32, result))

    def _on_ftp(self, msg, link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return
        req = bytes(msg.payload) + bytes(251 - len(msg.payload))
        seq = (req[0] | (req[1] << 8)) + 1
        session, opcode = req[2], req[3]
        if opcode in (128, 129):       # an ACK/NAK sent to us: nothing to answer
            return
        out = bytearray(251)
        out[0], out[1], out[2] = seq & 0xFF, (seq >> 8) & 0xFF, session
        out[5] = opcode                # req_opcode
        if opcode in (1, 2):           # TerminateSession, ResetSessions: nothing open, fine
            out[3], out[4] = 128, 0
        else:                          # everything else: NAK FileNotFound (no file system here)
            out[3], out[4], out[12] = 129, 1, 10
        self.reply(link, M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                                  list(out)))

    def _on_ping(self, msg, link) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            self.reply(link, M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                    msg.get_srcComponent()))

    def _on_timesync(self, msg, link) -> None:
        if msg.tc1 == 0:
            # tc1 = simulation time in ns; never 0, which would make the answer look like a request
            self.reply(link, M.MAVLink_timesync_message(max(1, self.time_us * 1000), msg.ts1))

    def _on_system_time(self, msg, link) -> None:
        # lockstep grant: SYSTEM_TIME with time_unix_usec = 0 lets the vehicle run up to time_boot_ms
        if msg.time_unix_usec == 0:
            self.lockstep_grant_us = max(self.lockstep_grant_us, int(msg.time_boot_ms) * 1000)
