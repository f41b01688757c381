"""ArduPilot's JSON physics interface: this helicopter as the physics of ArduPilot's own SITL.

``heli-sitl run --ardupilot-json [HOST:PORT]`` (default 127.0.0.1:9002) answers
``arducopter-heli --model JSON:127.0.0.1``. ArduPilot is the autopilot; nothing
MAVLink runs here (ground stations talk to ArduPilot, tcp:5760). The protocol is
the one of ArduPilot's ``libraries/SITL/examples/JSON/readme.md``:

- in: one binary servo packet per ArduPilot physics frame, little-endian
  ``<HHI16H`` (magic 18458, frame_rate, frame_count, pwm[16]; 40 bytes) or, with
  ``SERVO_32_ENABLE``, ``<HHI32H`` (magic 29569; 72 bytes), from an ephemeral
  port; the answer goes back to the sender.
- out: one JSON line per packet, ended by ``"\\n"``, without spaces (ArduPilot's
  parser fails on ``": "``): ``timestamp`` (s), ``imu.gyro`` (rad/s, body FRD),
  ``imu.accel_body`` (specific force, m/s^2, body FRD: [0, 0, -g] at rest; the mean
  over the step just taken, so that it integrates to the velocity sent),
  ``position`` and ``velocity`` (NED, m and m/s, from the rest position on the
  ground), ``quaternion`` (w, x, y, z, body to NED) and ``attitude`` (roll, pitch,
  yaw, rad).

Lock-step: the physics advances by 1/frame_rate for each new frame_count (by k
frames when k-1 were lost); a repeated frame_count (ArduPilot re-sends after 1 s
without an answer) is answered again without stepping; a frame_count going
backwards means ArduPilot restarted, and the helicopter is put back at rest. No
wall clock is read: ArduPilot's ``--speedup`` sets the pace, and a faster-than-
real-time ArduPilot works. The physics step is the largest step not above the
parameter file's ``sim.dt_*`` that divides the frame period (1/1200 s at
ArduPilot's default 1200 Hz), so every frame ends on a physics step.

Parked: on the skids with the rotor stopped (free stand, no wind, no IMU noise) the sent state
is the skid clamp's whatever the inner states do, so frames are answered with the same line under
a new timestamp and their steps integrated in one call when ArduPilot's outputs change (bit for bit
the state of stepping every frame); the server's loop answers such frames itself. This is what an
idle ArduPilot on the ground costs (docs/ardupilot.md, "Speed").

The outputs (ArduPilot TradHeli, H_SW_TYPE 3 = H3-120 and the generic H3 with
any servo azimuths) go back to the swashplate by inverting ArduPilot's own
swash mix, then to the paper's commands through the :class:`Linkage` (the
mechanics of the simulated helicopter: servo azimuths and trims, collective and
cyclic throw, tail throw, the rotor-speed channel). docs/ardupilot.md gives the
numbers, the command lines of both sides and a TradHeli parameter file.

Hostile input: datagrams of a wrong size, magic or a zero frame rate are counted
and ignored; nothing non-finite leaves (a blow-up resets the helicopter and is
logged).
"""

from __future__ import annotations

import logging
import math
import os
import signal
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from sitl import layout as L
from sitl.errors import HeliSitlError, ParamError
from sitl.params import Params, load_params
from sitl.sensors import wrap_pi
from sitl.simulator import Simulator
from sitl.swashplate import AP_CYCLIC_FACTOR, Linkage, OutputMap, SwashDemix, mix_matrix, swash_mix  # noqa: F401 (re-exported)

log = logging.getLogger("heli_sitl.ardupilot_json")

MAGIC_16 = 18458
MAGIC_32 = 29569
PACKET_16 = struct.Struct("<HHI16H")
PACKET_32 = struct.Struct("<HHI32H")
_FRAME_COUNT = struct.Struct("<I")       # at byte 4 of both packets
DEFAULT_ADDRESS = ("127.0.0.1", 9002)
#: ArduPilot's default physics rate (SIM_RATE_HZ); the simulator is built for it before the first packet.
DEFAULT_FRAME_RATE_HZ = 1200
#: ArduPilot ignores a timestamp step of 0.1 s or more; a larger frame_count jump is stepped by this much only.
MAX_JUMP_S = 0.1
#: The JSON line, as ``json.dumps(..., separators=(",", ":"))`` would write it but 4x faster: the
#: timestamp as its exact repr, the state to 12 significant digits (ArduPilot keeps floats: 7).
#: Finite values only (checked before): then every field is a valid JSON number.
_LINE_HEAD = '{"timestamp":%r'
_LINE_TAIL = (',"imu":{"gyro":[%.12g,%.12g,%.12g],"accel_body":[%.12g,%.12g,%.12g]},'
              '"position":[%.12g,%.12g,%.12g],"velocity":[%.12g,%.12g,%.12g],'
              '"quaternion":[%.12g,%.12g,%.12g,%.12g],"attitude":[%.12g,%.12g,%.12g]}\n')
