"""Flight modes and the onboard stabiliser: what the vehicle flies when the sticks do not.

The vehicle starts in MANUAL, where the sticks go straight to the swashplate
(as always). Every other mode flies the virtual pilot's LQG
(:class:`control.stabiliser.Stabiliser`, designed on the model's linearisation about
hover) towards a :class:`control.stabiliser.Setpoint` that the mode makes, once per
50 Hz tracker reading:

========== =============================================================
MANUAL     sticks -> swashplate, no controller
STABILIZE  roll/pitch sticks -> attitude (+-20 deg), yaw stick -> yaw rate
           (+-90 deg/s), collective stick direct
ALT_HOLD   as STABILIZE, collective stick -> climb rate (+-1 m/s, centre holds)
POSITION   roll/pitch sticks -> velocity (+-2 m/s), centred sticks hold position
GUIDED     SET_POSITION_TARGET_LOCAL_NED (position, velocity or both),
           SET_ATTITUDE_TARGET, DO_REPOSITION; holds where it is otherwise
HOLD       holds the position where it was entered
TAKEOFF    spool-up, climb at TKO_SPEED to the take-off height, then HOLD
           (GUIDED if the take-off was commanded in GUIDED)
AUTO       flies the uploaded mission (:mod:`mavlink_bridge.missions`)
RTL        climb to RTL_ALT if lower, fly home, LAND
LAND       descend at LAND_SPEED, disarm on touchdown, back to MANUAL
========== =============================================================

Encoding on the wire (see docs/vehicle.md, "Flight modes", for the trade-off):
HEARTBEAT.custom_mode carries the PX4 encoding (main mode << 16 | sub mode << 24)
with MAV_AUTOPILOT_GENERIC, because MAVSDK decodes every non-ArduPilot
autopilot's custom mode as PX4's; DO_SET_MODE and SET_MODE accept that encoding,
and, below 65536, ArduCopter's mode numbers, which is what MAVProxy sends for a
helicopter that is not PX4 (``mode STABILIZE`` -> 0, ``mode GUIDED`` -> 4, ...).
The standard-modes microservice (AVAILABLE_MODES, CURRENT_MODE,
AVAILABLE_MODES_MONITOR) names the modes for ground stations that read it.

Without RC input (none received yet, or timed out) the sticks of the assisted
modes count as centred. RC loss in MANUAL, STABILIZE, ALT_HOLD or POSITION
switches to LAND (parameter FS_ACTION 1, the default) or keeps the old
behaviour, sticks centred and collective FS_COLLECTIVE (FS_ACTION 0).
"""

from __future__ import annotations

import logging
import math
import struct
import threading
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as M
from pymavlink.dialects.v20 import development as D

from sitl.sensors import FRAME_US

log = logging.getLogger("heli_sitl.modes")

PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO, PX4_OFFBOARD, PX4_STABILIZED = 1, 2, 3, 4, 6, 7
PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND = 2, 3, 4, 5, 6


