"""The live vehicle process on loopback, with a pymavlink client (real sockets, real process)."""

from __future__ import annotations

import math
import signal
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightlog.tlog import read_tlog

M = mavlink2
pytestmark = pytest.mark.network


def _rate_check(msgs, name, window_ms=10_000):
    """Count messages of ``name`` whose time_boot_ms lies in the first full window."""
    t = np.array(sorted({m.time_boot_ms for m in msgs if m.get_type() == name}))
    assert t.size > 0, f"no {name}"
    start = t[0]
    inside = t[(t >= start) & (t < start + window_ms)]
    return inside.size, t


def test_heartbeat_fields_and_system_time(spawn):
    vp, c = spawn("--sysid", "7")
    hb = c.wait("HEARTBEAT", 5)
    assert hb.get_srcSystem() == 7 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_HELICOPTER
    assert hb.autopilot == M.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert hb.mavlink_version == 3
    # heartbeats 1 s apart in simulation time: two SYSTEM_TIME, however long a busy machine takes to send them
    st = c.wait_n("SYSTEM_TIME", 2, timeout=30.0)
    assert len(st) == 2
    assert st[1].time_boot_ms - st[0].time_boot_ms == 1000


def test_stream_rates_50hz_at_1x(spawn):
    vp, c = spawn()
    msgs = c.collect_sim(("ATTITUDE", "LOCAL_POSITION_NED"), 10_000)   # a full 10 s of simulation time
    for name in ("ATTITUDE", "LOCAL_POSITION_NED"):
        n, t = _rate_check(msgs, name)
        assert abs(n - 500) <= 10, f"{name}: {n} in 10 s of sim time"
        assert set(np.diff(t[:n]).tolist()) <= {20, 40}, "stamps must sit on the 20 ms grid"


def test_stream_rates_50hz_at_speedup_and_set_message_interval(spawn):
    vp, c = spawn("--speedup", "5")
    msgs = c.collect_sim(("ATTITUDE", "LOCAL_POSITION_NED"), 10_000)
    for name in ("ATTITUDE", "LOCAL_POSITION_NED"):
        n, _ = _rate_check(msgs, name)
        assert abs(n - 500) <= 10, f"{name}: {n} in 10 s of sim time at 5x"
    # 200 Hz on request, in simulation time
    ack = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 5000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    c.drain()
    att = c.wait_n("ATTITUDE", 60)
    t = np.array([m.time_boot_ms for m in att])
    assert t.size == 60
    assert np.median(np.diff(t)) == 5
    # stop it
    ack = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    c.drain()
    assert not c.collect(0.5, types=("LOCAL_POSITION_NED",))
    ack = c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    mi = c.wait("MESSAGE_INTERVAL", 2)
    assert mi.message_id == M.MAVLINK_MSG_ID_ATTITUDE and mi.interval_us == 5000
    # unknown message id: denied
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000).result == M.MAV_RESULT_DENIED