_LINE = _LINE_HEAD + _LINE_TAIL
#: the largest datagram read (a servo packet is 40 or 72 bytes; longer ones are counted as bad_size)
RECV_BYTES = 256


def _specific_force_body(vel, vel_before, dt, g, phi, theta, psi) -> list:
    """R_IB^T (dv/dt - [0, 0, g]) for ZYX Euler angles (what an accelerometer reads, body axes)."""
    ax = (vel[0] - vel_before[0]) / dt
    ay = (vel[1] - vel_before[1]) / dt
    az = (vel[2] - vel_before[2]) / dt - g
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return [ct * cp * ax + ct * sp * ay - st * az,
            (sf * st * cp - cf * sp) * ax + (sf * st * sp + cf * cp) * ay + sf * ct * az,
            (cf * st * cp + sf * sp) * ax + (cf * st * sp - sf * cp) * ay + cf * ct * az]


def physics_step(frame_rate_hz: float, base_dt_s: float) -> float:
    """The largest step not above ``base_dt_s`` that divides the frame period 1/frame_rate."""
    period = 1.0 / frame_rate_hz
    n = max(1, math.ceil(period / base_dt_s - 1e-9))
    return period / n


@dataclass
class Counters:
    frames: int = 0           # new frame counts stepped
    repeats: int = 0          # repeated frame counts answered again
    lost_frames: int = 0      # frame counts skipped (stepped over)
    restarts: int = 0         # frame count went backwards: ArduPilot restarted
    bad_size: int = 0
    bad_magic: int = 0
    bad_rate: int = 0
    blowups: int = 0
    arm_changes: int = 0
    rest_frames: int = 0      # frames answered parked on the skids, their steps integrated later in one call
    events: dict = field(default_factory=dict)


