"""What a new user stumbles on (issue 27), in-process: a real Vehicle and real Links on a Python list."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.vehicle import Vehicle
from tests.mavlink_bridge.test_vehicle import Wire

M = mavlink2


def test_parameter_list_flood_is_logged_once_a_second(caplog):
    v = Vehicle()
    w = Wire(v)
    caplog.set_level(logging.INFO, logger="heli_sitl")
    # 500 requests a second for 3 s of simulation time (1500 in all)
    for k in range(150):
        for _ in range(10):
            w.send(M.MAVLink_param_request_list_message(1, 1))
        v.advance_to((k + 1) * 20_000)
    requested = [r for r in caplog.records if "parameter list requested" in r.getMessage()]
    # once in each second of simulation time (0-1, 1-2, 2-3 s), the repeats counted in the summary
    assert len(requested) == 3, [r.getMessage() for r in requested]
    summaries = [r.getMessage() for r in caplog.records if "suppressed" in r.getMessage()]
    assert summaries, "the repeats are not counted"
    n_suppressed = sum(int(s.split(" s ")[1].split()[0]) for s in summaries)
    assert n_suppressed + len(requested) == 1500
    # a different request (another source) in the same second is still logged
    caplog.clear()
    w2 = Wire(v, sysid=245, compid=190)
    w2.send(M.MAVLink_param_request_list_message(1, 1))
    assert any("requested by 245/190" in r.getMessage() for r in caplog.records)


def _last(msgs, kind):
    return [m for m in msgs if m.get_type() == kind][-1]


def test_height_on_the_ground_reads_zero_and_the_altitudes_agree():
    home = (47.0, 8.0, 400.0)
    v = Vehicle(home=home, rates_hz={"SIM_STATE": 50, "HIGHRES_IMU": 50, "GLOBAL_POSITION_INT": 50})
    w = Wire(v)
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                          M.MAVLINK_MSG_ID_HOME_POSITION, 1_000_000, 0, 0, 0, 0, 0))
    v.advance_to(2_000_000)
    msgs = w.received()
    assert v.sim.state[2] == -v.sim.params["ground.cg_height_landed_m"]     # the model keeps its CG frame
    z = [m.z for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    # the tracker's noise is 0.5 in (0.0127 m) RMS: the mean of 100 readings is 0 within 4 mm
    assert abs(sum(z) / len(z)) < 0.004 and max(abs(x) for x in z) < 0.06
    rel = [m.relative_alt for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert abs(sum(rel) / len(rel)) < 4                                     # mm
    gpi = _last(msgs, "GLOBAL_POSITION_INT")
    assert gpi.alt - gpi.relative_alt == 400_000                            # AMSL = home + relative
    sim = _last(msgs, "SIM_STATE")
    assert sim.alt == 400.0                                                 # the truth at rest: home exactly
    imu = _last(msgs, "HIGHRES_IMU")
    assert imu.pressure_alt == 400.0
    hp = _last(msgs, "HOME_POSITION")
    assert (hp.altitude, hp.x, hp.y, hp.z) == (400_000, 0.0, 0.0, 0.0)
    assert _last(msgs, "EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_local_ned_set_point_is_read_in_the_reported_frame():
    """GUIDED to z = -1.5 m (LOCAL_NED): the vehicle reports z = -1.5, its skids 1.5 m above the ground."""
    v = Vehicle()
    v.modes.prepare()
    w = Wire(v)
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))   # GUIDED
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 1.0))
    v.advance_to(12_000_000)
    w.received()
    w.send(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                           0, 0, -1.5, 0, 0, 0, 0, 0, 0, 0, 0))
    v.advance_to(24_000_000)
    msgs = [m for m in w.received() if m.get_type() == "LOCAL_POSITION_NED"][-100:]
    z = sum(m.z for m in msgs) / len(msgs)
    assert abs(z + 1.5) < 0.05, z
    assert abs(v.telemetry().truth.height_m - 1.5) < 0.05


def test_on_the_heave_stand_the_reported_position_is_the_models():
    v = Vehicle(stand="heave")
    w = Wire(v)
    v.advance_to(1_000_000)
    z = [m.z for m in w.received() if m.get_type() == "LOCAL_POSITION_NED"]
    cg_h = v.sim.params["ground.cg_height_landed_m"]
    assert v.ground_offset_m() == 0.0 and abs(sum(z) / len(z) + cg_h) < 0.006


def _fly_and_land(how: str):
    """Take off to 1 m in GUIDED, then land by LAND or in ALT_HOLD with low collective; the STATUSTEXTs."""
    v = Vehicle()
    v.modes.prepare()
    w = Wire(v)
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))   # GUIDED
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 1.0))
    v.advance_to(10_000_000)
    if how == "LAND":
        w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))
        v.advance_to(20_000_000)
    else:
        w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 2, 0, 0, 0, 0, 0))  # ALT_HOLD
        for k in range(500):
            _override(w, ch1=1500, ch2=1500, ch3=1100, ch4=1500)
            v.advance_to(10_000_000 + (k + 1) * 20_000)
    texts = [m.text for m in w.received("STATUSTEXT")]
    return v, texts


def _override(w, **ch):
    vals = [65535] * 8 + [0] * 10
    for k, val in ch.items():
        vals[int(k[2:]) - 1] = val
    w.send(M.MAVLink_rc_channels_override_message(1, 1, *vals))


def test_a_land_logs_one_touchdown():
    v, texts = _fly_and_land("LAND")
    assert sum("touchdown" in t for t in texts) == 1, texts
    assert sum("lift-off" in t for t in texts) == 1, texts        # the take-off's
    assert not v.sim.armed and v.telemetry().truth.on_ground


def test_an_alt_hold_landing_logs_one_touchdown():
    v, texts = _fly_and_land("ALT_HOLD")
    assert sum("touchdown" in t for t in texts) == 1, texts
    assert sum("lift-off" in t for t in texts) == 1, texts
    assert v.telemetry().truth.on_ground and v.telemetry().truth.landed


def test_the_pack_drains_with_rotor_power_and_sags_under_load():
    from mavlink_bridge import battery as B
    from sitl.layout import X_OMR, X_QM

    v = Vehicle(rates_hz={"BATTERY_STATUS": 50, "SYS_STATUS": 50})
    v.modes.prepare()
    w = Wire(v)
    v.advance_to(1_000_000)
    rest = _last(w.received(), "BATTERY_STATUS")
    # disarmed: the avionics alone, 2 W from a full 8-cell pack at 1.40 V a cell
    i_rest = 2.0 / 11.2                                         # A, at 11.2 V open circuit
    assert all(abs(c - 1000 * (1.40 - i_rest * B.R_CELL_OHM)) <= 1 for c in rest.voltages[:8])
    assert rest.voltages[8:] == [65535] * 2
    assert abs(rest.current_battery - 100 * i_rest) <= 1 and rest.battery_remaining == 100
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))   # GUIDED
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 1.0))
    amps = []
    for k in range(1, 30):          # 29 s, the current read each second
        v.advance_to(1_000_000 + k * 1_000_000)
        amps.append(v.battery.current_a)
    bs = _last(w.received(), "BATTERY_STATUS")
    x = v.sim.state
    shaft_w = x[X_QM] * x[X_OMR]
    assert 95 < shaft_w < 120                                  # hover: K_m delta_o Omega, about 108 W
    pack_w = shaft_w / B.EFFICIENCY + B.AVIONICS_W
    volt = sum(bs.voltages[:8]) / 1000.0
    # power balance at the terminals (the current is the one of the last interval's start)
    assert volt * bs.current_battery / 100.0 == pytest.approx(pack_w, rel=0.02)
    # sag: open-circuit voltage minus I R
    ocv = 8 * B.cell_open_circuit_v(v.battery.soc)
    assert volt == pytest.approx(ocv - v.battery.current_a * 8 * B.R_CELL_OHM, abs=0.01)
    assert 9.0 < volt < 9.5 and 15 < bs.current_battery / 100 < 18
    # the charge drawn: the integral of the current (hover current nearly constant: trapezoid over the seconds)
    assert bs.current_consumed == pytest.approx(sum(amps) / 3.6 + 2.0 / 11.2 / 3.6, rel=0.05)
    assert bs.battery_remaining == round(100 * (1 - v.battery.consumed_mah / 3000))
    ss = v._sys_status()
    assert ss.voltage_battery == round(v.battery.voltage_v * 1000) and ss.battery_remaining == bs.battery_remaining


def test_without_a_pack_the_battery_is_unknown_as_the_spec_says():
    v = Vehicle(rates_hz={"SYS_STATUS": 10})
    w = Wire(v)
    w.send(M.MAVLink_param_set_message(1, 1, b"BATT_CAPACITY", 0.0, M.MAV_PARAM_TYPE_REAL32))
    w.received()
    v.advance_to(2_000_000)
    msgs = w.received()
    ss = _last(msgs, "SYS_STATUS")
    assert (ss.voltage_battery, ss.current_battery, ss.battery_remaining) == (65535, -1, -1)
    assert not ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_BATTERY
    assert not [m for m in msgs if m.get_type() == "BATTERY_STATUS"]
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                          M.MAVLINK_MSG_ID_BATTERY_STATUS, 0, 0, 0, 0, 0, 0))
    assert _last(w.received(), "COMMAND_ACK").result == M.MAV_RESULT_DENIED


def _alt_hold_at(v, w, t_us, pwm, seconds):
    """Fly ALT_HOLD with the collective at ``pwm`` for ``seconds``; the mean climb rate (m/s) of the last half."""
    climbs = []
    n = int(seconds * 50)
    for k in range(n):
        _override(w, ch1=1500, ch2=1500, ch3=pwm, ch4=1500)
        t_us += 20_000
        v.advance_to(t_us)
        if k >= n // 2:
            climbs.append(-v.telemetry().truth.vel_I_m_s[2])
    return t_us, sum(climbs) / len(climbs)


def test_alt_hold_collective_is_a_climb_rate_with_a_dead_band():
    """docs/vehicle.md and README: centre +-25 us (1475-1525) holds, then linear to +-1 m/s at 1000/2000 us."""
    from mavlink_bridge.modes import MAX_CLIMB_M_S, STICK_DEADBAND

    assert (1500 - 500 * STICK_DEADBAND, 1500 + 500 * STICK_DEADBAND, MAX_CLIMB_M_S) == (1475, 1525, 1.0)
    v = Vehicle()
    v.modes.prepare()
    w = Wire(v)
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))   # GUIDED
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 2.0))
    t = 12_000_000
    v.advance_to(t)
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 2, 0, 0, 0, 0, 0))   # ALT_HOLD
    h0 = v.telemetry().truth.height_m
    t, rate = _alt_hold_at(v, w, t, 1480, 6.0)                 # inside the dead band: holds
    assert abs(rate) < 0.02 and abs(v.telemetry().truth.height_m - h0) < 0.05
    for pwm in (1600, 1410):                                   # hand calculation: (|2s - 1| - 0.05) / 0.95 m/s
        t, rate = _alt_hold_at(v, w, t, pwm, 6.0)
        expect = math.copysign((abs(pwm - 1500) / 500 - 0.05) / 0.95, pwm - 1500)
        assert rate == pytest.approx(expect, abs=0.03), (pwm, rate, expect)


def test_a_climb_in_stabilize_decays_with_the_heave_damping():
    """Issue 27's "climbs take long to stop" is the physics: back at the hover collective the climb rate decays
    with the heave damping of the flight model (eq. (8) inflow, calibrated to the paper's K_1), the free-flight
    linearisation's velocity pole -0.85 1/s (1.2 s), not at once."""
    from scipy.optimize import curve_fit

    from sitl.layout import X_VEL
    from sitl.linearize import jacobians
    from sitl.trim import trim_hover

    v = Vehicle()
    v.modes.prepare()
    A, _ = jacobians(v.sim.params, trim_hover(v.sim.params, "free", hub_height_m=30.0))
    tau_lin = -1.0 / A[X_VEL + 2, X_VEL + 2]
    assert 1.1 < tau_lin < 1.3
    w = Wire(v)
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 0, 0, 0, 0, 0, 0))   # STABILIZE
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    t, ts, climb = 0, [], []
    for seconds, pwm in ((3.0, 1480), (6.0, 1410)):
        for _ in range(int(seconds * 50)):
            _override(w, ch1=1500, ch2=1500, ch3=pwm, ch4=1500)
            t += 20_000
            v.advance_to(t)
            if pwm == 1410:
                ts.append(t * 1e-6 - 3.0)
                climb.append(-v.telemetry().truth.vel_I_m_s[2])
    ts, climb = np.array(ts), np.array(climb)
    assert climb[0] > 1.5                                       # 3 s at 1480 us: climbing at about 2 m/s

    def decay(t, v_end, dv, tau):
        return v_end + dv * np.exp(-t / tau)
    keep = ts >= 0.3
    (_, _, tau), _ = curve_fit(decay, ts[keep], climb[keep], p0=(0.3, 2.0, 1.0))
    # the attitude loop and the slow side drift couple in: within 30 % of the linearisation's pole
    assert tau == pytest.approx(tau_lin, rel=0.3), (tau, tau_lin)
    assert climb[-1] < 0.5                                      # settles to a slow climb, the collective's


