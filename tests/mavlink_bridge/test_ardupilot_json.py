"""ArduPilot's JSON physics interface (``heli-sitl run --ardupilot-json``).

The client here is written from ArduPilot's libraries/SITL/examples/JSON/readme.md:
binary servo packets ``<HHI16H`` (magic 18458) or ``<HHI32H`` (magic 29569) to the
backend's UDP port, one JSON line back per packet. The physics is checked against
a Simulator flown in-process with the same commands (the same physics: an oracle).
The integration test flies a real ``arducopter-heli`` when one is available.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from heli_sitl.cli import main
from mavlink_bridge.ardupilot_json import (
    MAGIC_16,
    MAGIC_32,
    PACKET_16,
    PACKET_32,
    JsonBackend,
    JsonServer,
    Linkage,
    OutputMap,
    SwashDemix,
    swash_mix,
)
from sitl.errors import ParamError
from sitl.params import load_params
from sitl.simulator import Simulator

REPO = Path(__file__).resolve().parents[2]
RATE = 1200
DISARMED = [1460, 1460, 1460, 1500, 1500, 1500, 1500, 1000]
#: all three swash servos raised (collective up), tail against the torque, rotor running
CLIMB = [1800, 1800, 1800, 1970, 1500, 1500, 1500, 1700]


def packet(frame: int, pwm, rate: int = RATE, channels: int = 16) -> bytes:
    p = list(pwm) + [1500] * (channels - len(pwm))
    if channels == 32:
        return PACKET_32.pack(MAGIC_32, rate, frame, *p)
    return PACKET_16.pack(MAGIC_16, rate, frame, *p)


class Client:
    """ArduPilot's side of the link: an ephemeral UDP port that sends servo packets."""

    def __init__(self, address):
        self.address = address
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)

    def exchange(self, data: bytes) -> bytes:
        self.sock.sendto(data, self.address)
        reply, _ = self.sock.recvfrom(65535)
        return reply

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.address)

    def close(self):
        self.sock.close()


@pytest.fixture(scope="module")
def backend_server():
    """One backend on a free loopback port, served on a thread (stopped and joined at the end)."""
    backend = JsonBackend(seed=0)
    server = JsonServer(backend, "127.0.0.1", 0)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        yield backend, server
    finally:
        server.stop.set()
        thread.join(5)
        server.close()


@pytest.fixture
def client(backend_server):
    c = Client(backend_server[1].address)
    yield c
    c.close()


