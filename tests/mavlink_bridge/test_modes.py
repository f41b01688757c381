"""Flight modes, flight commands and the protocol gaps, against a real vehicle process (pymavlink),
and the LAND failsafe in-process (deterministic, its oracle the simulator's truth)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from mavlink_bridge import modes as md
from mavlink_bridge.vehicle import Vehicle


def _inject(vehicle, tx, rx):
    def send(msg):
        vehicle.handle(rx.parse_buffer(msg.pack(tx))[0], None)
    return send


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """One vehicle process (4x real time) and a pymavlink client for the whole module."""
    # the development-dialect and PROTOCOL_VERSION messages decode in this client
    from pymavlink.dialects.v20 import development as D

    from tests.mavlink_bridge.conftest import Client, VehicleProcess, free_port

    for cls in (D.MAVLink_available_modes_message, D.MAVLink_current_mode_message,
                D.MAVLink_available_modes_monitor_message, md.ProtocolVersionMessage):
        M.mavlink_map[cls.id] = cls
    port = free_port()
    client = Client(port)
    vp = VehicleProcess(tmp_path_factory.mktemp("modes"), "--speedup", "4", out_port=port)
    try:
        assert client.wait("HEARTBEAT", 20) is not None, vp.log()
        yield vp, client
    finally:
        vp.kill()
        vp.stop()
        client.close()
        for cls in (D.MAVLink_available_modes_message, D.MAVLink_current_mode_message,
                    D.MAVLink_available_modes_monitor_message, md.ProtocolVersionMessage):
            M.mavlink_map.pop(cls.id, None)


@pytest.mark.network
def test_standard_modes_protocol_version_streams_and_params(session):
    vp, c = session
    # standard modes: every mode advertised, named, numbered 1..n, with our custom_mode
    c.command(M.MAV_CMD_REQUEST_MESSAGE, 435, 0)
    got = c.wait_n("AVAILABLE_MODES", len(md.MODES), timeout=15.0)
    names = {m.mode_index: (m.mode_name.rstrip("\0") if isinstance(m.mode_name, str) else m.mode_name, m.custom_mode)
             for m in got}
    assert sorted(names) == list(range(1, len(md.MODES) + 1)), got
    assert {n for n, _ in names.values()} == {m.name for m in md.MODES}
    assert all(m.number_modes == len(md.MODES) for m in got)
    hb = c.wait("HEARTBEAT", 5)
    assert hb.custom_mode == md.BY_NAME["MANUAL"].custom_mode and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    # a mode switch by ArduCopter number (what MAVProxy sends), seen in CURRENT_MODE and HEARTBEAT
    ack = c.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)   # 0 = STABILIZE
    assert ack.result == M.MAV_RESULT_ACCEPTED
    cur = c.wait("CURRENT_MODE", 5)
    assert cur.custom_mode == md.BY_NAME["STABILIZE"].custom_mode
    assert c.wait("HEARTBEAT", 5, cond=lambda m: m.custom_mode == cur.custom_mode) is not None
    # hostile mode numbers: refused with a reason, the vehicle carries on
    for p in ((M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12345), (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, math.nan),
              (-5, 0), (math.inf, 1)):
        assert c.command(M.MAV_CMD_DO_SET_MODE, *p).result == M.MAV_RESULT_DENIED
    # PX4 numbering as MAVSDK sends it (main mode 1 = MANUAL, sub 0, unused params NaN)
    nan = math.nan
    assert c.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1, 0, nan, nan, nan,
                     nan).result == M.MAV_RESULT_ACCEPTED
    assert c.wait("CURRENT_MODE", 5, cond=lambda m: m.custom_mode == md.BY_NAME["MANUAL"].custom_mode)
    # 519 and REQUEST_MESSAGE(PROTOCOL_VERSION)
    assert c.command(519).result == M.MAV_RESULT_ACCEPTED
    pv = c.wait("PROTOCOL_VERSION", 3)
    assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, 300).result == M.MAV_RESULT_ACCEPTED
    assert c.wait("PROTOCOL_VERSION", 3) is not None
    # REQUEST_DATA_STREAM: EXTRA1 (ATTITUDE) at 5 Hz; rate measured on the vehicle's clock
    c.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_EXTRA1, 5, 1))
    c.collect(0.5)
    att = c.wait_n("ATTITUDE", 5, timeout=30.0)
    dt = np.diff([m.time_boot_ms for m in att])
    assert len(att) >= 3 and np.all(dt == 200), dt
    c.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_EXTRA1, 0, 0))
    c.collect(0.5)
    assert not c.collect(1.0, ("ATTITUDE",))
    c.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_EXTRA1, 50, 1))
    # PARAM_SET with the wrong type: refused (PARAM_ERROR 7, TYPE_MISMATCH), the old value answered
    c.send(M.MAVLink_param_set_message(1, 1, b"FS_ACTION", 0.0, M.MAV_PARAM_TYPE_INT32))
    err = c.wait("PARAM_ERROR", 5, cond=lambda m: m.param_id == "FS_ACTION")
    assert err.error == 7 and (err.target_system, err.target_component) == (255, 190)
    pv = c.wait("PARAM_VALUE", 5, cond=lambda m: m.param_id == "FS_ACTION")
    assert pv.param_value == 1.0 and pv.param_type == M.MAV_PARAM_TYPE_REAL32
    # the extended protocol answers a refusal: PARAM_EXT_ACK VALUE_UNSUPPORTED, value unchanged
    nan = struct.pack("<f", math.nan)
    c.send(M.MAVLink_param_ext_set_message(1, 1, b"IXX", nan, M.MAV_PARAM_EXT_TYPE_REAL32))
    ack = c.wait("PARAM_EXT_ACK", 5)
    assert ack.param_result == M.PARAM_ACK_VALUE_UNSUPPORTED
    ok = struct.pack("<f", 0.5)       # 00 00 00 3f: a value whose first byte is NUL
    c.send(M.MAVLink_param_ext_set_message(1, 1, b"FS_COLLECTIVE", ok, M.MAV_PARAM_EXT_TYPE_REAL32))
    assert c.wait("PARAM_EXT_ACK", 5).param_result == M.PARAM_ACK_ACCEPTED
    c.send(M.MAVLink_param_request_read_message(1, 1, b"FS_COLLECTIVE", -1))
    assert c.wait("PARAM_VALUE", 5, cond=lambda m: m.param_id == "FS_COLLECTIVE").param_value == 0.5
    # the flight pack (mavlink_bridge.battery): full, 8 cells at rest
    ss = c.wait("SYS_STATUS", 5)
    assert 10_500 < ss.voltage_battery < 11_300 and ss.battery_remaining == 100
    assert ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_BATTERY
    # set points outside GUIDED, NaN set points: ignored, the vehicle alive
    c.send(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                           math.nan, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0))
    assert c.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4).result == M.MAV_RESULT_ACCEPTED
    c.send(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                           math.nan, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0))
    assert c.wait("STATUSTEXT", 5, cond=lambda m: "non-finite" in m.text) is not None
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2).result == M.MAV_RESULT_DENIED   # not armed
    assert c.wait("HEARTBEAT", 5) is not None
    log = vp.log()
    assert "unknown mode (base 1, custom 12345" in log and "not type 6" in log and "arm first" in log, log


def test_failsafe_lands_from_3m_in_manual():
    """Override lost in MANUAL at 3 m: LAND at LAND_SPEED, touchdown slow, disarmed, no hard landing."""
    v = Vehicle(override_timeout_s=0.5)
    events = []
    real = v._on_sim_event
    v._on_sim_event = lambda ev: (events.append(ev.kind), real(ev))
    send = _inject(v, M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1))
    v.advance_to(100_000)
    v.modes.prepare()
    send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 3.0))
    v.advance_to(10_000_000)
    assert v.modes.mode.name == "HOLD" and abs(v._truth.height_m - 3.0) < 0.15
    from sitl.sticks import sticks_to_pwm

    pwm = sticks_to_pwm({"roll": 0.0, "pitch": 0.0, "collective": float(v.modes.stab.u_trim[2]), "yaw": 0.0},
                        v.sim.params)
    vals = [int(round(pwm.get(ch, 1500))) for ch in range(1, 9)] + [0] * 10
    send(M.MAVLink_rc_channels_override_message(1, 1, *vals))
    send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 65536, 0, 0, 0, 0, 0))
    assert v.modes.mode.name == "MANUAL"
    for _ in range(10):      # 0.2 s of hand-flying, then the link goes quiet
        v.advance_to(v.time_us + 20_000)
        send(M.MAVLink_rc_channels_override_message(1, 1, *vals))
    vz, landed_at = [], None
    while v.sim.armed and v.time_us < 40_000_000:
        v.advance_to(v.time_us + 20_000)
        vz.append(float(v._truth.vel_I_m_s[2]))
        if landed_at is None and v._truth.landed:
            landed_at = len(vz)
    assert v.failsafe and "touchdown" in events and "hard_landing" not in events
    assert not v.sim.armed and v.modes.mode.name == "MANUAL"
    touchdown_m_s = max(vz[landed_at - 5:landed_at])
    assert touchdown_m_s <= 1.0, touchdown_m_s
    assert max(vz) < v.params.values["LAND_SPEED"] + 0.3


def test_mission_upload_and_auto_flight_in_process():
    """The mission protocol and AUTO, in-process (deterministic; the oracle is the simulator's truth): a
    take-off to 2 m, two waypoints and a landing are uploaded item by item, started with MISSION_START, and
    flown: the helicopter passes within 0.3 m of each waypoint in order, then lands and disarms."""
    from sitl.geodesy import geodetic_from_ned

    v = Vehicle()
    send = _inject(v, M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1))
    v.advance_to(100_000)
    v.modes.prepare()
    lat0, lon0, _ = v.home
    wps = [np.array([3.0, 0.0, -2.0]), np.array([3.0, 3.0, -2.0])]  # NED from home, height 2 m
    items = [(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 2.0)]
    for n, e, d in wps:
        lat, lon = geodetic_from_ned(n, e, lat0, lon0)
        items.append((M.MAV_CMD_NAV_WAYPOINT, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), -d))
    items.append((M.MAV_CMD_NAV_LAND, 0, 0, 0.0))
    send(M.MAVLink_mission_count_message(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION))
    for seq, (cmd, x, y, z) in enumerate(items):
        send(M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1,
                                                0, 0, 0, math.nan, x, y, z, M.MAV_MISSION_TYPE_MISSION))
    assert len(v.missions.items) == len(items)
    send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0))
    assert v.modes.mode.name == "AUTO"
    ground_z = float(v._truth.pos_I_m[2])
    closest = [np.inf, np.inf]
    order = []
    while v.sim.armed and v.time_us < 90_000_000:
        v.advance_to(v.time_us + 20_000)
        for i, w in enumerate(wps):
            dist = float(np.linalg.norm(v._truth.pos_I_m[:2] - w[:2]))
            height_err = abs((ground_z - v._truth.pos_I_m[2]) - 2.0)
            if dist < 0.3 and height_err < 0.3 and i not in order:
                order.append(i)
            closest[i] = min(closest[i], dist)
    assert order == [0, 1], (order, closest)
    assert not v.sim.armed and v._truth.landed
