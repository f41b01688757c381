"""The vehicle's telemetry: what it streams and answers, each message built from one instant's state.

:class:`TelemetryBuilders` is a part of :class:`mavlink_bridge.vehicle.Vehicle`
(a mixin: the builders read the vehicle's cached truth, tracker and IMU readings,
``_truth``, ``_meas``, ``_imu``, refreshed by ``Vehicle._refresh_state`` before
any of them runs). :data:`DEFAULT_RATES_HZ` is the default schedule; a new
streamed message is a builder here, an entry in :meth:`TelemetryBuilders._builder_table`
and its default rate (docs/architecture.md, "Where a change goes").
"""

from __future__ import annotations

import hashlib
import math
from importlib.metadata import PackageNotFoundError, version

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.battery import CRITICAL_PCT, LOW_PCT
from mavlink_bridge.modes import PROTOCOL_VERSION_ID, ProtocolVersionMessage
from sitl.geodesy import geodetic_from_ned

M = mavlink2

#: SYSTEM_TIME.time_unix_usec = this + simulation time (2025-01-01T00:00:00Z).
UNIX_EPOCH_US = 1_735_689_600 * 1_000_000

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
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    436: 0.5,   # CURRENT_MODE (development.xml), nominally 0.5 Hz
    437: 0.2,   # AVAILABLE_MODES_MONITOR
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 0.0,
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


def clamp(v, lo, hi):
    """``v`` limited to ``lo..hi``."""
    return lo if v < lo else hi if v > hi else v


def _i16(v: float) -> int:
    return int(clamp(round(v), -32768, 32767))