def _dcm(phi, theta, psi) -> np.ndarray:
    """R_IB (body to NED) of ZYX Euler angles."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
                     [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
                     [-st, sf * ct, cf * ct]])


def _line(reply: bytes) -> dict:
    assert reply.endswith(b"\n") and reply.count(b"\n") == 1
    text = reply.decode()
    assert ": " not in text and " " not in text          # ArduPilot's parser fails on a space after the colon
    return json.loads(text)


def test_protocol_disarmed_climb_and_oracle(backend_server, client):
    backend, _ = backend_server
    n_rest, n_climb = 120, 1800
    stamps = []
    for f in range(n_rest):
        d = _line(client.exchange(packet(f, DISARMED)))
        stamps.append(d["timestamp"])
        # a repeated frame count is answered again, without stepping
        if f % 40 == 0:
            again = _line(client.exchange(packet(f, DISARMED)))
            assert again == d
    assert np.allclose(np.diff(stamps), 1 / RATE, rtol=0, atol=1e-12) and abs(stamps[0] - 1 / RATE) < 1e-12
    assert set(d) >= {"timestamp", "imu", "position", "velocity", "quaternion", "attitude"}
    assert np.allclose(d["imu"]["accel_body"], [0, 0, -9.8], atol=1e-9)      # g of the parameter file
    assert np.allclose(d["imu"]["gyro"], 0, atol=1e-12)
    assert np.allclose(d["position"], 0, atol=1e-9) and np.allclose(d["velocity"], 0, atol=1e-9)
    assert np.allclose(d["quaternion"], [1, 0, 0, 0], atol=1e-12)
    assert backend.counters.repeats == 3 and backend.counters.frames == n_rest

    heights = []
    for f in range(n_rest, n_rest + n_climb):
        d = _line(client.exchange(packet(f, CLIMB)))
        heights.append(-d["position"][2])
    assert abs(d["timestamp"] - (n_rest + n_climb) / RATE) < 1e-9
    assert heights[-1] > 3.0 and heights[-1] > heights[len(heights) // 2] > heights[0]   # it climbs

    # the oracle: the same physics, flown in-process with the commands of the documented linkage
    k = Linkage()
    params = load_params()
    sim = Simulator(params.with_values({"sim.dt_averaged_s": 1 / RATE}), seed=0)
    home = sim.truth().pos_I_m.copy()

    def commands(swash_us, tail_us):
        return [0.0, 0.0, (swash_us - k.collective_zero_us) * k.collective_deg_per_us,
                (tail_us - k.tail_zero_us) * k.tail_deg_per_us]

    assert np.allclose(commands(1460, 1500), [0, 0, -2.0, 0], atol=1e-12)      # copter-heli.parm: 1460 us = -2 deg
    sim.set_commands(commands(1460, 1500))
    for _ in range(n_rest):
        sim.step(1 / RATE)
    sim.armed = True
    sim.set_commands(commands(1800, 1970))
    for _ in range(n_climb - 1):
        sim.step(1 / RATE)
    v_before = sim.truth().vel_I_m_s
    sim.step(1 / RATE)
    t = sim.truth()
    assert np.allclose(d["position"], t.pos_I_m - home, rtol=0, atol=1e-9)
    assert np.allclose(d["velocity"], t.vel_I_m_s, rtol=0, atol=1e-9)
    assert np.allclose(d["quaternion"], t.quat_IB, rtol=0, atol=1e-9)
    assert np.allclose(d["attitude"], t.euler_rad, rtol=0, atol=1e-9)
    assert np.allclose(d["imu"]["gyro"], t.omega_B_rad_s, rtol=0, atol=1e-9)
    # the accelerometer: the specific force of the mean acceleration over the last step (body axes) ...
    R = _dcm(*t.euler_rad)
    f_mean = R.T @ ((t.vel_I_m_s - v_before) * RATE - [0, 0, 9.8])
    assert np.allclose(d["imu"]["accel_body"], f_mean, rtol=0, atol=1e-6)
    # ... which is the simulator's instantaneous specific force to within the change over one 1/1200 s step
    assert np.allclose(d["imu"]["accel_body"], t.accel_B_m_s2, rtol=0, atol=0.05)

    # a 32-channel packet (SERVO_32_ENABLE) is the next frame as well
    d32 = _line(client.exchange(packet(n_rest + n_climb, CLIMB, channels=32)))
    assert abs(d32["timestamp"] - d["timestamp"] - 1 / RATE) < 1e-9

    # ArduPilot restarted: the frame count goes backwards, the helicopter is back at rest at time zero
    d0 = _line(client.exchange(packet(0, DISARMED)))
    assert abs(d0["timestamp"] - 1 / RATE) < 1e-12 and np.allclose(d0["position"], 0, atol=1e-9)
    assert backend.counters.restarts == 1


def test_garbage_is_counted_and_ignored(backend_server, client):
    backend, _ = backend_server
    before = backend.summary()
    good = packet(0, DISARMED)
    for junk in (b"", b"\x00", good[:-1], good + b"\x00", b"x" * 100, b"{\"timestamp\":1}\n" * 3):
        client.send(junk)
    client.send(struct.pack("<HHI16H", 12345, RATE, 5, *[1500] * 16))       # wrong magic
    client.send(struct.pack("<HHI32H", MAGIC_16, RATE, 5, *[1500] * 32))    # 16-channel magic, 32-channel size
    client.send(packet(5, DISARMED, rate=0))                                # no frame rate
    client.send(packet(3, [65535] * 16))                                    # absurd PWM: clamped by the physics
    reply = client.sock.recvfrom(65535)[0]        # the only answer is the last packet's
    d = _line(reply)
    assert all(math.isfinite(x) for x in d["position"])
    after = backend.summary()
    assert after["bad_size"] - before["bad_size"] == 6
    assert after["bad_magic"] - before["bad_magic"] == 2
    assert after["bad_rate"] - before["bad_rate"] == 1
    client.sock.settimeout(0.05)
    with pytest.raises(socket.timeout):
        client.sock.recvfrom(65535)


def test_non_finite_state_never_leaves(caplog, monkeypatch):
    backend = JsonBackend(seed=0)
    backend.handle(packet(0, DISARMED))
    sim = backend.sim
    real = type(sim).state.fget
    calls = {"n": 0}

    def poisoned(self):
        calls["n"] += 1
        x = real(self)
        if calls["n"] == 1:
            x[4] = math.nan
        return x

    monkeypatch.setattr(type(sim), "state", property(poisoned))
    with caplog.at_level(logging.WARNING, logger="heli_sitl.ardupilot_json"):
        reply = backend.handle(packet(1, CLIMB))         # (new outputs: stepped, not parked)
    assert b"nan" not in reply.lower() and b"inf" not in reply.lower()
    assert backend.counters.blowups == 1 and "non-finite" in caplog.text
    assert all(math.isfinite(x) for x in _line(reply)["velocity"])


def test_h3_120_mix_hand_calculation_and_inverse():
    k = Linkage()
    c30 = math.cos(math.radians(30))
    # ArduPilot's mix: servo = collective + 0.45 (cos(az + 90) roll + cos(az) pitch), 1000 us of travel
    assert np.allclose(swash_mix(0.5, 0, 0, k), [1500, 1500, 1500])
    assert np.allclose(swash_mix(0.5, 1, 0, k), [1500 + 450 * c30, 1500 - 450 * c30, 1500])   # roll right: left up
    assert np.allclose(swash_mix(0.5, 0, 1, k), [1725, 1725, 1050])                            # nose up: rear down
    assert np.allclose(swash_mix(0.46, 0, 0, k), [1460, 1460, 1460])                           # disarmed collective
    rng = np.random.default_rng(3)
    for linkage in (k, Linkage(servo_azimuth_deg=(-45.0, 45.0, 180.0), phase_deg=7.0,
                               servo_trim_us=(1480.0, 1515.0, 1502.0), servo_reversed=(False, True, False),
                               collective_reversed=True)):
        demix = SwashDemix(linkage)
        for _ in range(20):
            x = (rng.uniform(0.2, 0.8), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
            assert np.allclose(demix(swash_mix(*x, linkage)), x, rtol=0, atol=1e-12)
    # the linkage: full ArduPilot cyclic at H_CYC_MAX 2500 (r = 2500/4500) is the model's full stick, 6 mm
    cmd, running = OutputMap(k)(tuple(list(swash_mix(0.5, 2500 / 4500, 0, k)) + [1500, 1500, 1500, 1500, 1000]))
    assert np.allclose(cmd[:2], [0.006, 0.0]) and not running
    cmd, running = OutputMap(k)(tuple(DISARMED[:7] + [1200]))
    assert np.allclose(cmd, [0, 0, -2.0, 0]) and running
    with pytest.raises(ParamError, match="azimuths"):
        Linkage(servo_azimuth_deg=(0.0, 0.0, 180.0))


def test_cli_run_ardupilot_json_and_option_errors(tmp_path, capsys):
    # the console script's entry point end to end, in-process on a thread (a process would spend
    # most of this test's budget importing): a free port, answering until its --duration
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    ready = tmp_path / "ready"
    result = {}
    argv = ["run", "--ardupilot-json", f"127.0.0.1:{port}", "--duration", str(10 / RATE), "--json", "--quiet",
            "--ready-file", str(ready)]
    thread = threading.Thread(target=lambda: result.update(rc=main(argv)), daemon=True)
    thread.start()
    c = Client(("127.0.0.1", port))
    try:
        end = time.monotonic() + 30
        while not ready.exists() and thread.is_alive() and time.monotonic() < end:
            time.sleep(0.02)
        assert ready.exists(), capsys.readouterr().err
        stamps = [_line(c.exchange(packet(f, DISARMED)))["timestamp"] for f in range(10)]
        thread.join(10)
    finally:
        c.close()
    assert not thread.is_alive() and result["rc"] == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 10 and summary["physics_step_s"] == pytest.approx(1 / RATE)
    assert stamps[-1] == pytest.approx(10 / RATE)
    # the MAVLink vehicle's options do not mix with it: one line, no traceback
    assert main(["run", "--ardupilot-json", "--out", "udp:127.0.0.1:14550", "--lockstep"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "--lockstep" in err and "Traceback" not in err


def test_parked_answers_as_the_physics_stepped_every_frame():
    """On the skids with the rotor stopped the sent state is the skid clamp's: the backend answers without
    integrating (rest_frames) and integrates the deferred steps in one call when the outputs change. The
    oracle: the same simulator stepped every frame with the same commands, bit for bit, through ArduPilot's
    1 us flicker of its outputs while disarmed, a rest, and a climb."""
    backend = JsonBackend(seed=0)
    outputs = OutputMap(Linkage())
    sim = Simulator(load_params().with_values({"sim.dt_averaged_s": 1 / RATE}), seed=0)
    home = sim.truth().pos_I_m.copy()
    frame = 0
    flicker = [1459] + DISARMED[1:3] + [1499] + DISARMED[4:]

    def fly(pwm, n):
        nonlocal frame
        cmd, running = outputs(tuple(pwm + [1500] * (16 - len(pwm))))
        sim.set_commands(cmd)
        sim.armed = running
        for _ in range(n):
            d = _line(backend.handle(packet(frame, pwm)))
            sim.step(1 / RATE)
            frame += 1
            assert d["timestamp"] == pytest.approx(frame / RATE, abs=1e-12)
        t = sim.truth()
        assert np.allclose(d["position"], t.pos_I_m - home, rtol=0, atol=1e-9)
        assert np.allclose(d["velocity"], t.vel_I_m_s, rtol=0, atol=1e-9)
        assert np.allclose(d["quaternion"], t.quat_IB, rtol=0, atol=1e-9)
        assert d["imu"]["accel_body"] == [0, 0, -9.8] or not sim.landed
        return d

    for k in range(12):                             # 1.5 s of flicker: each change is stepped, the rest parked
        fly(flicker if k % 2 else DISARMED, RATE // 8)
    assert backend.counters.rest_frames == 12 * (RATE // 8 - 1)
    fly(DISARMED, RATE)
    assert backend.counters.rest_frames == 12 * (RATE // 8 - 1) + RATE - 1
    climb = fly(CLIMB, RATE)                        # the rotor runs: not parked, every step integrated
    assert backend.counters.rest_frames == 12 * (RATE // 8 - 1) + RATE - 1
    assert -climb["position"][2] > 0.1
    assert backend.sim.time_s == pytest.approx(sim.time_s, abs=1e-12)
    assert np.array_equal(backend.sim.state, sim.state)
    # with wind the skids need not hold: never parked
    windy = JsonBackend(load_params().with_values({"effects.wind.enabled": True}), seed=0)
    for f in range(200):
        windy.handle(packet(f, DISARMED))
    assert windy.counters.rest_frames == 0


def test_server_answers_parked_frames_as_the_backend_does():
    """The server's loop answers parked frames itself (JsonBackend.parked_next / commit_parked): byte for
    byte the lines of the backend's own handle(), through flicker, a repeat, a lost frame and a climb."""
    served = JsonBackend(seed=0)
    oracle = JsonBackend(seed=0)
    server = JsonServer(served, "127.0.0.1", 0)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    c = Client(server.address)
    flicker = [1459] + DISARMED[1:]
    frames = ([(f, DISARMED) for f in range(300)] + [(f, flicker) for f in range(300, 310)]
              + [(309, flicker)] + [(f, DISARMED) for f in range(310, 400)] + [(f, DISARMED) for f in range(402, 500)]
              + [(f, CLIMB) for f in range(500, 600)] + [(f, DISARMED) for f in range(600, 700)])
    try:
        for f, pwm in frames:
            assert c.exchange(packet(f, pwm)) == oracle.handle(packet(f, pwm)), f"frame {f}"
    finally:
        c.close()
        server.stop.set()
        thread.join(5)
        server.close()
    a, b = served.summary(), oracle.summary()
    assert a == b and a["rest_frames"] > 400 and a["repeats"] == 1 and a["lost_frames"] == 2