def test_each_command_answered(spawn):
    vp, c = spawn()
    cases = {
        M.MAV_CMD_COMPONENT_ARM_DISARM: ((1,), M.MAV_RESULT_ACCEPTED),
        M.MAV_CMD_REQUEST_MESSAGE: ((M.MAVLINK_MSG_ID_HOME_POSITION,), M.MAV_RESULT_ACCEPTED),
        M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: ((1,), M.MAV_RESULT_ACCEPTED),
        M.MAV_CMD_GET_HOME_POSITION: ((), M.MAV_RESULT_ACCEPTED),
        M.MAV_CMD_DO_SET_MODE: ((M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,), M.MAV_RESULT_ACCEPTED),
        M.MAV_CMD_NAV_TAKEOFF: ((), M.MAV_RESULT_DENIED),          # to 0 m: refused (docs/vehicle.md)
        M.MAV_CMD_DO_SET_SERVO: ((1, 1500), M.MAV_RESULT_UNSUPPORTED),
    }
    for cmd, (params, expected) in cases.items():
        ack = c.command(cmd, *params)
        assert ack is not None, f"no ACK for {cmd}"
        assert ack.result == expected, (cmd, ack)
        assert ack.target_system == 255 and ack.target_component == 190
    hb = c.wait("HEARTBEAT", 3)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE
    # AUTO mode does not exist
    assert c.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_AUTO_ENABLED).result == M.MAV_RESULT_DENIED
    # COMMAND_INT too
    c.send(M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    ack = c.wait("COMMAND_ACK", 5, cond=lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert c.wait("HEARTBEAT", 3, cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    # a command for another system: no answer
    c.send(M.MAVLink_command_long_message(9, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert c.wait("COMMAND_ACK", 1.0) is None
    # capabilities / home / version messages arrive
    c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = c.wait("AUTOPILOT_VERSION", 3)
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    c.command(M.MAV_CMD_GET_HOME_POSITION)
    home = c.wait("HOME_POSITION", 3)
    assert home.latitude == round(42.2936e7)


def test_mission_ftp_ping_timesync(spawn):
    vp, c = spawn()
    c.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    mc = c.wait("MISSION_COUNT", 3)
    assert mc.count == 0 and mc.target_system == 255
    payload = [0] * 251
    payload[0], payload[3] = 41, 4          # seq 41, OpenFileRO
    path = b"@PARAM/param.pck"
    payload[4] = len(path)
    payload[12:12 + len(path)] = list(path)
    c.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))
    ftp = c.wait("FILE_TRANSFER_PROTOCOL", 3)
    p = bytes(ftp.payload)
    assert p[0] | (p[1] << 8) == 42 and p[3] == 129 and p[5] == 4 and p[4] == 1 and p[12] == 10  # NAK FileNotFound
    c.send(M.MAVLink_ping_message(123456, 7, 0, 0))
    ping = c.wait("PING", 3)
    assert ping.seq == 7 and ping.time_usec == 123456 and ping.target_system == 255
    c.send(M.MAVLink_timesync_message(0, 999))
    ts = c.wait("TIMESYNC", 3)
    assert ts.ts1 == 999 and ts.tc1 > 0


def test_parameters_complete_and_set_changes_behaviour(spawn):
    from mavlink_bridge.params import VEHICLE_PARAMS
    from sitl.params import load_params

    vp, c = spawn("--lockstep", "--stand", "roll")
    c.send(M.MAVLink_param_request_list_message(1, 1))
    got = {}
    end = time.monotonic() + 15
    count = None
    while time.monotonic() < end and (count is None or len(got) < count):
        for m in c.recv(0.2):
            if m.get_type() == "PARAM_VALUE":
                got[m.param_index] = m
                count = m.param_count
                assert m.param_type == M.MAV_PARAM_TYPE_REAL32
    expected = set(load_params().mavlink_names()) | {"SIM_DIST_MX", "SIM_DIST_MY", "SIM_DIST_MZ", "SIM_DIST_FX",
                                                     "SIM_DIST_FY", "SIM_DIST_FZ", "RC_OVERRIDE_TIME",
                                                     "SYSID_MYGCS", "FS_COLLECTIVE", "FS_ACTION",
                                                     "MIS_TAKEOFF_ALT", "TKO_SPEED", "LAND_SPEED", "RTL_ALT",
                                                     "BATT_CAPACITY"}
    assert [p.name for p in VEHICLE_PARAMS][0] == "SIM_DIST_MX"
    assert count == len(expected) and sorted(got) == list(range(count))
    assert {m.param_id for m in got.values()} == expected
    # read by name and by index agree
    c.send(M.MAVLink_param_request_read_message(1, 1, b"IXX", -1))
    by_name = c.wait("PARAM_VALUE", 3, cond=lambda m: m.param_id == "IXX")
    c.send(M.MAVLink_param_request_read_message(1, 1, b"", by_name.param_index))
    by_index = c.wait("PARAM_VALUE", 3, cond=lambda m: m.param_index == by_name.param_index)
    assert by_index.param_value == by_name.param_value == pytest.approx(0.137, rel=1e-6)

    # behaviour: roll rate 0.2 s after a roll step, with I_xx as shipped and 4x larger
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED

    def roll_rate_after_step(t0_ms):
        c.override(ch1=1500, ch2=1500, ch3=1400, ch4=1500)
        before = [m for m in c.step_to(t0_ms) if m.get_type() == "ATTITUDE"][-1]
        c.override(ch1=1700)
        out = c.step_to(t0_ms + 200)
        att = [m for m in out if m.get_type() == "ATTITUDE" and m.time_boot_ms == t0_ms + 200]
        c.override(ch1=1500)
        return att[-1].rollspeed - before.rollspeed

    c.step_to(1000)
    p0 = roll_rate_after_step(2000)
    c.send(M.MAVLink_param_set_message(1, 1, b"IXX", 0.548, M.MAV_PARAM_TYPE_REAL32))
    pv = c.wait("PARAM_VALUE", 3, cond=lambda m: m.param_id == "IXX")
    assert pv.param_value == pytest.approx(0.548, rel=1e-6)
    # settle back to level on the stand (it is free in roll), then the same step
    c.step_to(6000)
    p1 = roll_rate_after_step(7000)
    assert p0 > 0.05 and 0 < p1 < 0.6 * p0, (p0, p1)
    # rejected values: NaN, negative inertia; unchanged and the reason is told
    for bad in (math.nan, -1.0):
        c.send(M.MAVLink_param_set_message(1, 1, b"IXX", bad, M.MAV_PARAM_TYPE_REAL32))
        st = c.wait("STATUSTEXT", 3, cond=lambda m: "IXX" in m.text)
        assert st is not None and "rejected" in st.text
        pv = c.wait("PARAM_VALUE", 3, cond=lambda m: m.param_id == "IXX")
        assert pv.param_value == pytest.approx(0.548, rel=1e-6)
    # idempotent: setting the same value twice gives the same answer
    for _ in range(2):
        c.send(M.MAVLink_param_set_message(1, 1, b"SIM_DIST_MX", 0.5, M.MAV_PARAM_TYPE_REAL32))
        pv = c.wait("PARAM_VALUE", 3, cond=lambda m: m.param_id == "SIM_DIST_MX")
        assert pv.param_value == 0.5 and pv.param_index == count - len(VEHICLE_PARAMS)


def test_roll_step_shows_within_two_frames(spawn):
    vp, c = spawn("--lockstep", "--stand", "roll")
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.override(ch1=1500, ch2=1500, ch3=1400, ch4=1500)
    c.step_to(1000)
    for pwm, sign in ((1700, +1), (1300, -1)):
        c.override(ch1=1500)
        base = [m for m in c.step_to(3000 if sign > 0 else 6000) if m.get_type() == "ATTITUDE"][-1]
        t0 = base.time_boot_ms
        c.override(ch1=pwm)
        out = c.step_to(t0 + 40)
        att = {m.time_boot_ms: m for m in out if m.get_type() == "ATTITUDE"}
        assert sign * (att[t0 + 40].rollspeed - base.rollspeed) > 0.05
        assert sign * (att[t0 + 20].rollspeed - base.rollspeed) > 0.0
        rc = [m for m in out if m.get_type() == "RC_CHANNELS"][-1]
        assert rc.chan1_raw == pwm


def test_override_semantics_and_timeout_failsafe(spawn):
    vp, c = spawn("--lockstep")
    c.step_to(100)

    def rc_after(t_ms):
        out = c.step_to(t_ms)
        return [m for m in out if m.get_type() == "RC_CHANNELS"][-1]

    c.override(ch1=1600, ch3=1500, ch9=1700)
    rc = rc_after(200)
    assert (rc.chan1_raw, rc.chan3_raw, rc.chan9_raw) == (1600, 1500, 1700)
    # ch1-8: UINT16_MAX ignores (kept), 0 releases; ch9-18: 0 and UINT16_MAX ignore, UINT16_MAX-1 releases
    vals = [65535, 65535, 0] + [65535] * 5 + [0] + [0] * 9
    c.send(M.MAVLink_rc_channels_override_message(1, 1, *vals))
    rc = rc_after(300)
    assert (rc.chan1_raw, rc.chan3_raw, rc.chan9_raw) == (1600, 1000, 1700)
    vals[8] = 65534
    c.send(M.MAVLink_rc_channels_override_message(1, 1, *vals))
    rc = rc_after(400)
    assert rc.chan9_raw == 65535          # released: no longer in use (the vehicle flies ch1-8)
    # out of range: 2100 clamps to 2000; 5000 is ignored; both counted
    c.override(ch1=2100)
    assert rc_after(500).chan1_raw == 2000
    c.override(ch1=5000)
    assert rc_after(600).chan1_raw == 2000
    # another target system: ignored
    c.send(M.MAVLink_rc_channels_override_message(5, 1, 1100, *([65535] * 7), *([0] * 10)))
    assert rc_after(700).chan1_raw == 2000
    # MANUAL_CONTROL: y roll, x pitch forward (nose down = ch2 low), z collective 0..1000
    c.send(M.MAVLink_manual_control_message(1, 500, -1000, 250, 32767, 0))
    rc = rc_after(800)
    assert rc.chan2_raw == 1250 and rc.chan1_raw == 1000 and rc.chan3_raw == 1250
    # timeout: 3 s of simulation time after the last override
    out = c.step_to(3700)
    assert not [m for m in out if m.get_type() == "STATUSTEXT" and "timeout" in m.text]
    out = c.step_to(4000)
    st = [m for m in out if m.get_type() == "STATUSTEXT" and "timeout" in m.text]
    assert st and st[0].severity == M.MAV_SEVERITY_CRITICAL
    rc = [m for m in out if m.get_type() == "RC_CHANNELS"][-1]
    assert (rc.chan1_raw, rc.chan2_raw, rc.chan3_raw, rc.chan4_raw) == (1500, 1500, 1000, 1500)
    assert "failsafe" in vp.log().lower() or "timeout" in vp.log().lower()
    c.override(ch1=1550)
    out = c.step_to(4100)
    assert [m for m in out if m.get_type() == "STATUSTEXT" and "regained" in m.text]


def test_tcp_server_and_listen_port(spawn, udp_port):
    listen = udp_port()
    vp, c = spawn("--listen", f"udp:127.0.0.1:{listen}", tcp=True)
    # TCP client gets the stream and answers
    s = socket.create_connection(("127.0.0.1", vp.tcp_port), timeout=5)
    mav = M.MAVLink(None, 250, 190)
    mav.robust_parsing = True
    s.sendall(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                             M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0).pack(mav))
    seen = set()
    end = time.monotonic() + 10
    s.settimeout(0.5)
    while time.monotonic() < end and not {"HEARTBEAT", "ATTITUDE", "COMMAND_ACK", "HOME_POSITION"} <= seen:
        try:
            data = s.recv(65536)
        except socket.timeout:
            continue
        for m in mav.parse_buffer(data) or []:
            seen.add(m.get_type())
    s.close()
    assert {"HEARTBEAT", "ATTITUDE", "COMMAND_ACK", "HOME_POSITION"} <= seen
    # a peer writing to the --listen port gets answers and the stream
    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    u.settimeout(0.5)
    umav = M.MAVLink(None, 251, 190)
    u.sendto(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(umav), ("127.0.0.1", listen))
    got = set()
    end = time.monotonic() + 10
    while time.monotonic() < end and "ATTITUDE" not in got:
        try:
            data, _ = u.recvfrom(65535)
        except socket.timeout:
            continue
        got |= {m.get_type() for m in (umav.parse_buffer(data) or [])}
    u.close()
    assert "ATTITUDE" in got
    assert "connected" in vp.log()


def test_sigkill_leaves_readable_tlog(spawn, tmp_path):
    tlog = tmp_path / "killed.tlog"
    vp, c = spawn("--tlog", str(tlog), "--speedup", "2")
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    # 8 s of simulation time (4 s of wall time at 2x on an idle machine), then the latest ATTITUDE received
    last = c.wait("ATTITUDE", 60.0, cond=lambda m: m.time_boot_ms >= 8000).time_boot_ms
    last = max([last] + [m.time_boot_ms for m in c.collect(0.3, types=("ATTITUDE",))])
    vp.proc.send_signal(signal.SIGKILL)
    vp.proc.wait(5)
    stats = {}
    log = read_tlog(tlog, stats=stats)
    assert stats["corrupt_bytes"] == 0
    t = log["ATTITUDE"]["time_boot_ms"]
    # complete up to its last second: no gaps, and at most ~1 s (2 s sim at 2x) before the kill
    assert np.all(np.diff(t) == 20)
    assert t[0] == 0 and t[-1] >= last - 2500
    assert "COMMAND_LONG" in log and log["COMMAND_LONG"]["_srcSystem"][0] == 255
    # pymavlink reads it too
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(tlog), dialect="common")
    n = 0
    while n < 100000:
        m = mlog.recv_match(type="ATTITUDE")
        if m is None:
            break
        n += 1
    assert n == len(t)


def test_lockstep_is_deterministic(spawn, tmp_path):
    logs = []
    for k in range(2):
        path = tmp_path / f"ls{k}.tlog"
        vp, c = spawn("--lockstep", "--tlog", str(path), "--seed", "3")
        c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        c.override(ch1=1500, ch2=1500, ch3=1450, ch4=1500)
        c.step_to(1000)
        c.override(ch1=1650)
        c.step_to(2000)
        vp.stop()
        logs.append(read_tlog(path))
    a, b = logs
    for name in ("ATTITUDE", "LOCAL_POSITION_NED", "SIM_STATE"):
        n = min(len(a[name]["_time_s"]), len(b[name]["_time_s"]))
        assert n >= 100
        for field in ("roll",) if name != "LOCAL_POSITION_NED" else ("z",):
            np.testing.assert_array_equal(a[name][field][:n], b[name][field][:n])


def test_two_vehicles_side_by_side(spawn):
    va, a = spawn("--sysid", "1")
    vb, b = spawn("--sysid", "2")
    assert a.wait("HEARTBEAT", 3).get_srcSystem() == 1
    assert b.wait("HEARTBEAT", 3).get_srcSystem() == 2
    b.send(M.MAVLink_command_long_message(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    ack = b.wait("COMMAND_ACK", 5)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and ack.get_srcSystem() == 2
    assert b.wait("HEARTBEAT", 3, cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert a.wait("HEARTBEAT", 3, cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
