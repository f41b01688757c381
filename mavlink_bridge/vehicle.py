"""The MAVLink vehicle: a simulator, its clock and message schedule, and its output.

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

The class is assembled from one part per job: this file holds the clock, the
state cache, sending and logging, parsing and signing; the message builders
are :mod:`mavlink_bridge.telemetry`, RC input and the failsafe
:mod:`mavlink_bridge.rc_input`, the handlers of received messages (dispatch
tables by message id and command number) :mod:`mavlink_bridge.protocol`.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.battery import Pack, electrical_power_w
from mavlink_bridge.framing import pack_v2
from mavlink_bridge.missions import Missions
from mavlink_bridge.modes import FlightModes
from mavlink_bridge.params import ParamTable
from mavlink_bridge.protocol import ProtocolHandlers
from mavlink_bridge.rc_input import RcInput
from mavlink_bridge.scheduler import MessageScheduler
from mavlink_bridge.telemetry import DEFAULT_RATES_HZ, UINT16_MAX, TelemetryBuilders  # noqa: F401 (UINT16_MAX: API)
from mavlink_bridge.tlog import TLOG_EPOCH_US, TlogWriter
from sitl.errors import ParamError
from sitl.layout import X_OMR, X_QM
from sitl.params import Params, load_params
from sitl.sensors import FRAME_US

log = logging.getLogger("heli_sitl.vehicle")

M = mavlink2

#: Where the vehicle is at simulation start unless told otherwise: the
#: University of Michigan, Ann Arbor (where Kim and Tilbury flew), lat, lon deg, alt m AMSL.
DEFAULT_HOME = (42.2936, -83.7166, 256.0)

#: Messages accepted without a signature when signing is on (they change nothing).
UNSIGNED_OK = frozenset({
    M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_PING, M.MAVLINK_MSG_ID_TIMESYNC,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_RADIO_STATUS,
    M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM, M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,
    M.MAVLINK_MSG_ID_PARAM_EXT_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_EXT_REQUEST_READ,
})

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


class Vehicle(TelemetryBuilders, RcInput, ProtocolHandlers):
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
        from sitl.simulator import Simulator  # start-up time: numba, scipy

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
        if FRAME_US % self.step_us:
            log.warning("physics step %d us does not divide 20 ms: message intervals are rounded to whole "
                        "steps, so 50 Hz streams will run at %.2f Hz", self.step_us,
                        1e6 / (max(1, round(FRAME_US / self.step_us)) * self.step_us))
        self.time_us = 0
        self.scheduler = MessageScheduler(self.step_us, DEFAULT_RATES_HZ)
        for key, hz in (rates_hz or {}).items():
            msg_id = message_id(key)
            if not self.scheduler.known(msg_id):
                raise ParamError(f"message {key} is not one the vehicle can stream")
            self.scheduler.set_rate(msg_id, float(hz), 0)
        self._builders = self._builder_table()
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
        self._log_seen: set = set()
        self.gcs_seen: dict[tuple[int, int], str] = {}
        self.last_event = ""
        self._handlers = self._handler_table()
        self.battery = self._new_pack()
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

    def _new_pack(self):
        cap = self.params.values["BATT_CAPACITY"]
        return Pack(cap) if cap > 0 else None

    def _step_to(self, target_us: int) -> None:
        n = -(-(target_us - self.time_us) // self.step_us)
        if self.battery is not None:          # the pack delivers the power of the interval's start
            x = self.sim.state
            self.battery.draw(electrical_power_w(float(x[X_QM]), float(x[X_OMR]), self.sim.armed),
                              n * self.sim.dt_s)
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
            self._log_seen.clear()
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
            msg = self._builders[msg_id]()
            if msg is not None:                # None: nothing to say (BATTERY_STATUS without a pack)
                self.broadcast(msg)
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
        """The current :class:`Telemetry` (what a pilot or scenario sees): positions as the vehicle reports
        them (LOCAL_POSITION_NED, SIM_STATE; :meth:`ground_offset_m`), so that a headless provider sees what a
        client on the wire sees."""
        self._refresh_state()
        meas, truth = self._meas, self._truth
        dz = self.ground_offset_m()
        if dz:
            meas = replace(meas, pos_I_m=meas.pos_I_m + (0.0, 0.0, dz))
            truth = replace(truth, pos_I_m=truth.pos_I_m + (0.0, 0.0, dz))
        return Telemetry(self.time_s, meas, truth, self.sim.armed, dict(self._pwm))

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
        """Log a per-request line: once a second of simulation time for each distinct line, at most
        LOG_LINES_PER_S lines a second in all.

        ``args[0]`` is the time stamp; the line's identity is ``fmt`` with the other arguments, so a
        client that repeats one request (a PARAM_REQUEST_LIST flood) is logged once a second and the
        repeats are counted into the per-second "suppressed" line.
        """
        key = (fmt, args[1:])
        if self._log_budget > 0 and key not in self._log_seen:
            self._log_budget -= 1
            self._log_seen.add(key)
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

    def _vehicle_param_changed(self, name: str, value: float) -> None:
        if name.startswith("SIM_DIST_"):
            v = self.params.values
            self.sim.set_disturbance(moment_B_Nm=(v["SIM_DIST_MX"], v["SIM_DIST_MY"], v["SIM_DIST_MZ"]),
                                     force_B_N=(v["SIM_DIST_FX"], v["SIM_DIST_FY"], v["SIM_DIST_FZ"]))
        elif name == "FS_COLLECTIVE":
            self._apply_pwm()
        elif name == "BATT_CAPACITY":
            self.battery = self._new_pack()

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

    # ------------------------------------------------------------------ state
    def set_armed(self, arm: bool, why: str = "") -> None:
        """Arm or disarm (announced and logged if it changes anything)."""
        if self.sim.armed == arm:
            return
        self.sim.armed = arm
        log.info("t=%.2f s %s %s", self.time_s, "ARMED" if arm else "DISARMED", why)
        self.statustext(M.MAV_SEVERITY_INFO,
                        "Armed" if arm else f"Disarmed{' (' + why + ')' if why == 'landed' else ''}")

    # the extended parameter protocol (PARAM_EXT_*): the one where a refusal has an answer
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


def _reset_parser(mav) -> None:
    """Drop whatever partial packet the pymavlink parser holds."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = M.HEADER_LEN_V1 + 2