def px4_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode: main mode in byte 2, sub mode in byte 3."""
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Mode:
    """One flight mode as advertised (AVAILABLE_MODES) and accepted (DO_SET_MODE)."""

    name: str
    custom_mode: int                 # PX4 encoding, sent in HEARTBEAT and CURRENT_MODE
    ardupilot: tuple = ()           # ArduCopter mode numbers accepted as aliases (MAVProxy)
    standard: int = 0                # MAV_STANDARD_MODE
    assisted: bool = False           # flown from the sticks (RC loss -> failsafe)
    selectable: bool = True          # a user may select it (LAND etc. too)


MODES: tuple[Mode, ...] = (
    Mode("MANUAL", px4_mode(PX4_MANUAL), assisted=True),
    Mode("STABILIZE", px4_mode(PX4_STABILIZED), (0,), assisted=True),
    Mode("ALT_HOLD", px4_mode(PX4_ALTCTL), (2,), 4, assisted=True),
    Mode("POSITION", px4_mode(PX4_POSCTL), (8, 16), 1, assisted=True),
    Mode("GUIDED", px4_mode(PX4_OFFBOARD), (4,)),
    Mode("HOLD", px4_mode(PX4_AUTO, PX4_AUTO_LOITER), (5, 17)),
    Mode("TAKEOFF", px4_mode(PX4_AUTO, PX4_AUTO_TAKEOFF), (), 8),
    Mode("AUTO", px4_mode(PX4_AUTO, PX4_AUTO_MISSION), (3,), 6),
    Mode("RTL", px4_mode(PX4_AUTO, PX4_AUTO_RTL), (6,), 5),
    Mode("LAND", px4_mode(PX4_AUTO, PX4_AUTO_LAND), (9,), 7),
)
BY_NAME = {m.name: m for m in MODES}
BY_CUSTOM = {m.custom_mode: m for m in MODES}
BY_ARDUPILOT = {n: m for m in MODES for n in m.ardupilot}

#: The map a pymavlink user can put in ~/.pymavlink/custom_mode_map.json so that
#: MAVProxy lists exactly these modes and shows their names (docs/vehicle.md). It replaces the
#: helicopter table for every vehicle; :mod:`mavlink_bridge.mavproxy_modes` does it for ours alone.
PYMAVLINK_MODE_MAP = {str(M.MAV_TYPE_HELICOPTER): {str(m.custom_mode): m.name for m in MODES}}

#: Stick scaling of the assisted modes.
MAX_ANGLE_RAD = math.radians(20.0)
MAX_YAW_RATE_RAD_S = math.radians(90.0)
MAX_CLIMB_M_S = 1.0
MAX_SPEED_M_S = 2.0
STICK_DEADBAND = 0.05
#: Set points move at most this fast (m/s) and this far ahead of the estimate (m).
GUIDED_SPEED_M_S = 0.7
SET_POINT_ACCEL_M_S2 = 0.4
MAX_LEAD_M = 1.5
#: Skids down and vertical speed below 0.1 m/s this long -> landed.
LANDED_HOLD_S = 1.0
#: Largest height a take-off or set point may ask for, m above home.
MAX_HEIGHT_M = 100.0
#: The modes' control period: one 50 Hz tracker frame.
CONTROL_PERIOD_US = FRAME_US

#: MAVLink protocol version message (id 300, not in pymavlink's dialects): fields and CRC extra.
PROTOCOL_VERSION_ID = 300
PROTOCOL_VERSION_CRC = 217


class ProtocolVersionMessage(M.MAVLink_message):
    """PROTOCOL_VERSION (300): version 200 (MAVLink 2), min 100, max 200, no hashes."""

    id = PROTOCOL_VERSION_ID
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = PROTOCOL_VERSION_CRC
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version=200, min_version=100, max_version=200, spec_version_hash=b"\0" * 8,
                 library_version_hash=b"\0" * 8):
        M.MAVLink_message.__init__(self, PROTOCOL_VERSION_ID, "PROTOCOL_VERSION")
        self._fieldnames = self.fieldnames
        self._instance_field, self._instance_offset = None, -1
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash, self.library_version_hash = list(spec_version_hash), list(library_version_hash)

    def pack(self, mav, force_mavlink1=False):
        return self._pack(mav, self.crc_extra, self.unpacker.pack(self.version, self.min_version, self.max_version,
                                                                  *self.spec_version_hash, *self.library_version_hash),
                          force_mavlink1=force_mavlink1)


def _dead(v: float) -> float:
    """Stick with a centre dead band, rescaled to -1..1."""
    if abs(v) <= STICK_DEADBAND:
        return 0.0
    return math.copysign((abs(v) - STICK_DEADBAND) / (1.0 - STICK_DEADBAND), v)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class FlightModes:
    """The mode state machine and the onboard stabiliser of one :class:`~mavlink_bridge.vehicle.Vehicle`.

    The vehicle calls :meth:`frame` on the 50 Hz control grid; in MANUAL it
    only feeds the stabiliser's filter. Commands arrive through :data:`COMMANDS`
    (a dispatch table), set points through :meth:`on_position_target` and
    :meth:`on_attitude_target`.
    """

    def __init__(self, vehicle):
        from control.stabiliser import Setpoint  # start-up time: numba, scipy

        self.v = vehicle
        self._design_lock = threading.Lock()
        self.mode = BY_NAME["MANUAL"]
        self.stab = None               # control.stabiliser.Stabiliser once designed
        self.sp = Setpoint()
        self.next_us = 0
        self.after_takeoff = "HOLD"
        self.takeoff_height_m = 0.0
        self.spool_t_s = None
        self._still_since = None
        self._target = None            # GUIDED/HOLD/RTL/AUTO: (pos_ned goal, speed m/s)
        self._v_ref = 0.0              # speed of the set point along its straight line, m/s
        self._vel_cmd = None           # GUIDED velocity set point (NED m/s), with its time
        self._att_cmd = None           # GUIDED attitude set point (roll, pitch, yaw, thrust or None)
        self._rtl_phase = ""
        self.seq = 0                   # AVAILABLE_MODES_MONITOR.seq: changes if the list changes (never)
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND

    # ------------------------------------------------------------------ design
    def prepare(self) -> None:
        """Design the stabiliser now (about 3 s: trim and linearisation), if not done yet."""
        if self.stab is not None:
            return
        with self._design_lock:
            if self.stab is not None:
                return
            from control.design import design, hover_model  # start-up time: numba, scipy
            from control.pilot import FlightPlan  # start-up time: numba, scipy
            from control.stabiliser import Stabiliser  # start-up time: numba, scipy

            p = self.v.sim.params
            model = hover_model(p)
            d = design(model, dt_s=CONTROL_PERIOD_US * 1e-6, delay_frames=1)
            stab = Stabiliser(d, FlightPlan())
            self.next_us = 0
            self.stab = stab
        log.info("onboard stabiliser designed (%d states, slowest pole %.2f s)", len(model.state_names),
                 d.summary()["slowest_closed_loop_time_constant_s"])

    def _ground_origin(self):
        t = self.v._truth
        meas = self.v._meas
        z0 = -float(self.v.sim.params["ground.cg_height_landed_m"])
        return np.array([meas.pos_I_m[0], meas.pos_I_m[1], z0]) if t is not None and not t.landed else None

    # ------------------------------------------------------------------ state
    @property
    def active(self) -> bool:
        """True when the controller flies (any mode but MANUAL)."""
        return self.mode.name != "MANUAL"

    def custom_mode(self) -> int:
        return self.mode.custom_mode

    def base_mode_flags(self) -> int:
        f = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode.assisted:
            f |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode.name != "MANUAL":
            f |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode.name in ("GUIDED", "HOLD", "TAKEOFF", "AUTO", "RTL", "LAND"):
            f |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode.name == "AUTO":
            f |= M.MAV_MODE_FLAG_AUTO_ENABLED
        return f

    def current_mode_msg(self):
        return D.MAVLink_current_mode_message(self.mode.standard, self.mode.custom_mode, self.mode.custom_mode)

    def available_modes_msgs(self, index: int = 0) -> list:
        """AVAILABLE_MODES for ``index`` (1-based; 0: all)."""
        out = []
        for i, m in enumerate(MODES, 1):
            if index in (0, i):
                props = 0 if m.selectable else M.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE if hasattr(
                    M, "MAV_MODE_PROPERTY_NOT_USER_SELECTABLE") else 2
                out.append(D.MAVLink_available_modes_message(len(MODES), i, m.standard, m.custom_mode, props,
                                                             m.name.encode()))
        return out

    def monitor_msg(self):
        return D.MAVLink_available_modes_monitor_message(self.seq)

    # ------------------------------------------------------------------ switching
    def resolve(self, base_mode: int, custom_mode: int, custom_sub: int = 0, px4_numbers: bool = False) -> Mode | None:
        """The mode a DO_SET_MODE / SET_MODE asks for (None: no such mode).

        ``custom_mode`` >= 65536 is the PX4 encoding as HEARTBEAT carries it. A
        smaller one is a PX4 main mode (with ``custom_sub``) if ``px4_numbers``
        (MAVSDK: the unused params 4-7 are NaN) or ``custom_sub`` is not 0, and an
        ArduCopter mode number otherwise (MAVProxy: ``mode GUIDED`` sends 4).
        """
        if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return BY_NAME["MANUAL"] if base_mode & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED and not (
                base_mode & (M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
                             | M.MAV_MODE_FLAG_AUTO_ENABLED)) else None
        if custom_mode < 65536:
            if not px4_numbers and custom_sub == 0:
                return BY_ARDUPILOT.get(custom_mode)
            if not 1 <= custom_mode <= 7:
                return None
            custom_mode = px4_mode(custom_mode, custom_sub)
        m = BY_CUSTOM.get(custom_mode)
        if m is None and (custom_mode >> 16) & 0xFF == PX4_AUTO and not custom_mode >> 24:
            m = BY_NAME["HOLD"]      # PX4 AUTO without sub mode
        return m

    def set_mode(self, mode: Mode, why: str = "") -> tuple[int, str]:
        """Switch to ``mode``; returns (MAV_RESULT, reason if refused)."""
        v = self.v
        if mode is self.mode:
            return M.MAV_RESULT_ACCEPTED, ""
        if mode.name != "MANUAL":
            if v.sim.stand != "free":
                return M.MAV_RESULT_DENIED, f"on the {v.sim.stand} stand only MANUAL flies"
            if not v._refresh_state():
                return M.MAV_RESULT_TEMPORARILY_REJECTED, "no state"
            self.prepare()
            if self.stab.p0 is None:
                self.frame_filter_only()
        if mode.name == "TAKEOFF":
            return M.MAV_RESULT_DENIED, "use MAV_CMD_NAV_TAKEOFF"
        if mode.name == "AUTO" and not v.missions.items:
            return M.MAV_RESULT_DENIED, "no mission"
        old = self.mode
        self.mode = mode
        self._enter(mode, old)
        text = f"mode {mode.name}" + (f" ({why})" if why else "")
        log.info("t=%.2f s %s", v.time_s, text)
        v.statustext(M.MAV_SEVERITY_INFO, text)
        v._apply_pwm()
        v.broadcast(self.current_mode_msg())
        return M.MAV_RESULT_ACCEPTED, ""

    def _here(self):
        return self.stab.position_ned_m()

    def _enter(self, mode: Mode, old: Mode) -> None:
        if self.stab is None:
            return
        est = self.stab.estimate()
        pos = np.array(est["pos_ned_m"], float)
        self.sp.pos_ned_m = pos.copy()
        self.sp.vel_ned_m_s = np.zeros(3)
        self.sp.yaw_rad = float(est["euler_rad"][2])
        self._target = None
        self._vel_cmd = None
        self._att_cmd = None
        self._still_since = None
        if mode.name == "RTL":
            self._rtl_phase = "climb"
        if mode.name == "AUTO":
            self.v.missions.start(self)

    def goto(self, pos_ned_m, speed_m_s: float | None = None) -> None:
        """Fly the set point to ``pos_ned_m`` along a straight line (GUIDED, HOLD, AUTO, RTL)."""
        new = (np.array(pos_ned_m, float), float(speed_m_s or GUIDED_SPEED_M_S))
        if self._target is None or not np.array_equal(new[0], self._target[0]):
            self._v_ref = float(np.linalg.norm(self.sp.vel_ned_m_s))
        self._target = new
        self._vel_cmd = None
        self._att_cmd = None

    # ------------------------------------------------------------------ the 50 Hz frame
    def next_due_us(self) -> int | None:
        return self.next_us if self.stab is not None else None

    def frame(self) -> None:
        """One control frame: filter update, the mode's set point, sticks to the simulator."""
        v = self.v
        if self.stab is None:
            self.next_us = v.time_us + CONTROL_PERIOD_US
            return
        self.next_us = (v.time_us // CONTROL_PERIOD_US + 1) * CONTROL_PERIOD_US
        if not v._refresh_state():
            return
        meas, truth = v._meas, v._truth
        st = self.stab
        if st.p0 is None:
            self.frame_filter_only()
        else:
            st.observe(meas.pos_I_m, meas.euler_rad)
        dt = CONTROL_PERIOD_US * 1e-6
        on_ground = truth.landed
        self.landed_state = self._landed_state(truth.on_ground)     # reported: debounced (sitl.simulator)
        if not self.active:
            s = v.sim.sticks()
            st.predict([s["roll"], s["pitch"], s["collective"], s["yaw"]], on_ground)
            return
        height = st.height_m()
        airborne = not on_ground
        sticks = self._pilot_sticks()
        name = self.mode.name
        spool = 1.0
        idle = (not v.sim.armed) or (on_ground and name in ("HOLD", "GUIDED", "POSITION", "ALT_HOLD", "AUTO",
                                                           "RTL", "LAND")
                                     and self.sp.pos_ned_m[2] >= self._ground_z() - 0.2)
        sp = self.sp
        sp.att_rad, sp.collective, sp.hold_z = None, None, True
        if name in ("STABILIZE", "ALT_HOLD"):
            sp.att_rad = np.array([_dead(sticks["roll"]), _dead(sticks["pitch"])]) * MAX_ANGLE_RAD
            self._stick_yaw(sticks, dt)
            if name == "STABILIZE":
                # collective direct; without RC input, the hover collective
                sp.collective = st.u_trim[2] if self._no_rc() else sticks["collective"]
                sp.hold_z = False
                idle = False
            else:
                self._stick_climb(sticks, dt)
        elif name == "POSITION":
            self._stick_yaw(sticks, dt)
            c, s = math.cos(sp.yaw_rad), math.sin(sp.yaw_rad)
            fwd, right = -_dead(sticks["pitch"]) * MAX_SPEED_M_S, _dead(sticks["roll"]) * MAX_SPEED_M_S
            vn, ve = c * fwd - s * right, s * fwd + c * right
            sp.vel_ned_m_s[0], sp.vel_ned_m_s[1] = vn, ve
            sp.pos_ned_m[0] += vn * dt
            sp.pos_ned_m[1] += ve * dt
            self._stick_climb(sticks, dt)
        elif name == "TAKEOFF":
            if self.spool_t_s is None:
                self.spool_t_s = v.time_s
            spool = min(1.0, (v.time_s - self.spool_t_s) / st.plan.spool_s)
            goal_z = self._ground_z() - self.takeoff_height_m
            if spool >= 1.0:
                self._ramp_to(np.array([sp.pos_ned_m[0], sp.pos_ned_m[1], goal_z]), v.params.values["TKO_SPEED"], dt)
            else:
                sp.vel_ned_m_s = np.zeros(3)
            if abs(sp.pos_ned_m[2] - goal_z) < 1e-6:
                self.set_mode(BY_NAME[self.after_takeoff], "take-off complete")
            idle = False
        elif name == "LAND":
            goal = np.array([sp.pos_ned_m[0], sp.pos_ned_m[1], self._ground_z() + 0.3])
            self._ramp_to(goal, v.params.values["LAND_SPEED"], dt)
            idle = False
            if self._landed(on_ground, st):
                self._touchdown()
                idle = True
        elif name == "RTL":
            self._rtl(dt)
        elif name == "AUTO":
            v.missions.step(self, dt)
            if self.mode.name != "AUTO":
                return
            self._follow_target(dt)
        else:   # GUIDED, HOLD
            if self._att_cmd is not None:
                roll, pitch, yaw, thrust = self._att_cmd
                trim = st.x_trim[st.d.i_eul]
                sp.att_rad = np.array([roll - trim[0], pitch - trim[1]])
                sp.yaw_rad = yaw
                if thrust is not None:
                    sp.collective, sp.hold_z = thrust, False
                idle = False
            elif self._vel_cmd is not None:
                vel = self._vel_cmd
                sp.vel_ned_m_s = vel.copy()
                sp.pos_ned_m = sp.pos_ned_m + vel * dt
                idle = idle and vel[2] >= 0
            else:
                self._follow_target(dt)
        if self.mode.name != name:
            return
        self._limit_lead()
        if idle:
            u = np.array([0.0, 0.0, 0.0, 0.0])
            if not v.sim.armed:
                st.q[:] = 0.0
        else:
            u = st.control(sp, dt, airborne and height > st.plan.liftoff_height_m, spool)
        v.sim.set_sticks(*u.tolist())
        st.predict(u, on_ground)

    def frame_filter_only(self) -> None:
        """Start the filter now (first reading) without flying."""
        meas = self.v._meas
        origin = self._ground_origin()
        if origin is None:
            self.stab.observe(meas.pos_I_m, meas.euler_rad)
        else:
            self._observe_from(origin, meas)

    def _observe_from(self, origin, meas) -> None:
        st = self.stab
        st.p0 = np.asarray(origin, float).copy()
        st.psi_e = float(meas.euler_rad[2])
        d = st.d
        st.xhat[:] = 0.0
        st.xhat[d.i_pos] = st._to_e(np.asarray(meas.pos_I_m) - st.p0) - st.x_trim[d.i_pos]
        st.xhat[d.i_eul[:2]] = np.asarray(meas.euler_rad[:2]) - st.x_trim[d.i_eul[:2]]
        st.xhat[d.i_eul[2]] = -st.x_trim[d.i_eul[2]]
        st.observe(meas.pos_I_m, meas.euler_rad)

    def _ground_z(self) -> float:
        return self.stab.ground_z_m

    def _pilot_sticks(self) -> dict:
        """Normalised sticks from RC input; centred (collective 0.5) without RC input."""
        v = self.v
        if self._no_rc():
            return {"roll": 0.0, "pitch": 0.0, "collective": 0.5, "yaw": 0.0}
        from sitl.sticks import pwm_to_sticks

        s = pwm_to_sticks(v.pwm_in_use(), v.sim.params)
        return s

    def _no_rc(self) -> bool:
        return self.v.last_input_us is None or self.v.failsafe

    def _stick_yaw(self, sticks, dt) -> None:
        self.sp.yaw_rad = _wrap(self.sp.yaw_rad + _dead(sticks["yaw"]) * MAX_YAW_RATE_RAD_S * dt)

    def _stick_climb(self, sticks, dt) -> None:
        rate = _dead(2.0 * sticks["collective"] - 1.0) * MAX_CLIMB_M_S
        self.sp.vel_ned_m_s[2] = -rate
        self.sp.pos_ned_m[2] = min(self.sp.pos_ned_m[2] - rate * dt, self._ground_z() + 0.3)

    def _ramp_to(self, goal, speed, dt) -> bool:
        """Move the set point towards ``goal`` at ``speed``; True once there."""
        cur = self.sp.pos_ned_m
        delta = goal - cur
        dist = float(np.linalg.norm(delta))
        step = speed * dt
        if dist <= step:
            self.sp.vel_ned_m_s = delta / dt if dist > 0 else np.zeros(3)
            self.sp.pos_ned_m = np.array(goal, float)
            return True
        self.sp.vel_ned_m_s = delta / dist * speed
        self.sp.pos_ned_m = cur + delta * (step / dist)
        return False

    def _follow_target(self, dt) -> bool:
        if self._target is None:
            self.sp.vel_ned_m_s = np.zeros(3)
            return True
        goal, speed = self._target
        # trapezoidal speed profile (as the virtual pilot's): accelerate, cruise, brake to stop at the goal
        dist = float(np.linalg.norm(goal - self.sp.pos_ned_m))
        self._v_ref = min(speed, self._v_ref + SET_POINT_ACCEL_M_S2 * dt, math.sqrt(2 * SET_POINT_ACCEL_M_S2 * dist))
        done = self._ramp_to(goal, max(self._v_ref, 1e-3), dt)
        if done:
            self._v_ref = 0.0
        return done

    def _limit_lead(self) -> None:
        here = self._here()
        d = self.sp.pos_ned_m - here
        n = math.sqrt(d.dot(d))           # np.linalg.norm's arithmetic, without its overhead
        if n > MAX_LEAD_M:
            self.sp.pos_ned_m = here + d * (MAX_LEAD_M / n)

    def _rtl(self, dt) -> None:
        v = self.v
        home_z = self._ground_z() - v.params.values["RTL_ALT"]
        if self._rtl_phase == "climb":
            goal = np.array([self.sp.pos_ned_m[0], self.sp.pos_ned_m[1], min(self.sp.pos_ned_m[2], home_z)])
            if self._ramp_to(goal, GUIDED_SPEED_M_S, dt):
                self._rtl_phase = "home"
                self.goto([self.stab.p0[0], self.stab.p0[1], goal[2]])
        elif self._rtl_phase == "home":
            if self._follow_target(dt):
                self.set_mode(BY_NAME["LAND"], "home reached")

    def _landed(self, on_ground: bool, st) -> bool:
        vz = float(st.estimate()["vel_ned_m_s"][2])
        if on_ground and abs(vz) < 0.1:
            if self._still_since is None:
                self._still_since = self.v.time_s
            return self.v.time_s - self._still_since >= LANDED_HOLD_S
        self._still_since = None
        return False

    def _touchdown(self) -> None:
        v = self.v
        if v.sim.armed:
            v.set_armed(False, "landed")
        self.set_mode(BY_NAME["MANUAL"], "landed")

    def _landed_state(self, on_ground: bool) -> int:
        name = self.mode.name
        if name == "TAKEOFF":
            return M.MAV_LANDED_STATE_TAKEOFF
        if on_ground:
            return M.MAV_LANDED_STATE_ON_GROUND
        if name == "LAND" or (name == "RTL" and self._rtl_phase == "land"):
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    # ------------------------------------------------------------------ failsafe
    def on_rc_lost(self) -> bool:
        """RC override timed out; True if the failsafe is a LAND (else the old collective failsafe)."""
        v = self.v
        if v.sim.stand != "free":
            return False                 # on a test stand: the old failsafe (nothing to land)
        if not self.mode.assisted or v.params.values["FS_ACTION"] != 1:
            return not self.mode.assisted
        if not v.sim.armed or (v._truth is not None and v._truth.landed):
            return False
        self.prepare()
        self.set_mode(BY_NAME["LAND"], "RC failsafe")
        return True

    # ------------------------------------------------------------------ set points
    def on_position_target(self, msg) -> str | None:
        """SET_POSITION_TARGET_LOCAL_NED in GUIDED; returns why it was ignored (None: used)."""
        if self.mode.name != "GUIDED":
            return "not in GUIDED"
        mask = msg.type_mask
        use_pos = not mask & 0b111
        use_vel = not mask & 0b111000
        if msg.coordinate_frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                                        M.MAV_FRAME_BODY_OFFSET_NED):
            return f"frame {msg.coordinate_frame} not supported"
        pos = np.array([msg.x, msg.y, msg.z], float)
        if msg.coordinate_frame == M.MAV_FRAME_LOCAL_NED:
            pos[2] = self.v.model_z_m(pos[2])        # z = 0 is the resting helicopter (telemetry.py)
        vel = np.array([msg.vx, msg.vy, msg.vz], float)
        if (use_pos and not np.all(np.isfinite(pos))) or (use_vel and not np.all(np.isfinite(vel))):
            return "non-finite set point"
        if not (use_pos or use_vel):
            return "neither position nor velocity"
        est = self.stab.estimate()
        yaw = float(est["euler_rad"][2])
        if msg.coordinate_frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            c, s = math.cos(yaw), math.sin(yaw)
            pos[:2] = [c * pos[0] - s * pos[1], s * pos[0] + c * pos[1]]
            vel[:2] = [c * vel[0] - s * vel[1], s * vel[0] + c * vel[1]]
        if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED and use_pos:
            pos = pos + est["pos_ned_m"]
        if use_pos and not -MAX_HEIGHT_M <= pos[2] - self._ground_z() <= 0.5:
            return f"z {pos[2]:.1f} m outside 0..{MAX_HEIGHT_M:g} m above ground"
        if not mask & 1024 and math.isfinite(msg.yaw):
            self.sp.yaw_rad = float(msg.yaw)
        self._att_cmd = None
        if use_pos:
            speed = float(np.linalg.norm(vel)) if use_vel and np.linalg.norm(vel) > 0 else GUIDED_SPEED_M_S
            self.goto(pos, min(speed, MAX_SPEED_M_S))
        else:
            self._target = None
            self._vel_cmd = np.clip(vel, -MAX_SPEED_M_S, MAX_SPEED_M_S)
        return None

    def on_attitude_target(self, msg) -> str | None:
        """SET_ATTITUDE_TARGET in GUIDED (attitude from q; thrust 0..1 = collective stick unless ignored)."""
        if self.mode.name != "GUIDED":
            return "not in GUIDED"
        if msg.type_mask & 128:
            return "attitude ignored (rates only are not supported)"
        q = [float(x) for x in msg.q]
        if not all(map(math.isfinite, q)) or abs(math.sqrt(sum(x * x for x in q)) - 1.0) > 0.05:
            return "quaternion not finite or not unit"
        thrust = None if msg.type_mask & 64 else float(msg.thrust)
        if thrust is not None and not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            return "thrust outside 0..1"
        w, x, y, z = q
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        if abs(roll) > MAX_ANGLE_RAD * 1.5 or abs(pitch) > MAX_ANGLE_RAD * 1.5:
            return f"attitude beyond {math.degrees(MAX_ANGLE_RAD * 1.5):.0f} deg"
        self._att_cmd = (roll, pitch, yaw, thrust)
        self._target = None
        self._vel_cmd = None
        return None