class JsonBackend:
    """The lock-stepped helicopter behind ArduPilot's JSON interface (no I/O: bytes in, bytes out).

    Parameters
    ----------
    params : Params, path or None
        Model parameters (default: the shipped Ikarus ECO file).
    linkage : Linkage
        ArduPilot outputs -> commands.
    imu_noise : bool
        False (default): the IMU fields are the noise-free truth (ArduPilot's SITL adds its own
        sensor noise, SIM_ACC_RND / SIM_GYR_RND). True: the model's IMU (its noise, bias and
        vibration effects), drawn from the simulator's IMU stream.
    """

    def __init__(self, params: "Params | str | os.PathLike | None" = None, *, fidelity: str = "averaged",
                 stand: str = "free", seed: int = 0, linkage: Linkage = Linkage(), imu_noise: bool = False):
        if isinstance(params, (str, os.PathLike)):
            params = load_params(params)
        self.base_params = params if params is not None else load_params()
        self.fidelity, self.stand, self.seed = fidelity, stand, seed
        self._dt_key = "sim.dt_blade_s" if fidelity == "blade" else "sim.dt_averaged_s"
        self.linkage = linkage
        self.outputs = OutputMap(linkage)
        self.imu_noise = imu_noise
        self.counters = Counters()
        self.frame_rate = 0
        self._build(DEFAULT_FRAME_RATE_HZ)
        # compile (or load) the kernels now, on a scratch simulator, not on ArduPilot's first frame
        scratch = Simulator(self.sim.params, fidelity=fidelity, stand=stand, seed=0)
        scratch.armed = True
        scratch.step(scratch.dt_s)
        scratch.truth()
        self._restart()

    # -- state ---------------------------------------------------------------
    def _build(self, frame_rate: int) -> None:
        base_dt = float(self.base_params[self._dt_key])
        dt = physics_step(frame_rate, base_dt)
        try:
            params = self.base_params.with_values({self._dt_key: dt})
        except ParamError:          # a step that does not divide the 20 ms tracker frame: keep the file's
            params, dt = self.base_params, base_dt
        self.sim = Simulator(params, fidelity=self.fidelity, stand=self.stand, seed=self.seed)
        self.dt_s = dt
        self.frame_rate = frame_rate
        self._home = self.sim.truth().pos_I_m.copy()
        self._g = float(params["body.g_m_s2"])
        # parked (see _line): the free stand's skid clamp holds the sent state while the rotor is stopped,
        # as long as nothing else pushes: no wind (steady or gusts), no IMU noise drawn per frame
        self._parkable = (self.stand == "free" and not params.effect_enabled("wind")
                          and self.sim.turbulence is None and not self.imu_noise)

    def _restart(self) -> None:
        """Back to rest at time zero (the start, or ArduPilot restarted)."""
        self.sim.reset(self.seed)
        self.sim.armed = False
        self._last_frame: int | None = None
        self._t_base_s = 0.0          # frame time at the last frame-rate change
        self._frames_since_base = 0
        self._steps = 0
        self._last_pwm: tuple | None = None
        self._last_line = b""
        self._vel = [0.0, 0.0, 0.0]
        self._accel = [0.0, 0.0, -self._g]
        self._tail_key: tuple | None = None    # the values the last line's tail was formatted from
        self._tail = b""
        self._rest_steps = 0                   # (the reset dropped any deferred steps)
        self._leave_rest()

    def _leave_rest(self) -> None:
        """Integrate the steps deferred while parked (in one call, with the outputs they were taken with)."""
        if self._rest_steps:
            self._count(self.sim.step(self._rest_steps * self.dt_s))
        self._rest_tail: bytes | None = None    # the line after the timestamp while parked
        self._rest_pwm = self._rest_head = b""  # the parked packet's outputs and its magic and rate
        self._rest_steps = 0                    # physics steps not yet integrated while parked

    def _count(self, events) -> bool:
        """Count and log the simulator's events; True if one was a blow-up (the helicopter is back at rest)."""
        blown = False
        for e in events:
            self.counters.events[e.kind] = self.counters.events.get(e.kind, 0) + 1
            if e.kind == "blowup":
                self.counters.blowups += 1
                log.warning("t=%.3f s: %s", e.time_s, e.text)
                blown = True
            else:
                log.info("t=%.3f s: %s", e.time_s, e.text)
        return blown

    @property
    def time_s(self) -> float:
        """Frame time: what the JSON timestamp says (ArduPilot's clock advances by its steps)."""
        return self._t_base_s + self._frames_since_base / self.frame_rate

    # -- one packet ------------------------------------------------------------
    def handle(self, data: "bytes | memoryview") -> bytes | None:
        """One datagram from ArduPilot (bytes, or a view of the server's receive buffer) -> the JSON line
        to send back (None: ignored)."""
        n = len(data)
        if n == PACKET_16.size:
            fields, magic = PACKET_16.unpack(data), MAGIC_16
        elif n == PACKET_32.size:
            fields, magic = PACKET_32.unpack(data), MAGIC_32
        else:
            self.counters.bad_size += 1
            return None
        if fields[0] != magic:
            self.counters.bad_magic += 1
            return None
        rate, frame = fields[1], fields[2]
        if rate == 0:
            self.counters.bad_rate += 1
            return None
        pwm = fields[3:]
        last = self._last_frame
        if last is not None and frame == last:
            self.counters.repeats += 1
            return self._last_line
        if last is not None and frame < last:
            self.counters.restarts += 1
            log.warning("ArduPilot restarted (frame_count %d after %d): helicopter reset to rest, time zero",
                        frame, last)
            self._restart()
            last = None
        if last is None:
            if rate != self.frame_rate and self._steps == 0:
                self._build(rate)             # nothing flown yet: the step that divides this frame period
                self._restart()
            advance = 1
        else:
            advance = frame - last
            if advance > 1:
                self.counters.lost_frames += advance - 1
                advance = min(advance, max(1, int(MAX_JUMP_S * rate)))
        if rate != self.frame_rate:       # SIM_RATE_HZ changed in flight: keep the step, rebase the clock
            log.info("ArduPilot frame rate %d Hz -> %d Hz", self.frame_rate, rate)
            self._t_base_s = self.time_s
            self._frames_since_base = 0
            self.frame_rate = rate
        self._last_frame = frame
        self._apply(pwm)
        self._frames_since_base += advance
        self.counters.frames += 1
        target = int(math.floor(self.time_s / self.dt_s + 1e-6))
        stepped_s = 0.0
        if target > self._steps:
            if self._rest_tail is not None:
                # parked: the sent state is the skid clamp's whatever the steps do, so they are deferred
                # and integrated in one call (bit for bit the same) when the outputs change
                self._rest_steps += target - self._steps
                self._steps = target
                self.counters.rest_frames += 1
                self._last_line = (_LINE_HEAD % self.time_s).encode() + self._rest_tail
                return self._last_line
            stepped_s = (target - self._steps) * self.dt_s
            self._steps = target
            if self._count(self.sim.step(stepped_s)):
                stepped_s = 0.0                # back at rest: no acceleration from the jump
        self._last_line = self._line(stepped_s)
        if self._rest_tail is not None:        # parked from the next frame: what it will look like
            self._rest_pwm, self._rest_head = bytes(data[8:]), bytes(data[:4])
        return self._last_line

    # -- parked frames answered by the server's loop ----------------------------------------------
    def parked_next(self) -> "tuple[bytes, float, int, float, bytes] | None":
        """Parked: ``(the next datagram expected, t_base_s, frames_since_base, frame_rate, line tail)``, so
        that the server answers frame k of a run of them (k = 1, 2, ...; the same magic, rate and outputs,
        the frame count one up each time) with ``_LINE_HEAD % (t_base_s + (frames_since_base + k) /
        frame_rate) + tail``, what :meth:`handle` gives, and then :meth:`commit_parked` ``(k, last line)``.
        None when not parked."""
        if self._rest_tail is None or self._last_frame is None or self._last_frame >= 0xFFFFFFFF:
            return None
        expected = self._rest_head + (self._last_frame + 1).to_bytes(4, "little") + self._rest_pwm
        return expected, self._t_base_s, self._frames_since_base, float(self.frame_rate), self._rest_tail

    def commit_parked(self, k: int, last_line: bytes) -> None:
        """The server answered ``k`` parked frames after :meth:`parked_next` (and counted them in
        :attr:`counters` as it went): the state as if :meth:`handle` had answered them."""
        if k <= 0:
            return
        self._last_frame += k
        self._frames_since_base += k
        target = int(math.floor(self.time_s / self.dt_s + 1e-6))
        self._rest_steps += target - self._steps
        self._steps = target
        self._last_line = last_line

    def _apply(self, pwm) -> None:
        if pwm == self._last_pwm:            # ArduPilot's outputs change at its 400 Hz loop, not every frame
            return
        self._leave_rest()                   # the deferred steps, with the outputs they were taken with
        self._last_pwm = pwm
        cmd, running = self.outputs(pwm)
        if running != self.sim.armed:
            self.counters.arm_changes += 1
            log.info("t=%.3f s: rotor %s (ch%d %d us)", self.time_s, "running" if running else "stopped",
                     self.linkage.rsc_channel, pwm[self.linkage.rsc_channel - 1])
            self.sim.armed = running
        if np.all(np.isfinite(cmd)):
            self.sim.set_commands(cmd)

    def _line(self, stepped_s: float) -> bytes:
        """The JSON line of the state now. ``stepped_s``: the time just stepped (0: none, or a reset).

        Read from the packed state (``Simulator.truth`` costs three times as much, at 1200 Hz). The
        accelerometer is the specific force of the mean acceleration over the step just taken,
        R^T ((v - v_before) / dt - g), so that it integrates exactly to the velocity sent; on the
        skids it is [0, 0, -g], as the simulator's truth. ``imu_noise``: the model's IMU instead.

        Parked: on the skids of the free stand with the rotor stopped (no thrust, no tail thrust: the
        kernel's ``spinning`` is off) and nothing else pushing (no wind, no disturbance, no IMU noise),
        the net vertical force is the weight, the skids hold, and each step's clamp
        (``sitl.dynamics._clamp_landed``) gives the sent state exactly: position and heading of the step
        before, zero velocity, rates, roll and pitch; the accelerometer reads [0, 0, -g]. Whatever the
        inner states do meanwhile (the collective compliance ringing out after a 1 us flicker of the
        outputs, for 2.6 s to the last bit), every frame until the outputs change or the rotor starts
        gets the same line under a new timestamp (:meth:`handle`); its steps are integrated in one call
        when the outputs change, with the outputs they were taken with, which gives the state of
        stepping every frame bit for bit (RK4 steps in one call or many are the same arithmetic).
        """
        for _ in range(2):
            x = self.sim.state
            xl = x.tolist()
            vel = xl[L.X_VEL:L.X_VEL + 3]
            phi, theta, psi = xl[L.X_EUL:L.X_EUL + 3]
            landed = self.sim.landed
            if self.imu_noise:
                imu = self.sim.measure_imu()
                gyro, accel = imu.omega_B_rad_s.tolist(), imu.accel_B_m_s2.tolist()
            else:
                gyro = xl[L.X_OMG:L.X_OMG + 3]
                if landed:
                    accel = [0.0, 0.0, -self._g]
                elif stepped_s > 0.0:
                    accel = _specific_force_body(vel, self._vel, stepped_s, self._g, phi, theta, psi)
                else:
                    accel = self._accel
            t = self.time_s
            key = (*gyro, *accel, *xl[L.X_POS:L.X_POS + 3], *vel, phi, theta, psi)
            if key != self._tail_key:
                # a new state to send (on the skids the visible state often is the last one: then the
                # last formatting is reused, which costs a third of a frame)
                h = self._home
                cr, sr = math.cos(phi / 2), math.sin(phi / 2)
                cp, sp = math.cos(theta / 2), math.sin(theta / 2)
                cy, sy = math.cos(psi / 2), math.sin(psi / 2)
                values = (*gyro, *accel, key[6] - h[0], key[7] - h[1], key[8] - h[2], *vel,
                          cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                          cr * cp * sy - sr * sp * cy, phi, theta, wrap_pi(psi))
                # one sum is finite only if every value is (a finite sum that overflows is checked one by one)
                if not (math.isfinite(sum(values)) or all(map(math.isfinite, values))) or not math.isfinite(t):
                    # non-finite: never sent; back to rest, the clock goes on
                    self.counters.blowups += 1
                    log.warning("t=%.3f s: non-finite state; helicopter reset to rest", t)
                    armed = self.sim.armed
                    self.sim.reset(self.seed)
                    self.sim.armed = armed
                    self._vel, self._accel, stepped_s = [0.0, 0.0, 0.0], [0.0, 0.0, -self._g], 0.0
                    continue
                self._tail_key, self._tail = key, (_LINE_TAIL % values).encode()
            self._vel, self._accel = vel, accel
            if landed and stepped_s > 0.0 and self._parkable and not self.sim.armed:
                self._rest_tail = self._tail

            return (_LINE_HEAD % t).encode() + self._tail
        raise HeliSitlError("the simulator gives a non-finite state at rest")   # cannot happen

    def summary(self) -> dict:
        c = self.counters
        return {"sim_time_s": self.time_s, "frame_rate_hz": self.frame_rate, "physics_step_s": self.dt_s,
                "frames": c.frames, "repeats": c.repeats, "lost_frames": c.lost_frames, "restarts": c.restarts,
                "bad_size": c.bad_size, "bad_magic": c.bad_magic, "bad_rate": c.bad_rate, "blowups": c.blowups,
                "rest_frames": c.rest_frames, "events": dict(c.events)}