def test_stub_answers_each_frame_with_its_timestamp():
    """The bench's do-nothing physics (the floor of the exchange) speaks the protocol ArduPilot parses."""
    from mavlink_bridge.bench import json_stub

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    result = {}
    thread = threading.Thread(target=lambda: result.update(n=json_stub(port, max_frames=5)), daemon=True)
    thread.start()
    c = Client(("127.0.0.1", port))
    try:
        time.sleep(0.05)
        replies = []
        for f in (0, 1, 2, 10):
            replies.append(_line(c.exchange(packet(f, DISARMED, rate=400))))
        c.send(b"x")                                # too short: not answered
        replies.append(_line(c.exchange(packet(11, DISARMED, rate=400))))
        thread.join(5)
    finally:
        c.close()
    assert [r["timestamp"] for r in replies] == [1 / 400, 2 / 400, 3 / 400, 11 / 400, 12 / 400]
    assert replies[0]["imu"]["accel_body"] == [0, 0, -9.8] and result["n"] == 5


# -- a real ArduPilot ------------------------------------------------------------------------------------------


def _ardupilot_binary() -> str | None:
    path = os.environ.get("HELI_SITL_ARDUPILOT") or shutil.which("arducopter-heli")
    return path if path and os.access(path, os.X_OK) else None