class TelemetryBuilders:
    """The message builders of the vehicle (part of :class:`~mavlink_bridge.vehicle.Vehicle`)."""

    def _builder_table(self) -> dict:
        """``{message id: builder}``: each builds the message from this instant's state."""
        return {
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
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            436: lambda: self.modes.current_mode_msg(),
            437: lambda: self.modes.monitor_msg(),
            PROTOCOL_VERSION_ID: ProtocolVersionMessage,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: self.missions.current_msg(),
        }

    def _t_ms(self) -> int:
        return (self.time_us // 1000) & 0xFFFFFFFF

    def ground_offset_m(self) -> float:
        """What the reported z adds to the model's: the CG's height above the ground at rest (m).

        The flight model's state is the CG's position with the ground at ``z = cg_height_landed_m``
        (0.12 m below the resting CG). What the vehicle reports (LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
        SIM_STATE, HIGHRES_IMU's altitude) is the CG's position from where it rests on the skids, as an
        autopilot's origin at boot: z = 0 and relative altitude 0 on the ground, altitude = skid height
        in level flight, HOME_POSITION (altitude ``home``, local 0, 0, 0) under the resting helicopter.
        Position set points in LOCAL_NED are read in the same frame (:meth:`model_z_m`). In free flight
        only: on the identification stands (roll, pitch, yaw at their mount, heave) the reported position
        is the model's own, the frame their stand pilots and trims are in.
        """
        return float(self.sim.params["ground.cg_height_landed_m"]) if self.sim.stand == "free" else 0.0

    def reported_pos_m(self, pos_I_m):
        """NED position as reported, from the model's (CG) position: ``z + ground_offset_m()``."""
        return (float(pos_I_m[0]), float(pos_I_m[1]), float(pos_I_m[2]) + self.ground_offset_m())

    def model_z_m(self, z_reported_m: float) -> float:
        """The model's z (CG frame) of a z in the reported frame."""
        return float(z_reported_m) - self.ground_offset_m()

    def _geodetic(self, pos_I_m):
        """(lat, lon, alt AMSL) of a model (CG-frame) position; the altitude as reported."""
        lat0, lon0, alt0 = self.home
        lat, lon = (float(v) for v in geodetic_from_ned(pos_I_m[0], pos_I_m[1], lat0, lon0))
        return lat, lon, alt0 - self.reported_pos_m(pos_I_m)[2]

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
        pack = self.battery
        if pack is not None:
            present |= s.MAV_SYS_STATUS_SENSOR_BATTERY
        enabled = present if self.sim.armed else present & ~s.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        # geofence: not present, but healthy (= not breached), as ArduPilot reports it, so that
        # ground stations that watch the bit (MAVProxy's fence module) do not announce a breach
        health = present | s.MAV_SYS_STATUS_GEOFENCE
        if self.failsafe or self._last_input_us is None:
            health &= ~s.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        if pack is not None and pack.remaining_pct < CRITICAL_PCT:
            health &= ~s.MAV_SYS_STATUS_SENSOR_BATTERY
        hostile = sum(v for k, v in self.counters.items() if k not in ("rx_packets", "blowups", "tx_dropped"))
        if pack is None:     # the spec's "unknown": voltage UINT16_MAX, current and remaining -1
            volt, amps, rem = UINT16_MAX, -1, -1
        else:
            volt = int(clamp(round(pack.voltage_v * 1000), 0, UINT16_MAX - 1))
            amps, rem = int(clamp(round(pack.current_a * 100), 0, 32767)), pack.remaining_pct
        return M.MAVLink_sys_status_message(present, enabled, health, int(clamp(self.load_permille, 0, 1000)),
                                            volt, amps, rem, 0, int(min(hostile, UINT16_MAX)), 0, 0, 0, 0)

    def _battery_status(self):
        """BATTERY_STATUS of the flight pack (:mod:`mavlink_bridge.battery`); None without one."""
        pack = self.battery
        if pack is None:
            return None
        cell_mv = int(round(pack.cell_v() * 1000))
        cells = [cell_mv] * pack.cells + [UINT16_MAX] * (10 - pack.cells)
        rem = pack.remaining_pct
        state = (M.MAV_BATTERY_CHARGE_STATE_CRITICAL if rem < CRITICAL_PCT else
                 M.MAV_BATTERY_CHARGE_STATE_LOW if rem < LOW_PCT else M.MAV_BATTERY_CHARGE_STATE_OK)
        left_s = int(clamp(round((pack.capacity_mah - pack.consumed_mah) * 3.6 / pack.current_a), 0, 2**31 - 1)) \
            if pack.current_a > 0.1 else 0
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_NIMH, INT16_MAX, cells,
            int(clamp(round(pack.current_a * 100), 0, 32767)), int(round(pack.consumed_mah)), -1, rem,
            left_s, state, [0, 0, 0, 0], 0, 0)

    def _system_time(self):
        return M.MAVLink_system_time_message(UNIX_EPOCH_US + self.time_us, self._t_ms())

    def _attitude(self):
        e, w = self._meas.euler_rad, self._imu.omega_B_rad_s
        return M.MAVLink_attitude_message(self._t_ms(), e[0], e[1], e[2], w[0], w[1], w[2])

    def _attitude_quaternion(self):
        from sitl.simulator import quat_from_euler  # start-up time: numba, scipy

        q = quat_from_euler(*self._meas.euler_rad)
        w = self._imu.omega_B_rad_s
        return M.MAVLink_attitude_quaternion_message(self._t_ms(), q[0], q[1], q[2], q[3], w[0], w[1], w[2],
                                                     [0.0, 0.0, 0.0, 0.0])

    def _local_position_ned(self):
        p, v = self.reported_pos_m(self._meas.pos_I_m), self._truth.vel_I_m_s
        return M.MAVLink_local_position_ned_message(self._t_ms(), p[0], p[1], p[2], v[0], v[1], v[2])

    def _global_position_int(self):
        p, v = self._meas.pos_I_m, self._truth.vel_I_m_s
        lat, lon, alt = self._geodetic(p)
        hdg = int(round(math.degrees(self._meas.euler_rad[2]) * 100)) % 36000
        return M.MAVLink_global_position_int_message(
            self._t_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            int(round(-self.reported_pos_m(p)[2] * 1000)), _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), hdg)

    def _rc_channels(self):
        pwm = self.pwm_in_use()
        n = max(pwm)
        chans = [pwm.get(c, UINT16_MAX) for c in range(1, 19)]
        return M.MAVLink_rc_channels_message(self._t_ms(), n, *chans, 255)

    def _highres_imu(self):
        a, w = self._imu.accel_B_m_s2, self._imu.omega_B_rad_s
        alt = self.home[2] - self.reported_pos_m(self._truth.pos_I_m)[2]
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
            landed = M.MAV_LANDED_STATE_ON_GROUND if self._truth.on_ground else M.MAV_LANDED_STATE_IN_AIR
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