def test_integer_parameters_are_real32_that_both_client_encodings_read_alike():
    """SYSID_MYGCS stays REAL32 (docs/vehicle.md, "Why integers are REAL32 too"): MAVSDK decodes an integer type
    bytewise for a non-ArduPilot autopilot, MAVProxy by a cast for a non-PX4 one; for REAL32 both are the float."""
    import struct

    v = Vehicle()
    w = Wire(v)
    w.send(M.MAVLink_param_set_message(1, 1, b"SYSID_MYGCS", 245.0, M.MAV_PARAM_TYPE_REAL32))
    pv = _last(w.received(), "PARAM_VALUE")
    assert (pv.param_id, pv.param_type, pv.param_value) == ("SYSID_MYGCS", M.MAV_PARAM_TYPE_REAL32, 245.0)
    raw = struct.pack("<f", pv.param_value)
    assert struct.unpack("<f", raw)[0] == 245.0 == float(pv.param_value)     # bytewise float == cast
    # had it been INT32, one of the two readings would be wrong: 245 cast to float, read bytewise
    assert struct.unpack("<i", struct.pack("<f", 245.0))[0] == 1131741184
    w.send(M.MAVLink_param_set_message(1, 1, b"SYSID_MYGCS", 2.5, M.MAV_PARAM_TYPE_REAL32))
    msgs = w.received()
    assert _last(msgs, "PARAM_ERROR").error == 2                             # VALUE_OUT_OF_RANGE
    assert any("not an integer" in m.text for m in msgs if m.get_type() == "STATUSTEXT")
    assert v.params.get("SYSID_MYGCS") == 245.0