class _Stopped(Exception):
    """Raised by the SIGINT/SIGTERM handler to leave a blocking receive."""


class JsonServer:
    """The UDP side: one socket, each datagram answered to its sender. No wall-clock pacing."""

    #: longest blocking wait off the main thread, so :attr:`stop` is seen while ArduPilot is silent
    #: (on the main thread the receive blocks and SIGINT/SIGTERM end it)
    POLL_S = 0.2

    def __init__(self, backend: JsonBackend, host: str = DEFAULT_ADDRESS[0], port: int = DEFAULT_ADDRESS[1]):
        self.backend = backend
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise HeliSitlError(f"--ardupilot-json {host}:{port}: cannot bind ({e.strerror or e})") from None
        self.sock.settimeout(self.POLL_S)
        self.address = self.sock.getsockname()[:2]
        self.stop = threading.Event()
        self.peer = None

    def close(self) -> None:
        self.sock.close()

    def serve(self, duration_s: float | None = None, ready_file: str | None = None) -> dict:
        """Answer ArduPilot until ``duration_s`` of simulation time, :attr:`stop`, SIGINT or SIGTERM."""
        b, sock = self.backend, self.sock
        main = threading.current_thread() is threading.main_thread()
        old = {}
        if main:
            # a blocking receive (no poll per frame); the signal handler ends it by raising
            def _stop(signum, frame):
                self.stop.set()
                raise _Stopped

            for s in (signal.SIGTERM, signal.SIGINT):
                old[s] = signal.signal(s, _stop)
            sock.settimeout(None)
        if ready_file:
            tmp = ready_file + ".tmp"
            with open(tmp, "w") as f:
                f.write(f"pid {os.getpid()}\nudp {self.address[0]}:{self.address[1]}\ntcp -\n")
            os.replace(tmp, ready_file)
        log.info("ArduPilot JSON physics on udp %s:%d (%s fidelity, stand %s, seed %d); waiting for "
                 "arducopter-heli --model JSON:%s", self.address[0], self.address[1], b.fidelity, b.stand, b.seed,
                 self.address[0] if self.address[0] not in ("0.0.0.0", "") else "127.0.0.1")
        wall0, cpu0 = time.monotonic(), time.process_time()
        # one preallocated buffer (recvfrom_into: no bytes object per datagram), the handler reading a view
        # of it; parked on the skids (JsonBackend.parked_next), the next datagram is known to the byte and its
        # answer is the parked line under the next timestamp: answered here, with locals only
        buf = bytearray(RECV_BYTES)
        view = memoryview(buf)
        recv, send, handle, stop = sock.recvfrom_into, sock.sendto, b.handle, self.stop
        limit_s = math.inf if duration_s is None else duration_s
        head, counters = _LINE_HEAD, b.counters
        park = None                          # parked: the next datagram expected and what answers it
        k, line = 0, b""
        expected = pre = post = tail = b""
        t_base, fsb, rate, frame0 = 0.0, 0, 1.0, 0
        try:
            while not stop.is_set():
                try:
                    n, addr = recv(buf)
                except socket.timeout:
                    continue
                except OSError as e:       # e.g. ICMP port unreachable of an earlier answer
                    log.debug("recv: %s", e)
                    continue
                if park is not None:
                    if view[:n] == expected:
                        k += 1
                        counters.frames += 1               # live (the rest at the end of the run)
                        counters.rest_frames += 1
                        t = t_base + (fsb + k) / rate
                        line = (head % t).encode() + tail
                        try:
                            send(line, addr)
                        except OSError as e:
                            log.debug("send: %s", e)
                        expected = pre + (frame0 + k).to_bytes(4, "little") + post
                        if t >= limit_s:
                            break
                        continue
                    b.commit_parked(k, line)
                    park = None
                reply = handle(view[:n])
                if reply is None:
                    continue
                if addr != self.peer:
                    log.info("ArduPilot at %s:%d (frame rate %d Hz, physics step %.6g s)", addr[0], addr[1],
                             b.frame_rate, b.dt_s)
                    self.peer = addr
                try:
                    send(reply, addr)
                except OSError as e:
                    log.debug("send: %s", e)
                if b.time_s >= limit_s:
                    break
                park = b.parked_next()
                if park is not None:
                    expected, t_base, fsb, rate, tail = park
                    pre, post = expected[:4], expected[8:]
                    frame0, k = b._last_frame + 1, 0
        except _Stopped:
            pass
        finally:
            if park is not None:
                b.commit_parked(k, line)
            for s, h in old.items():
                signal.signal(s, h)
            sock.settimeout(self.POLL_S)
        summary = b.summary()
        summary.update(wall_s=time.monotonic() - wall0, cpu_s=time.process_time() - cpu0)
        bad = {k: summary[k] for k in ("bad_size", "bad_magic", "bad_rate", "blowups", "restarts") if summary[k]}
        log.info("stopped at t=%.2f s; %d frames, %d repeated; %s", b.time_s, b.counters.frames,
                 b.counters.repeats, bad or "no bad packets")
        return summary


def serve(*, params=None, fidelity="averaged", stand="free", seed=0, host=DEFAULT_ADDRESS[0],
          port=DEFAULT_ADDRESS[1], duration_s=None, ready_file=None, linkage: Linkage = Linkage()) -> dict:
    """``heli-sitl run --ardupilot-json``: serve until SIGINT/SIGTERM or ``duration_s`` of simulation time."""
    backend = JsonBackend(params, fidelity=fidelity, stand=stand, seed=seed, linkage=linkage)
    server = JsonServer(backend, host, port)
    try:
        return server.serve(duration_s=duration_s, ready_file=ready_file)
    finally:
        server.close()
