"""The Vehicle core in-process: a real Vehicle and real Links whose wire is a Python list."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.endpoints import Link
from mavlink_bridge.vehicle import Vehicle

M = mavlink2


class Wire:
    """Both ends of an in-memory link: the vehicle's Link and a ground station's MAVLink."""

    def __init__(self, vehicle: Vehicle, sysid=255, compid=190, key=None):
        self.packets: list[bytes] = []
        self.link = Link("test", vehicle.sysid, vehicle.compid, key, self._sent)
        vehicle.links.append(self.link)
        self.vehicle = vehicle
        self.gcs = M.MAVLink(None, sysid, compid)
        self.gcs.robust_parsing = True
        self.rx = M.MAVLink(None, 0, 0)
        self.rx.robust_parsing = True

    def _sent(self, buf: bytes) -> bool:
        self.packets.append(buf)
        return True

    def send(self, msg, mav=None) -> None:
        mav = mav or self.gcs
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        self.vehicle.receive(self.link, buf)

    def received(self, msg_type=None) -> list:
        self.link.flush()  # Link queues packets until the vehicle loop flushes them
        out = []
        for buf in self.packets:
            for m in self.rx.parse_buffer(buf) or []:
                if msg_type is None or m.get_type() == msg_type:
                    out.append(m)
        self.packets.clear()
        return out


def _override(w, **ch):
    vals = [65535] * 8 + [0] * 10
    for k, v in ch.items():
        vals[int(k[2:]) - 1] = v
    w.send(M.MAVLink_rc_channels_override_message(1, 1, *vals))


def test_manual_control_x_forward_pitches_nose_down():
    v = Vehicle(stand="pitch")
    w = Wire(v)
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    w.send(M.MAVLink_manual_control_message(1, 0, 0, 400, 0, 0))
    v.advance_to(1_000_000)
    q0 = v.telemetry().truth.omega_B_rad_s[1]
    w.send(M.MAVLink_manual_control_message(1, 600, 0, 400, 0, 0))    # stick forward
    assert v.sim.sticks()["pitch"] == pytest.approx(-0.6)
    v.advance_to(1_200_000)
    assert v.telemetry().truth.omega_B_rad_s[1] - q0 < -0.05             # nose-down pitch rate
    # INT16_MAX releases an axis (back to its failsafe value), out-of-range values are clamped and counted
    w.send(M.MAVLink_manual_control_message(1, 32767, 5000, 400, 0, 0))
    assert v.sim.sticks()["pitch"] == 0.0 and v.sim.sticks()["roll"] == 1.0
    assert v.counters["manual_out_of_range"] == 1
    w.send(M.MAVLink_manual_control_message(3, 0, 0, 0, 0, 0))        # for system 3
    assert v.counters["other_target"] == 1 and v.sim.sticks()["roll"] == 1.0


def test_disturbance_parameters_push_the_vehicle():
    v = Vehicle(stand="roll")
    w = Wire(v)
    w.send(M.MAVLink_param_set_message(1, 1, b"SIM_DIST_MX", 0.4, M.MAV_PARAM_TYPE_REAL32))
    pv = w.received("PARAM_VALUE")
    assert pv and pv[-1].param_id == "SIM_DIST_MX" and pv[-1].param_value == pytest.approx(0.4)
    v.advance_to(300_000)
    p = v.telemetry().truth.omega_B_rad_s[0]
    # 0.4 N m on I_xx = 0.137 kg m^2 (disarmed: no rotor) for 0.3 s: p ~ 0.4 / 0.137 * 0.3 = 0.88 rad/s
    assert p == pytest.approx(0.4 / 0.137 * 0.3, rel=0.15)
    w.send(M.MAVLink_param_set_message(1, 1, b"SIM_DIST_FZ", math.nan, M.MAV_PARAM_TYPE_REAL32))
    st = [m.text for m in w.received("STATUSTEXT")]
    assert any("SIM_DIST_FZ" in t and "finite" in t for t in st)
    assert v.counters["param_rejected"] == 1 and v.counters["nonfinite"] == 1


def test_nothing_non_finite_is_ever_sent():
    v = Vehicle()
    w = Wire(v)
    v.advance_to(100_000)
    w.received()
    v.sim._x[:] = np.nan      # provoke a blow-up from outside (nothing in the API can)
    v.advance_to(500_000)
    msgs = w.received()
    assert v.counters["blowups"] >= 1
    assert any(m.get_type() == "STATUSTEXT" and m.severity == M.MAV_SEVERITY_CRITICAL for m in msgs)
    for m in msgs:
        for name in m.get_fieldnames():
            val = getattr(m, name)
            for x in (val if isinstance(val, list) else [val]):
                if isinstance(x, float):
                    assert math.isfinite(x), (m.get_type(), name)
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    assert att and att[-1].time_boot_ms == 500          # the stream goes on after the reset


def test_gcs_restriction_statustext_chunks_and_counters():
    v = Vehicle(gcs_sysid=200)
    w = Wire(v, sysid=255)
    _override(w, ch1=1700)
    assert v.pwm_in_use()[1] == 1500 and v.counters["gcs_denied"] == 1
    w2 = Wire(v, sysid=200)
    _override(w2, ch1=1700)
    assert v.pwm_in_use()[1] == 1700
    w.received()
    v.statustext(M.MAV_SEVERITY_INFO, "x" * 120)
    chunks = w.received("STATUSTEXT")
    assert [c.chunk_seq for c in chunks] == [0, 1, 2] and len({c.id for c in chunks}) == 1 and chunks[0].id > 0
    assert "".join(c.text for c in chunks) == "x" * 120
    v.advance_to(1_000_000)
    nvi = {m.name: m.value for m in w.received("NAMED_VALUE_INT")}
    assert nvi == {"RX_GCSDENY": 1}


def test_unsigned_and_wrongly_signed_input_dropped_when_signing():
    key = bytes(range(32))
    v = Vehicle(signing_key=key)
    w = Wire(v, key=key)
    _override(w, ch1=1800)                                   # unsigned
    assert v.pwm_in_use()[1] == 1500 and v.counters["unsigned"] == 1
    bad = M.MAVLink(None, 255, 190)
    bad.signing.secret_key = bytes(32)
    bad.signing.sign_outgoing = True
    w.send(M.MAVLink_rc_channels_override_message(1, 1, 1800, *([65535] * 7), *([0] * 10)), bad)
    assert v.pwm_in_use()[1] == 1500 and v.counters["bad_signature"] == 1
    good = M.MAVLink(None, 255, 190)
    good.signing.secret_key = key
    good.signing.sign_outgoing = True
    good.signing.link_id = 3
    good.signing.timestamp = 0                                 # a stream from 2015: replay-protected, dropped
    w.send(M.MAVLink_rc_channels_override_message(1, 1, 1800, *([65535] * 7), *([0] * 10)), good)
    assert v.pwm_in_use()[1] == 1500 and v.counters["bad_signature"] == 2
    good.signing.link_id = 4
    good.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
    w.send(M.MAVLink_rc_channels_override_message(1, 1, 1800, *([65535] * 7), *([0] * 10)), good)
    assert v.pwm_in_use()[1] == 1800
    # unsigned reads are answered
    w.received()
    w.send(M.MAVLink_param_request_read_message(1, 1, b"IXX", -1))
    assert w.received("PARAM_VALUE")


def test_ftp_every_opcode_refused_or_acked():
    v = Vehicle()
    w = Wire(v)
    for opcode in range(0, 16):
        payload = [0] * 251
        payload[0], payload[3] = opcode, opcode
        w.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))
        r = bytes(w.received("FILE_TRANSFER_PROTOCOL")[0].payload)
        assert r[0] == opcode + 1 and r[5] == opcode
        if opcode in (1, 2):
            assert r[3] == 128
        else:
            assert (r[3], r[4], r[12]) == (129, 1, 10)


def test_global_position_from_home_and_status_line():
    home = (47.0, 8.0, 400.0)
    v = Vehicle(home=home, stand="heave")
    w = Wire(v)
    from sitl import layout as L

    v.sim._x[L.X_POS:L.X_POS + 3] = (111.32, -50.0, -3.0)   # CG 111 m north, 50 m west, 3 m up (NED)
    v.advance_to(0)
    v._cache_time = -1
    v._refresh_state()
    gpi = v._global_position_int()
    m = v._meas.pos_I_m
    assert abs(m[0] - 111.32) < 0.1                        # the tracker saw it (0.5 in noise)
    assert gpi.lat == pytest.approx((47.0 + math.degrees(m[0] / 6378137.0)) * 1e7, abs=1)
    assert gpi.lon == pytest.approx((8.0 + math.degrees(m[1] / (6378137.0 * math.cos(math.radians(47))))) * 1e7,
                                    abs=1)
    up = -m[2]              # on a stand the reported position is the model's (no ground offset)
    assert gpi.relative_alt == round(up * 1000) and gpi.alt == round((400.0 + up) * 1000)
    hp = v._home_position()
    assert (hp.latitude, hp.longitude, hp.altitude) == (470000000, 80000000, 400000)
    line = v.status_line(peers=2)
    assert "disarmed" in line and "peers=2" in line and "rc r1500 p1500 c1000 y1500" in line
    del w


def test_tracker_holds_between_its_50hz_samples():
    v = Vehicle(rates_hz={"ATTITUDE": 200, "LOCAL_POSITION_NED": 100})
    w = Wire(v)
    v.advance_to(200_000)
    msgs = w.received()
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    assert [m.time_boot_ms for m in att][:5] == [0, 5, 10, 15, 20]
    rolls = [m.roll for m in att]
    # a new tracker reading every 20 ms, held in between; consecutive readings differ (noise)
    for k in range(0, 40, 4):
        assert len(set(rolls[k:k + 4])) == 1
        assert rolls[k] != rolls[k + 4]
    lpn = [m.x for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert lpn[0] == lpn[1] and lpn[1] != lpn[2]


def test_sensor_noise_parameters_take_effect_while_running():
    v = Vehicle(rates_hz={"ATTITUDE": 50})
    w = Wire(v)
    w.send(M.MAVLink_param_set_message(1, 1, b"SENS_ATT_NOISE", 0.0, M.MAV_PARAM_TYPE_REAL32))
    w.send(M.MAVLink_param_set_message(1, 1, b"SENS_POS_NOISE", 0.0, M.MAV_PARAM_TYPE_REAL32))
    w.received()
    v.advance_to(1_000_000)
    msgs = w.received()
    t = v.telemetry().truth
    att = [m for m in msgs if m.get_type() == "ATTITUDE"][-1]
    lpn = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"][-1]
    assert att.roll == pytest.approx(t.euler_rad[0], abs=1e-6) and att.pitch == pytest.approx(t.euler_rad[1], abs=1e-6)
    assert lpn.z == pytest.approx(t.pos_I_m[2], abs=1e-6)          # telemetry() is in the reported frame
    assert lpn.z == pytest.approx(v.sim.state[2] + v.ground_offset_m(), abs=1e-6)   # the model's z + 0.12 m


def test_imu_one_reading_per_instant_with_its_noise():
    """ATTITUDE's rates and HIGHRES_IMU are the same IMU reading at the same instant; against the
    noise-free SIM_STATE of that instant they differ by the configured noise (RMS over 500 frames),
    and SENS_ACC_NOISE / SENS_GYR_NOISE = 0 make them the truth."""
    v = Vehicle(stand="roll", rates_hz={"ATTITUDE": 50, "HIGHRES_IMU": 50, "SIM_STATE": 50})
    w = Wire(v)
    w.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    w.received()
    v.advance_to(10_000_000)
    msgs = w.received()
    att = {m.time_boot_ms: m for m in msgs if m.get_type() == "ATTITUDE"}
    imu = {m.time_usec // 1000: m for m in msgs if m.get_type() == "HIGHRES_IMU"}
    sim = [m for m in msgs if m.get_type() == "SIM_STATE"]
    times = sorted(set(att) & set(imu))
    assert len(times) >= 500 and len(sim) == len(imu)
    for t in times:
        assert (att[t].rollspeed, att[t].pitchspeed, att[t].yawspeed) == pytest.approx(
            (imu[t].xgyro, imu[t].ygyro, imu[t].zgyro), abs=1e-6)  # float32 on the wire
    # SIM_STATE goes out in the same frames, in time order with HIGHRES_IMU
    hi = sorted(imu.values(), key=lambda m: m.time_usec)
    gyr = np.array([[m.xgyro - s.xgyro, m.ygyro - s.ygyro, m.zgyro - s.zgyro] for m, s in zip(hi, sim, strict=True)])
    acc = np.array([[m.xacc - s.xacc, m.yacc - s.yacc, m.zacc - s.zacc] for m, s in zip(hi, sim, strict=True)])
    p = v.sim.params
    assert np.sqrt(np.mean(gyr**2)) == pytest.approx(p["sensors.gyro_noise_rad_s"], rel=0.1)
    assert np.sqrt(np.mean(acc**2)) == pytest.approx(p["sensors.accel_noise_m_s2"], rel=0.1)
    w.send(M.MAVLink_param_set_message(1, 1, b"SENS_ACC_NOISE", 0.0, M.MAV_PARAM_TYPE_REAL32))
    w.send(M.MAVLink_param_set_message(1, 1, b"SENS_GYR_NOISE", 0.0, M.MAV_PARAM_TYPE_REAL32))
    w.received()
    v.advance_to(10_500_000)
    msgs = w.received()
    hi = [m for m in msgs if m.get_type() == "HIGHRES_IMU"][-1]
    st = [m for m in msgs if m.get_type() == "SIM_STATE"][-1]
    assert (hi.xgyro, hi.zacc) == pytest.approx((st.xgyro, st.zacc), abs=1e-5)


def test_timesync_and_ping_answers():
    v = Vehicle()
    w = Wire(v)
    w.send(M.MAVLink_timesync_message(0, 12345))      # at t = 0
    ts = w.received("TIMESYNC")
    assert len(ts) == 1 and ts[0].ts1 == 12345 and ts[0].tc1 > 0
    v.advance_to(400_000)
    w.received()
    w.send(M.MAVLink_timesync_message(0, 777))
    assert w.received("TIMESYNC")[0].tc1 == 400_000_000
    w.send(M.MAVLink_timesync_message(5, 777))         # an answer to someone: not answered
    w.send(M.MAVLink_ping_message(1, 2, 3, 4))         # a ping reply for someone else: not answered
    assert not {m.get_type() for m in w.received()} & {"TIMESYNC", "PING"}
    w.send(M.MAVLink_ping_message(1, 2, 0, 0))         # a ping request: answered
    assert [m.seq for m in w.received("PING")] == [2]