def _doc_parameter_file() -> str:
    text = (REPO / "docs" / "ardupilot.md").read_text()
    m = re.search(r"```\n(# heli-sitl model .*?)```", text, re.S)
    assert m, "docs/ardupilot.md has the generated parameter file"
    return m.group(1)


def test_doc_parameter_file_is_the_generated_one():
    """The TradHeli file in docs/ardupilot.md is what ``heli-sitl ardupilot params`` writes for the
    shipped model, and describes the backend's default linkage."""
    from mavlink_bridge.ardupilot_params import parameter_file

    text = _doc_parameter_file()
    assert text == parameter_file()
    params = dict(line.split()[:2] for line in text.splitlines() if line.strip() and not line.startswith("#"))
    k = Linkage()
    assert int(float(params["H_SW_TYPE"])) == 3 and int(float(params["H_TAIL_TYPE"])) == 0
    for pwm, ang in (("H_COL_MIN", "H_COL_ANG_MIN"), ("H_COL_MAX", "H_COL_ANG_MAX")):
        deg = (float(params[pwm]) - k.collective_zero_us) * k.collective_deg_per_us
        assert deg == pytest.approx(float(params[ang]), abs=0.0005)


@pytest.mark.ardupilot
@pytest.mark.timeout(1200)
@pytest.mark.skipif(_ardupilot_binary() is None,
                    reason="no ArduPilot SITL binary: set HELI_SITL_ARDUPILOT to arducopter-heli or put it on PATH "
                           "(docs/ardupilot.md says how to build it)")
def test_real_arducopter_heli_flies_the_model():
    """At speedup 1, ArduPilot arms in STABILIZE with the interlock low, runs the rotor up, takes off in
    GUIDED, hovers 20 s within 0.5 m of a fresh reference in LOITER, lands and disarms
    (the harness and phases of scenarios.ardupilot; the whole sequence: tests/scenarios/test_ardupilot.py)."""
    from scenarios.ardupilot import (
        FlightPlan,
        Harness,
        arm_and_runup,
        free_instance,
        fresh_position,
        land,
        loiter_hold,
        prearm,
        takeoff,
    )

    plan = FlightPlan()
    with Harness(_ardupilot_binary(), speedup=1, instance=free_instance(20)) as h:   # apart from tests/scenarios'
        phases = [prearm(h.link, plan.prearm_timeout_s)]
        home = fresh_position(h.link)
        for phase in (arm_and_runup, takeoff, loiter_hold):
            phases.append(phase(h.link, plan))
        phases.append(land(h.link, plan, home))
    assert h.ardupilot.poll() is not None and h.physics.poll() is not None
    report = [p.to_dict() for p in phases]
    assert all(p.passed for p in phases), report
    assert phases[3].metrics["position_hold_max_m"] <= 0.5, report
