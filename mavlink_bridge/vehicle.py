"""The MAVLink vehicle: a simulator, its message schedule, and the protocol.

:class:`Vehicle` owns a :class:`sitl.simulator.Simulator` (composition, not
inheritance) and is driven from outside: the live runner
(:mod:`mavlink_bridge.runner`) and the headless ``simulate``
(:mod:`mavlink_bridge.headless`) both call :meth:`Vehicle.advance_to` and
:meth:`Vehicle.receive` / :meth:`Vehicle.handle`, so both produce the same
message stream and the same tlog. The vehicle knows nothing about sockets or
the wall clock: every message is stamped with simulation time, and the links
it sends to are objects with ``send_msg(msg)`` (see
:mod:`mavlink_bridge.endpoints`).

Everything sent and received goes to the tlog once: outgoing messages are
packed for the log by a MAVLink object of their own (unsigned, its own
sequence numbers), so the log does not depend on which clients are connected;
incoming packets are logged as received (raw bytes), after the CRC check.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import struct
from collections import deque
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import commands as cmds
from mavlink_bridge.framing import pack_v2
from mavlink_bridge.missions import Missions
from mavlink_bridge.modes import PROTOCOL_VERSION_ID, FlightModes
from mavlink_bridge.params import ParamTable
from mavlink_bridge.scheduler import MessageScheduler
from mavlink_bridge.tlog import TLOG_EPOCH_US, TlogWriter
from sitl.errors import ParamError
from sitl.geodesy import geodetic_from_ned
from sitl.sticks import channel_map, stick_to_pwm

log = logging.getLogger("heli_sitl.vehicle")

M = mavlink2

#: SYSTEM_TIME.time_unix_usec = this + simulation time (2025-01-01T00:00:00Z).
UNIX_EPOCH_US = 1_735_689_600 * 1_000_000

#: Where the vehicle is at simulation start unless told otherwise: the
#: University of Michigan, Ann Arbor (where Kim and Tilbury flew), lat, lon deg, alt m AMSL.
DEFAULT_HOME = (42.2936, -83.7166, 256.0)

UINT16_MAX = 65535
INT16_MAX = 32767

#: Message ids the vehicle streams, with their default rates in Hz (0: on request).
DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_RC_CHANNELS: 50.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    M.MAVLINK_MSG_ID_SIM_STATE: 50.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY: 50.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.0,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: 0.0,
    M.MAVLINK_MSG_ID_SCALED_IMU: 0.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.0,
    436: 0.5,   # CURRENT_MODE (development.xml), nominally 0.5 Hz
    437: 0.2,   # AVAILABLE_MODES_MONITOR
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 0.0,
}

#: REQUEST_DATA_STREAM stream ids -> the messages they switch (as ArduPilot groups them).
DATA_STREAMS = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_SCALED_IMU),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                                        M.MAVLINK_MSG_ID_MISSION_CURRENT),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_RC_CHANNELS,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_SIM_STATE),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY),
}

#: Layout of DEBUG_FLOAT_ARRAY "ROTOR" (array_id 1): index -> quantity.
ROTOR_ARRAY_FIELDS = (
    "theta_o_rad",      # 0 collective blade pitch after compliance
    "beta_c_rad",       # 1 flybar tilt, cosine (averaged fidelity)
    "beta_s_rad",       # 2 flybar tilt, sine (averaged fidelity)
    "xi_rad",           # 3 rotor azimuth (blade fidelity)
    "beta_rad",         # 4 flybar flap (blade fidelity)
    "thrust_N",         # 5 main rotor thrust
    "delta_phi_m",      # 6 pilot commands in use (after stick mapping)
    "delta_theta_m",    # 7
    "delta_o_deg",      # 8
    "delta_psi_deg",    # 9
    "height_m",         # 10 skid height above ground
)
ROTOR_ARRAY_ID = 1

#: Messages accepted without a signature when signing is on (they change nothing).
UNSIGNED_OK = frozenset({
    M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_PING, M.MAVLINK_MSG_ID_TIMESYNC,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_RADIO_STATUS,
    M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM, M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,
    M.MAVLINK_MSG_ID_PARAM_EXT_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_EXT_REQUEST_READ,
})

#: PWM accepted as is; outside it, values are clamped into it if within
#: PWM_CLAMP_US, otherwise ignored (the channel keeps its value). Both counted.
PWM_VALID_US = (1000, 2000)
PWM_CLAMP_US = (800, 2200)

#: The counters of hostile or odd input, with their NAMED_VALUE_INT names (<= 10 chars).
COUNTERS = {
    "rx_packets": "RX_PKTS",          # valid packets received (not hostile; for scale)
    "bad_crc": "RX_BADCRC",           # CRC mismatch
    "bad_bytes": "RX_JUNK",           # runs of bytes that are not a packet start
    "malformed": "RX_MALFORM",        # bad length / flags / payload
    "truncated": "RX_TRUNC",          # datagram ended inside a packet
    "unknown_id": "RX_UNKNOWN",       # message id not in common.xml
    "unsigned": "RX_UNSIGN",        # signing on, unsigned packet that would change something
    "bad_signature": "RX_BADSIG",     # signing on, signature present but wrong / replayed
    "other_target": "RX_OTHTGT",    # addressed to another system or component
    "gcs_denied": "RX_GCSDENY",       # override from a system other than SYSID_MYGCS
    "pwm_out_of_range": "RX_PWMRNG",  # RC override values outside 1000..2000
    "manual_out_of_range": "RX_MANRNG",  # MANUAL_CONTROL axes outside their range
    "param_rejected": "PRM_REJECT",   # PARAM_SET refused (unknown name, NaN, out of range)
    "nonfinite": "NONFINITE",         # non-finite numbers in input or state, suppressed
    "blowups": "BLOWUPS",             # physics blow-ups (simulator reset itself)
    "parser_errors": "RX_PARSERR",    # exceptions inside the parser (parser reset)
    "tx_dropped": "TX_DROPPED",       # packets not sent because a link was congested
    "rx_kernel_dropped": "RX_KDROP",  # datagrams the kernel dropped (receive queue full)
    "statustext_suppressed": "TX_STSUPPR",  # STATUSTEXTs over the rate limit
}

#: MAV_PARAM_ERROR_TYPE_MISMATCH: in current common.xml (and MAVSDK's), not yet in pymavlink's (values 0-5).
MAV_PARAM_ERROR_TYPE_MISMATCH = 7

#: Distinct (system, component) pairs whose first HEARTBEAT is logged (a flood of ids stops there).
MAX_SYSTEMS_LOGGED = 64

#: Lines of per-request log (commands, parameter writes) per second of simulation time.
LOG_LINES_PER_S = 50

#: STATUSTEXT budget: at most this many per second of simulation time (CRITICAL and worse are exempt).
STATUSTEXT_PER_S = 20


@dataclass
class Telemetry:
    """What a pilot sees at one frame (handed to headless input providers)."""

    time_s: float
    measurement: object   # sitl.sensors.Measurement
    truth: object         # sitl.simulator.Truth
    armed: bool
    pwm_us: dict          # {channel: us} in use


def signing_key_from_passphrase(passphrase: str) -> bytes:
    """32-byte MAVLink 2 signing key: SHA-256 of the passphrase (as MAVProxy's ``signing setup``)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def _clamp(v, lo, hi):
    return lo if v < lo else hi if v > hi else v


def _i16(v: float) -> int:
    return int(_clamp(round(v), -32768, 32767))


class Vehicle:
    """The simulated helicopter as a MAVLink system.

    Parameters
    ----------
    params : sitl.params.Params, path or None
        Model parameters (None: the shipped default file).
    fidelity, stand : str
        Passed to :class:`sitl.simulator.Simulator`.
    seed : int
        Seed of the simulator's generator (sensor noise).
    sysid : int
        Our MAVLink system id (component id is 1, the autopilot).
    home : (lat_deg, lon_deg, alt_m)
        Geodetic origin of the local NED frame.
    tlog : TlogWriter, path or None
        Where to log every message sent and received.
    signing_key : bytes or None
        32-byte MAVLink 2 signing key. With a key, links sign what they send and
        drop unsigned or wrongly signed packets that would change anything.
    gcs_sysid : int
        Initial SYSID_MYGCS (0: any system may send overrides).
    override_timeout_s : float
        Initial RC_OVERRIDE_TIME (s of simulation time, -1 never).
    rates_hz : dict, optional
        ``{message name or id: Hz}`` replacing default rates.
    """

    def __init__(self, params=None, *, fidelity: str = "averaged", stand: str = "free", seed: int = 0,
                 sysid: int = 1, home=DEFAULT_HOME, tlog=None, signing_key: bytes | None = None,
                 gcs_sysid: int = 0, override_timeout_s: float = 3.0, rates_hz: dict | None = None):
        from sitl.params import Params, load_params
        from sitl.simulator import Simulator

        params_path = params if isinstance(params, (str, os.PathLike)) else None
        if params is None or not isinstance(params, Params):
            params = load_params(params)
        if not 1 <= int(sysid) <= 255:
            raise ParamError(f"system id must be 1..255, got {sysid}")
        self.sim = Simulator(params, fidelity=fidelity, stand=stand, seed=seed)
        self.sysid = int(sysid)
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.home = tuple(float(h) for h in home)
        if not (-90 <= self.home[0] <= 90 and -180 <= self.home[1] <= 180 and all(map(math.isfinite, self.home))):
            raise ParamError(f"home must be lat -90..90, lon -180..180, alt finite; got {home}")
        self.step_us = int(round(self.sim.dt_s * 1e6))
        if abs(self.step_us - self.sim.dt_s * 1e6) > 1e-6:
            raise ParamError(f"physics step {self.sim.dt_s} s is not a whole number of microseconds")
        if 20_000 % self.step_us:
            log.warning("physics step %d us does not divide 20 ms: message intervals are rounded to whole "
                        "steps, so 50 Hz streams will run at %.2f Hz", self.step_us,
                        1e6 / (max(1, round(20_000 / self.step_us)) * self.step_us))
        self.time_us = 0
        self.scheduler = MessageScheduler(self.step_us, DEFAULT_RATES_HZ)
        for key, hz in (rates_hz or {}).items():
            msg_id = message_id(key)
            if not self.scheduler.known(msg_id):
                raise ParamError(f"message {key} is not one the vehicle can stream")
            self.scheduler.set_rate(msg_id, float(hz), 0)
        self._builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            M.MAVLINK_MSG_ID_RC_CHANNELS: self._rc_channels,
            M.MAVLINK_MSG_ID_HIGHRES_IMU: self._highres_imu,
            M.MAVLINK_MSG_ID_SCALED_IMU: self._scaled_imu,
            M.MAVLINK_MSG_ID_SIM_STATE: self._sim_state,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY: self._rotor_array,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            436: lambda: self.modes.current_mode_msg(),
            437: lambda: self.modes.monitor_msg(),
            PROTOCOL_VERSION_ID: cmds.md.ProtocolVersionMessage,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: self.missions.current_msg(),
        }
        self.modes = FlightModes(self)
        self.missions = Missions(self)
        self._log_mav = M.MAVLink(None, self.sysid, self.compid)
        if tlog is not None and not isinstance(tlog, TlogWriter):
            tlog = TlogWriter(tlog, protect=(params_path,))
        self.tlog: TlogWriter | None = tlog
        self.links: list = []
        self.signing_key = signing_key
        self.counters = {k: 0 for k in COUNTERS}
        self._reported = dict(self.counters)
        self.params = ParamTable(self.sim, self._vehicle_param_changed)
        for name, value in (("SYSID_MYGCS", gcs_sysid), ("RC_OVERRIDE_TIME", override_timeout_s)):
            reason = self.params.set(name, float(value))
            if reason:
                raise ParamError(reason)
        # RC input state: overridden PWM per channel 1..18 (None: released)
        self._override: list[int | None] = [None] * 19
        self._last_input_us: int | None = None
        self.failsafe = False
        self._cache_time = -1
        self._truth = None
        self._imu = None
        self._meas = None
        self._meas_next_us = 0
        self._status_budget = STATUSTEXT_PER_S
        self._status_budget_time = 0
        self.lockstep_grant_us = 0
        self.load_permille = 0
        self._status_id = 0
        self._log_budget = LOG_LINES_PER_S
        self._log_suppressed = 0
        self.gcs_seen: dict[tuple[int, int], str] = {}
        self.last_event = ""
        self._handlers = {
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
            self._handlers[mid] = self.missions.on_message
        self._apply_pwm()

    # ------------------------------------------------------------------ time
    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    def next_due_us(self) -> int:
        """Simulation time (us) of the next scheduled message (heartbeat at least each second)."""
        due = self.scheduler.next_due()
        if due is None:  # everything switched off: still advance on a 1 s grid
            due = (self.time_us // 1_000_000 + 1) * 1_000_000
        frame = self.modes.next_due_us()
        if frame is not None:
            due = min(due, frame)
        return max(due, self.time_us)

    def advance_to(self, t_us: int) -> None:
        """Step the physics to ``t_us`` (rounded up to a step), sending what falls due on the way."""
        while True:
            due = self.next_due_us()
            target = min(due, t_us)
            if target > self.time_us:
                self._step_to(target)
            if self.time_us >= due:
                self._tick()
            if self.time_us >= t_us:
                return

    def _step_to(self, target_us: int) -> None:
        n = -(-(target_us - self.time_us) // self.step_us)
        events = self.sim.step(n * self.sim.dt_s)
        # the vehicle keeps its own integer clock (a reset of the simulator does not move it)
        self.time_us += n * self.step_us
        for ev in events:
            self._on_sim_event(ev)

    def _tick(self) -> None:
        """Housekeeping and the messages due now."""
        self._check_override_timeout()
        if self.modes.stab is not None and self.time_us >= self.modes.next_us:
            self.modes.frame()
        if self.time_us - self._status_budget_time >= 1_000_000:
            self._status_budget = STATUSTEXT_PER_S
            self._status_budget_time = self.time_us
            self._log_budget = LOG_LINES_PER_S
            if self._log_suppressed:
                log.warning("t=%.2f s %d request log lines suppressed in the last second (flood?)", self.time_s,
                            self._log_suppressed)
                self._log_suppressed = 0
        due = self.scheduler.pop_due(self.time_us)
        if not due:
            return
        if not self._refresh_state():
            return
        for msg_id in due:
            self.broadcast(self._builders[msg_id]())
            if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
                self._report_counters()

    def _refresh_state(self) -> bool:
        """Cache truth and a tracker reading for this instant; False if they are unusable."""
        if self._cache_time == self.time_us:
            return True
        truth = self.sim.truth()
        # the tracker samples at sensors.rate_hz (50 Hz): between samples its last reading holds
        if self._meas is None or self.time_us >= self._meas_next_us:
            meas = self.sim.measure()
            period = max(self.step_us, int(round(1e6 / float(self.sim.params["sensors.rate_hz"]) / self.step_us))
                         * self.step_us)
            self._meas_next_us = (self.time_us // period + 1) * period
        else:
            meas = self._meas
        # one reduction over everything that goes out (a NaN or inf anywhere makes the sum non-finite)
        # (values large enough to overflow the sum count as a blow-up too)
        total = (float(truth.pos_I_m.sum() + truth.vel_I_m_s.sum() + truth.euler_rad.sum()
                       + truth.omega_B_rad_s.sum() + truth.accel_B_m_s2.sum() + meas.pos_I_m.sum()
                       + meas.euler_rad.sum())
                 + truth.theta_o_rad + truth.beta_c_rad + truth.beta_s_rad + truth.xi_rad + truth.beta_rad
                 + truth.thrust_N + truth.height_m)
        finite = math.isfinite(total)
        if not finite:
            self.counters["nonfinite"] += 1
            self.counters["blowups"] += 1
            armed = self.sim.armed
            self.sim.reset()          # the simulator's clock restarts; the vehicle's does not
            self._meas = None
            self.sim.armed = armed
            self._apply_pwm()
            self.statustext(M.MAV_SEVERITY_CRITICAL, "physics produced non-finite state; vehicle reset")
            log.error("non-finite simulator output at t=%.3f s: suppressed, simulator reset", self.time_s)
            return False
        self._truth, self._meas = truth, meas
        # one IMU reading per instant, shared by ATTITUDE's rates, HIGHRES_IMU and SCALED_IMU
        self._imu = self.sim.measure_imu(truth)
        self._cache_time = self.time_us
        return True

    def telemetry(self) -> Telemetry:
        """The current :class:`Telemetry` (what a pilot or scenario sees)."""
        self._refresh_state()
        return Telemetry(self.time_s, self._meas, self._truth, self.sim.armed, dict(self._pwm))

    # ------------------------------------------------------------------ output
    def _log(self, buf: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(TLOG_EPOCH_US + self.time_us, buf)

    def _log_msg(self, msg) -> None:
        if self.tlog is not None:
            buf = pack_v2(msg, self._log_mav)
            self._log_mav.seq = (self._log_mav.seq + 1) & 0xFF
            self.tlog.write(TLOG_EPOCH_US + self.time_us, buf)

    def broadcast(self, msg) -> None:
        """Send ``msg`` on every link that streams, and log it once."""
        self._log_msg(msg)
        for link in self.links:
            if link.streaming:
                link.send_msg(msg)

    def reply(self, link, msg) -> None:
        """Send ``msg`` on ``link`` only (None: headless, log only), and log it."""
        self._log_msg(msg)
        if link is not None:
            link.send_msg(msg)

    def statustext(self, severity: int, text: str) -> None:
        """Announce ``text`` (split into 50-char chunks) to every link, rate-limited."""
        if severity > M.MAV_SEVERITY_CRITICAL:     # emergencies, alerts, criticals always go out
            if self._status_budget <= 0:
                self.counters["statustext_suppressed"] += 1
                return
            self._status_budget -= 1
        self.last_event = text
        data = text.encode("utf-8", "replace")
        if len(data) <= 50:
            self.broadcast(M.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._status_id = self._status_id % 65535 + 1
        for i in range(0, len(data), 50):
            self.broadcast(M.MAVLink_statustext_message(severity, data[i:i + 50], self._status_id, i // 50))

    def _chatty(self, level: int, fmt: str, *args) -> None:
        """Log a per-request line, at most LOG_LINES_PER_S per second of simulation time."""
        if self._log_budget > 0:
            self._log_budget -= 1
            log.log(level, fmt, *args)
        else:
            self._log_suppressed += 1

    def _report_counters(self) -> None:
        for key, short in COUNTERS.items():
            v = self.counters[key]
            if v != self._reported[key] and key != "rx_packets":
                self._reported[key] = v
                self.broadcast(M.MAVLink_named_value_int_message(self.time_us // 1000, short.encode(),
                                                                  int(min(v, 2**31 - 1))))

    # ------------------------------------------------------------------ messages
    def _t_ms(self) -> int:
        return (self.time_us // 1000) & 0xFFFFFFFF

    def _geodetic(self, pos_I_m):
        lat0, lon0, alt0 = self.home
        lat, lon = (float(v) for v in geodetic_from_ned(pos_I_m[0], pos_I_m[1], lat0, lon0))
        return lat, lon, alt0 - pos_I_m[2]

    def _heartbeat(self):
        armed = self.sim.armed
        base = self.modes.base_mode_flags() | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        if armed and self.failsafe:
            state = M.MAV_STATE_CRITICAL
        else:
            state = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_GENERIC, base,
                                           self.modes.custom_mode(), state, 3)

    def _sys_status(self):
        s = M
        present = (s.MAV_SYS_STATUS_SENSOR_3D_GYRO | s.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | s.MAV_SYS_STATUS_SENSOR_VISION_POSITION | s.MAV_SYS_STATUS_AHRS
                   | s.MAV_SYS_STATUS_SENSOR_RC_RECEIVER | s.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | s.MAV_SYS_STATUS_PREARM_CHECK)
        enabled = present if self.sim.armed else present & ~s.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        # geofence: not present, but healthy (= not breached), as ArduPilot reports it, so that
        # ground stations that watch the bit (MAVProxy's fence module) do not announce a breach
        health = present | s.MAV_SYS_STATUS_GEOFENCE
        if self.failsafe or self._last_input_us is None:
            health &= ~s.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        hostile = sum(v for k, v in self.counters.items() if k not in ("rx_packets", "blowups", "tx_dropped"))
        return M.MAVLink_sys_status_message(present, enabled, health, int(_clamp(self.load_permille, 0, 1000)),
                                            0, -1, -1, 0, int(min(hostile, UINT16_MAX)), 0, 0, 0, 0)

    def _system_time(self):
        return M.MAVLink_system_time_message(UNIX_EPOCH_US + self.time_us, self._t_ms())

    def _attitude(self):
        e, w = self._meas.euler_rad, self._imu.omega_B_rad_s
        return M.MAVLink_attitude_message(self._t_ms(), e[0], e[1], e[2], w[0], w[1], w[2])

    def _attitude_quaternion(self):
        from sitl.simulator import quat_from_euler

        q = quat_from_euler(*self._meas.euler_rad)
        w = self._imu.omega_B_rad_s
        return M.MAVLink_attitude_quaternion_message(self._t_ms(), q[0], q[1], q[2], q[3], w[0], w[1], w[2],
                                                     [0.0, 0.0, 0.0, 0.0])

    def _local_position_ned(self):
        p, v = self._meas.pos_I_m, self._truth.vel_I_m_s
        return M.MAVLink_local_position_ned_message(self._t_ms(), p[0], p[1], p[2], v[0], v[1], v[2])

    def _global_position_int(self):
        p, v = self._meas.pos_I_m, self._truth.vel_I_m_s
        lat, lon, alt = self._geodetic(p)
        hdg = int(round(math.degrees(self._meas.euler_rad[2]) * 100)) % 36000
        return M.MAVLink_global_position_int_message(
            self._t_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            int(round(-p[2] * 1000)), _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), hdg)

    def _rc_channels(self):
        pwm = self.pwm_in_use()
        n = max(pwm)
        chans = [pwm.get(c, UINT16_MAX) for c in range(1, 19)]
        return M.MAVLink_rc_channels_message(self._t_ms(), n, *chans, 255)

    def _highres_imu(self):
        a, w = self._imu.accel_B_m_s2, self._imu.omega_B_rad_s
        alt = self.home[2] - self._truth.pos_I_m[2]
        press_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        fields = 0x3F | (1 << 9) | (1 << 11) | (1 << 12)
        return M.MAVLink_highres_imu_message(self.time_us, a[0], a[1], a[2], w[0], w[1], w[2], 0.0, 0.0, 0.0,
                                             press_hpa, 0.0, alt, 15.0, fields, 0)

    def _scaled_imu(self):
        a, w = self._imu.accel_B_m_s2, self._imu.omega_B_rad_s
        mg = [_i16(x / 9.80665 * 1000) for x in a]
        mrad = [_i16(x * 1000) for x in w]
        return M.MAVLink_scaled_imu_message(self._t_ms(), *mg, *mrad, 0, 0, 0, 0)

    def _sim_state(self):
        t = self._truth
        q, e, a, w, v = t.quat_IB, t.euler_rad, t.accel_B_m_s2, t.omega_B_rad_s, t.vel_I_m_s
        lat, lon, alt = self._geodetic(t.pos_I_m)
        prm = self.sim.params
        return M.MAVLink_sim_state_message(
            q[0], q[1], q[2], q[3], e[0], e[1], e[2], a[0], a[1], a[2], w[0], w[1], w[2],
            lat, lon, alt, prm["sensors.position_noise_m"], prm["sensors.position_noise_m"],
            v[0], v[1], v[2], int(round(lat * 1e7)), int(round(lon * 1e7)))

    def _extended_sys_state(self):
        if self.modes.stab is not None and self.modes.active:
            landed = self.modes.landed_state
        else:
            landed = M.MAV_LANDED_STATE_ON_GROUND if self._truth.landed else M.MAV_LANDED_STATE_IN_AIR
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def _rotor_array(self):
        t = self._truth
        c = self.sim.commands()
        vals = [t.theta_o_rad, t.beta_c_rad, t.beta_s_rad, t.xi_rad, t.beta_rad, t.thrust_N,
                c["delta_phi_m"], c["delta_theta_m"], c["delta_o_deg"], c["delta_psi_deg"], t.height_m]
        data = [float(x) for x in vals] + [0.0] * (58 - len(vals))
        return M.MAVLink_debug_float_array_message(self.time_us, b"ROTOR", ROTOR_ARRAY_ID, data)

    def _home_position(self):
        lat, lon, alt = self.home
        return M.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                               0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.time_us)

    def _autopilot_version(self):
        from importlib.metadata import PackageNotFoundError, version

        try:
            parts = [int(p) for p in version("heli-sitl").split(".")[:3]]
        except (PackageNotFoundError, ValueError):
            parts = [0, 0, 0]
        parts += [0] * (3 - len(parts))
        sw = (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
        caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        uid = int.from_bytes(hashlib.sha256(b"heli-sitl %d" % self.sysid).digest()[:8], "little")
        return M.MAVLink_autopilot_version_message(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid,
                                                   [0] * 18)

    # ------------------------------------------------------------------ input state
    def _axis_channels(self) -> dict:
        return channel_map(self.sim.params)

    def _failsafe_pwm(self) -> dict:
        ch = self._axis_channels()
        coll = round(stick_to_pwm(self.params.values["FS_COLLECTIVE"], centred=False))
        out = {c: 1500 for c in range(1, 9)}
        out[ch["roll"]] = out[ch["pitch"]] = out[ch["yaw"]] = 1500
        out[ch["collective"]] = coll
        return out

    def pwm_in_use(self) -> dict:
        """``{channel: us}`` the vehicle flies with: overrides where given, failsafe values elsewhere.

        The dict is the vehicle's own (updated on every input); do not modify it.
        """
        return self._pwm

    def _apply_pwm(self) -> None:
        pwm = self._failsafe_pwm()
        for c in range(1, 19):
            v = self._override[c]
            if v is not None:
                pwm[c] = v
        self._pwm = pwm
        if not self.modes.active:
            self.sim.set_pwm({c: pwm[c] for c in self._axis_channels().values()})

    def _check_override_timeout(self) -> None:
        timeout = self.params.values["RC_OVERRIDE_TIME"]
        if self._last_input_us is None or self.failsafe or timeout < 0:
            return
        if self.time_us - self._last_input_us > timeout * 1e6:
            self.failsafe = True
            self._override = [None] * 19
            if self.modes.on_rc_lost():
                text = f"RC override timeout ({timeout:g} s): failsafe, mode {self.modes.mode.name}"
                log.warning("t=%.2f s %s", self.time_s, text)
                self.statustext(M.MAV_SEVERITY_CRITICAL, text)
                self._apply_pwm()
                return
            self._apply_pwm()
            coll = self.params.values["FS_COLLECTIVE"]
            text = f"RC override timeout ({timeout:g} s): failsafe, cyclic/yaw centred, collective {coll:.2f}"
            log.warning("t=%.2f s %s", self.time_s, text)
            self.statustext(M.MAV_SEVERITY_CRITICAL, text)

    def _input_received(self) -> None:
        self._last_input_us = self.time_us
        if self.failsafe:
            self.failsafe = False
            log.info("t=%.2f s RC override regained", self.time_s)
            self.statustext(M.MAV_SEVERITY_NOTICE, "RC override regained")

    def _vehicle_param_changed(self, name: str, value: float) -> None:
        if name.startswith("SIM_DIST_"):
            v = self.params.values
            self.sim.set_disturbance(moment_B_Nm=(v["SIM_DIST_MX"], v["SIM_DIST_MY"], v["SIM_DIST_MZ"]),
                                     force_B_N=(v["SIM_DIST_FX"], v["SIM_DIST_FY"], v["SIM_DIST_FZ"]))
        elif name == "FS_COLLECTIVE":
            self._apply_pwm()

    def _on_sim_event(self, ev) -> None:
        sev = {"liftoff": M.MAV_SEVERITY_INFO, "touchdown": M.MAV_SEVERITY_INFO,
               "hard_landing": M.MAV_SEVERITY_WARNING, "blowup": M.MAV_SEVERITY_CRITICAL}.get(ev.kind,
                                                                                            M.MAV_SEVERITY_INFO)
        if ev.kind == "blowup":
            self.counters["blowups"] += 1
            self._meas = None
            self._apply_pwm()
            log.error("t=%.3f s %s", ev.time_s, ev.text)
        else:
            log.info("t=%.3f s %s", ev.time_s, ev.text)
        self.statustext(sev, ev.text)

    # ------------------------------------------------------------------ receiving
    def receive(self, link, data: bytes, datagram: bool = True) -> int:
        """Parse bytes that arrived on ``link`` and handle each packet; returns packets handled.

        With ``datagram`` (UDP) a packet cut off at the end of the datagram is
        counted as truncated and dropped, so it cannot swallow the next one.
        """
        mav = link.mav
        try:
            msgs = mav.parse_buffer(data) or ()
        except Exception:  # noqa: BLE001 - the parser must never take the vehicle down
            self.counters["parser_errors"] += 1
            _reset_parser(mav)
            return 0
        handled = 0
        for m in msgs:
            if self._classify_and_handle(link, m):
                handled += 1
        if datagram and mav.buf_len() > 0:
            self.counters["truncated"] += 1
            _reset_parser(mav)
        return handled

    def _classify_and_handle(self, link, m) -> bool:
        if isinstance(m, M.MAVLink_bad_data):
            reason = str(getattr(m, "reason", ""))
            if "CRC" in reason:
                self.counters["bad_crc"] += 1
            elif "prefix" in reason:
                self.counters["bad_bytes"] += 1
            else:
                self.counters["malformed"] += 1
            return False
        if isinstance(m, M.MAVLink_unknown):
            self.counters["unknown_id"] += 1
            return False
        try:
            self.counters["rx_packets"] += 1
            if self.tlog is not None:
                self._log(bytes(m.get_msgbuf()))
            if self.signing_key is not None and not m._signed:
                if m._header.incompat_flags & 0x01:
                    self.counters["bad_signature"] += 1
                    return False
                if m.get_msgId() not in UNSIGNED_OK:
                    self.counters["unsigned"] += 1
                    return False
            self.handle(m, link)
        except Exception:  # noqa: BLE001
            self.counters["parser_errors"] += 1
            log.exception("error handling %s from %s", m.get_type(), getattr(link, "name", link))
            return False
        return True

    def handle(self, msg, link=None) -> None:
        """Act on one decoded message (``link`` None: injected by the headless driver)."""
        handler = self._handlers.get(msg.get_msgId())
        if handler is not None:
            handler(msg, link)

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.sysid):
            return False
        return target_component is None or target_component in (0, self.compid)

    def _on_heartbeat(self, msg, link) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        if key not in self.gcs_seen and len(self.gcs_seen) < MAX_SYSTEMS_LOGGED:
            name = getattr(link, "name", "headless")
            self.gcs_seen[key] = name
            log.info("t=%.2f s system %d/%d (type %d) connected on %s", self.time_s, key[0], key[1], msg.type, name)

    def _gcs_allowed(self, msg) -> bool:
        want = int(self.params.values["SYSID_MYGCS"])
        if want and msg.get_srcSystem() != want:
            self.counters["gcs_denied"] += 1
            return False
        return True

    def _on_rc_override(self, msg, link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return
        if not self._gcs_allowed(msg):
            return
        changed = False
        bad = 0
        for ch in range(1, 19):
            v = getattr(msg, f"chan{ch}_raw")
            if ch <= 8:
                if v == UINT16_MAX:
                    continue           # ignore this field
                if v == 0:
                    if self._override[ch] is not None:
                        self._override[ch] = None   # release to the (failsafe) default
                        changed = True
                    continue
            else:
                if v in (0, UINT16_MAX):
                    continue
                if v == UINT16_MAX - 1:
                    if self._override[ch] is not None:
                        self._override[ch] = None
                        changed = True
                    continue
            if not PWM_VALID_US[0] <= v <= PWM_VALID_US[1]:
                bad += 1
                if not PWM_CLAMP_US[0] <= v <= PWM_CLAMP_US[1]:
                    continue           # far out of range: ignored
                v = _clamp(v, *PWM_VALID_US)
            if self._override[ch] != v:
                self._override[ch] = int(v)
                changed = True
        if bad:
            self.counters["pwm_out_of_range"] += 1
        self._input_received()
        if changed:
            self._apply_pwm()

    def _on_manual_control(self, msg, link) -> None:
        if msg.target not in (0, self.sysid):
            self.counters["other_target"] += 1
            return
        if not self._gcs_allowed(msg):
            return
        from sitl.sticks import sticks_to_pwm

        ch = self._axis_channels()
        out_of_range = False
        updates = {}
        for axis, raw, lo, hi in (("pitch", msg.x, -1000, 1000), ("roll", msg.y, -1000, 1000),
                                  ("collective", msg.z, -1000, 1000), ("yaw", msg.r, -1000, 1000)):
            if raw == INT16_MAX:
                if self._override[ch[axis]] is not None:
                    updates[axis] = None
                continue
            if not lo <= raw <= hi:
                out_of_range = True
                raw = _clamp(raw, lo, hi)
            if axis == "pitch":
                value = -raw / 1000.0      # x > 0 is stick forward = nose down = pitch stick negative
            elif axis == "collective":
                value = max(raw, 0) / 1000.0
            else:
                value = raw / 1000.0
            updates[axis] = value
        if out_of_range:
            self.counters["manual_out_of_range"] += 1
        sticks = {a: v for a, v in updates.items() if v is not None}
        pwm = sticks_to_pwm({**{"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0}, **sticks},
                            self.sim.params)
        for axis, v in updates.items():
            self._override[ch[axis]] = None if v is None else int(round(pwm[ch[axis]]))
        self._input_received()
        self._apply_pwm()

    # commands ---------------------------------------------------------------
    def set_armed(self, arm: bool, why: str = "") -> None:
        """Arm or disarm (announced and logged if it changes anything)."""
        if self.sim.armed == arm:
            return
        self.sim.armed = arm
        log.info("t=%.2f s %s %s", self.time_s, "ARMED" if arm else "DISARMED", why)
        self.statustext(M.MAV_SEVERITY_INFO, "Armed" if arm else f"Disarmed{' (' + why + ')' if why == 'landed' else ''}")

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
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return
        if not self._gcs_allowed(msg):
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
        result = M.MAV_RESULT_UNSUPPORTED
        after = None
        # the parameters each command reads must be finite (unused ones may be NaN, as MAVSDK sends them)
        needed = {M.MAV_CMD_SET_MESSAGE_INTERVAL: 2, M.MAV_CMD_REQUEST_MESSAGE: 1, M.MAV_CMD_GET_MESSAGE_INTERVAL: 1}
        detail = ""
        replies = []
        if cmd in needed and not all(math.isfinite(x) for x in p[:needed[cmd]]):
            self.counters["nonfinite"] += 1
            result = M.MAV_RESULT_DENIED
        elif cmd in cmds.COMMANDS:
            result, detail, replies = cmds.COMMANDS[cmd](self, p, msg)
            if result not in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS) and detail:
                self.statustext(M.MAV_SEVERITY_WARNING, f"{name.replace('MAV_CMD_', '')} refused: {detail}")
            detail = f" ({detail})" if detail else ""
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = int(p[0]), int(p[1])
            detail = f" (message {msg_id}, {interval} us)"
            if self.scheduler.known(msg_id) and msg_id in self._builders and interval >= -1:
                self.scheduler.set_interval_us(msg_id, interval, self.time_us)
                result = M.MAV_RESULT_ACCEPTED
            else:
                result = M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0])
            if self.scheduler.known(msg_id):
                result = M.MAV_RESULT_ACCEPTED
                after = M.MAVLink_message_interval_message(msg_id, self.scheduler.get_interval_us(msg_id))
            else:
                result = M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0])
            detail = f" (message {msg_id})"
            if msg_id == 435:              # AVAILABLE_MODES: param2 = mode index (1..n), 0 all
                index = int(p[1]) if math.isfinite(p[1]) else -1
                replies = self.modes.available_modes_msgs(index) if index >= 0 else []
                result = M.MAV_RESULT_ACCEPTED if replies else M.MAV_RESULT_DENIED
            elif msg_id in self._builders and self._refresh_state():
                result = M.MAV_RESULT_ACCEPTED
                after = self._builders[msg_id]()
            else:
                result = M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = M.MAV_RESULT_ACCEPTED
            after = self._autopilot_version()
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            result = M.MAV_RESULT_ACCEPTED
            after = self._home_position()
        self._chatty(logging.INFO, "t=%.2f s command %s%s from %s: %s", self.time_s, name, detail, who,
                 M.enums["MAV_RESULT"][result].name if result in M.enums["MAV_RESULT"] else result)
        self._ack(link, msg, cmd, result)
        if after is not None:
            self.reply(link, after)
        for r in replies:
            self.reply(link, r)

    # parameters ---------------------------------------------------------------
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

    # the extended parameter protocol (PARAM_EXT_*): the one where a refusal has an answer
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

    # missions, ftp, ping, timesync, lockstep ---------------------------------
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

    # ------------------------------------------------------------------ misc
    def status_line(self, peers: int = 0) -> str:
        t = self._truth
        pwm = self.pwm_in_use()
        ch = self._axis_channels()
        att = "" if t is None else (f" att r{math.degrees(t.euler_rad[0]):+6.1f} p{math.degrees(t.euler_rad[1]):+6.1f}"
                                    f" y{math.degrees(t.euler_rad[2]):+6.1f} h{t.height_m:5.2f}m")
        return (f"t={self.time_s:8.2f}s {'ARMED   ' if self.sim.armed else 'disarmed'}"
                f"{' FAILSAFE' if self.failsafe else ''} peers={peers}"
                f" rc r{pwm[ch['roll']]} p{pwm[ch['pitch']]} c{pwm[ch['collective']]} y{pwm[ch['yaw']]}{att}")

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()


def message_id(key) -> int:
    """Message id from an id or a name such as ``"ATTITUDE"``."""
    if isinstance(key, int):
        return key
    s = str(key).strip().upper()
    if s.isdigit():
        return int(s)
    v = getattr(M, f"MAVLINK_MSG_ID_{s}", None)
    if v is None:
        raise ParamError(f"unknown MAVLink message {key!r}")
    return int(v)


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


def _reset_parser(mav) -> None:
    """Drop whatever partial packet the pymavlink parser holds."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = M.HEADER_LEN_V1 + 2
