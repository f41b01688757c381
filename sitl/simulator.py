"""The simulator: one helicopter, its state, commands, stands and tracker.

The physics is :func:`sitl.dynamics.integrate`; this class owns the packed state,
validates inputs, turns kernel event codes into :class:`Event` objects and keeps the
noise generator. It does no I/O and reads no clock: time is ``time_s``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from sitl import layout as L
from sitl.dynamics import derivative, integrate
from sitl.errors import ParamError
from sitl.governor import rotor_internal_state
from sitl.params import SPECS, Params, coerce_value, kernel_vector, load_params
from sitl.sensors import FRAME_S, Imu, ImuReading, Measurement, Tracker, wrap_pi
from sitl.sticks import commands_to_sticks, pwm_to_sticks, sticks_to_commands
from sitl.wind import dryden_from_params

#: Spawn key of the IMU's noise stream (``default_rng([seed, IMU_STREAM])``).
IMU_STREAM = 1
#: Spawn key of the turbulence stream (``default_rng([seed, WIND_STREAM])``).
WIND_STREAM = 2
#: The Dryden gust is drawn once per 20 ms frame (the tracker frame) and held over it.
GUST_FRAME_S = FRAME_S

#: CG height of the helicopter mounted on the roll, pitch or yaw stand (out of ground effect).
STAND_MOUNT_HEIGHT_M = 1.5

#: A lift-off is reported once the skids have been off the ground this long (s); a touchdown sooner is
#: the same landing. Landing with the thrust above the weight (a controller still braking the descent,
#: in ground effect) the contact lets go on the next step, the helicopter hops a few millimetres and sets
#: down again 5-110 ms later (the skid contact has no spring: the hop is the net force, not a
#: rebound). The kernel's contact (``Truth.landed``) stays the physics; the events and
#: ``Truth.on_ground`` are debounced.
LIFTOFF_HOLD_S = 0.3


@dataclass(frozen=True)
class Event:
    time_s: float
    kind: str      # liftoff, touchdown, hard_landing, blowup
    text: str


@dataclass(frozen=True)
class Truth:
    """Noise-free state (frames in the names; I is NED)."""

    time_s: float
    pos_I_m: np.ndarray
    vel_I_m_s: np.ndarray
    euler_rad: np.ndarray
    omega_B_rad_s: np.ndarray
    accel_B_m_s2: np.ndarray     # specific force, as an accelerometer reads it
    quat_IB: np.ndarray          # (w, x, y, z)
    theta_o_rad: float
    beta_c_rad: float
    beta_s_rad: float
    xi_rad: float
    beta_rad: float
    thrust_N: float
    landed: bool                 # skid contact (the physics: friction holds the helicopter)
    height_m: float              # skid height above ground
    on_ground: bool = False      # debounced landed state: contact, or a hop shorter than LIFTOFF_HOLD_S


def quat_from_euler(phi, theta, psi) -> np.ndarray:
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


class Simulator:
    """A helicopter of the given parameters, fidelity and stand.

    Parameters
    ----------
    params : Params, optional
        Model parameters (default: the shipped Ikarus ECO file).
    fidelity : {"averaged", "blade"}
        ``averaged``: per-revolution model of section 3.6; ``blade``: rotor azimuth
        and flybar flap integrated at ``sim.dt_blade_s``.
    stand : {"free", "roll", "pitch", "yaw", "heave"}
        ``free`` or one of the identification stands of Fig. 11.
    seed : int
        Seed of the sensor noise generators (tracker, and the IMU's own stream).
    """

    def __init__(self, params: "Params | str | os.PathLike | None" = None, fidelity: str = "averaged",
                 stand: str = "free", seed: int = 0):
        if fidelity not in L.FIDELITIES:
            raise ParamError(f"fidelity must be one of {L.FIDELITIES}, got {fidelity!r}")
        if stand not in L.STANDS:
            raise ParamError(f"stand must be one of {L.STANDS}, got {stand!r}")
        if isinstance(params, (str, os.PathLike)):
            params = load_params(params)
        elif params is not None and not isinstance(params, Params):
            raise ParamError(f"params must be a Params, a parameter-file path or None, got {type(params).__name__}")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ParamError(f"seed must be a non-negative integer, got {seed!r}")
        self.params = params if params is not None else load_params()
        self.fidelity = fidelity
        self.stand = stand
        self._fid = L.FIDELITIES.index(fidelity)
        self._stand = L.STANDS.index(stand)
        self._contact = stand in ("free", "heave")
        # the packed arrays the kernel reads and writes: only ever written in place, so that a
        # sitl.batch.Fleet can make them rows of its own arrays
        self._kp = kernel_vector(self.params)
        self._load_kernel()
        self._events_buf = np.zeros((16, 3))
        self._aux = np.zeros(L.N_AUX)
        self._dist = np.zeros(L.N_DIST)      # moment, force, gust velocity (NED)
        self._x = np.zeros(L.N_STATE)
        self._landed = np.zeros(1, dtype=np.int64)
        self._commands = np.zeros(4)
        self.armed = False
        self.reset(seed)

    # -- configuration -----------------------------------------------------
    def _load_kernel(self):
        self._kp[:] = kernel_vector(self.params)
        dt_key = "sim.dt_blade_s" if self._fid == L.FID_BLADE else "sim.dt_averaged_s"
        self.dt_s = float(self.params[dt_key])

    def set_param(self, name: str, value) -> None:
        """Change one parameter while running; invalid values raise ParamError and change nothing."""
        spec = SPECS.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        if name.startswith("sim.dt"):
            raise ParamError(f"{name} cannot change while the simulator runs")
        new = self.params.with_values({name: coerce_value(spec, value)})
        self.params = new
        self._load_kernel()
        if name.startswith(("sensors.", "effects.sensor_bias.", "effects.vibration.")):
            self._make_sensors()
        if name.startswith("effects.wind."):
            self._make_wind()
        self._commands[:] = sticks_to_commands(self._sticks, self.params)

    def _make_sensors(self) -> None:
        """Tracker and IMU of the current ``[sensors]`` parameters on the current generators."""
        p = self.params
        bias = offset = vib = None
        if p.effect_enabled("sensor_bias"):
            bias = np.radians([p["effects.sensor_bias.roll_bias_deg"], p["effects.sensor_bias.pitch_bias_deg"],
                               p["effects.sensor_bias.yaw_bias_deg"]])
            offset = [p["effects.sensor_bias.offset_north_m"], p["effects.sensor_bias.offset_east_m"],
                      p["effects.sensor_bias.offset_down_m"]]
        if p.effect_enabled("vibration"):
            vib = [p[f"effects.vibration.{k}"] for k in ("accel_1rev_m_s2", "accel_2rev_m_s2", "gyro_1rev_rad_s",
                                                         "gyro_2rev_rad_s")]
        self.tracker = Tracker(p["sensors.position_noise_m"], p["sensors.attitude_noise_deg"], self.rng, bias, offset)
        self.imu = Imu(p["sensors.accel_noise_m_s2"], p["sensors.gyro_noise_rad_s"], self.imu_rng, vib)

    def _make_wind(self) -> None:
        """Dryden turbulence of the current ``effects.wind`` parameters on the wind stream (None if off)."""
        self._gust_frame = -1
        self._dist[6:9] = 0.0
        if self.params.effect_enabled("wind"):
            self.turbulence = dryden_from_params(self.params, GUST_FRAME_S, self.wind_rng)
        else:
            self.turbulence = None

    # -- state ---------------------------------------------------------------
    def reset(self, seed: int | None = None, state: np.ndarray | None = None) -> None:
        """Back to rest (on the skids, or level on the stand), time zero."""
        if seed is not None:
            self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        # the IMU's own stream, derived from the same seed (the tracker's sequence does not depend on it)
        self.imu_rng = np.random.default_rng([self.seed, IMU_STREAM])
        self.wind_rng = np.random.default_rng([self.seed, WIND_STREAM])
        self._make_sensors()
        self._make_wind()
        self._x[:] = 0.0
        if self._contact:
            self._x[L.X_POS + 2] = -self.params["ground.cg_height_landed_m"]
            self._landed[0] = 1
        else:
            self._x[L.X_POS + 2] = -STAND_MOUNT_HEIGHT_M
            self._landed[0] = 0
        if state is not None:
            self._x[:] = state
            self._landed[0] = 0
        self._step_count = 0
        self._on_ground = bool(self._landed[0])     # debounced (LIFTOFF_HOLD_S)
        self._pending_liftoff: Event | None = None
        self._sticks = {"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0}
        self._commands[:] = sticks_to_commands(self._sticks, self.params)
        self._x[L.X_SERVO:L.X_SERVO + 4] = self._commands
        if state is None:
            self._x[L.X_SPOS:L.X_SPOS + 4] = self._commands
            self._x[L.X_OMR], self._x[L.X_QM] = rotor_internal_state(self.params, self._commands[2])

    @property
    def time_s(self) -> float:
        return self._step_count * self.dt_s

    @property
    def state(self) -> np.ndarray:
        """Copy of the packed state vector (layout: :mod:`sitl.layout`)."""
        return self._x.copy()

    @property
    def landed(self) -> bool:
        """The skid contact (the physics)."""
        return bool(self._landed[0])

    @property
    def on_ground(self) -> bool:
        """The debounced landed state: in contact, or off the ground for less than LIFTOFF_HOLD_S since."""
        return self._on_ground

    # -- inputs --------------------------------------------------------------
    def set_pwm(self, pwm_us: dict) -> None:
        """RC PWM per channel (us); unknown channels ignored, values clamped to 1000..2000."""
        self.set_sticks(**pwm_to_sticks(pwm_us, self.params, self._sticks))

    def set_sticks(self, roll: float = 0.0, pitch: float = 0.0, collective: float = 0.0, yaw: float = 0.0) -> None:
        """Normalised sticks: roll, pitch, yaw in -1..1, collective 0..1 (clipped; NaN rejected)."""
        vals = {"roll": roll, "pitch": pitch, "collective": collective, "yaw": yaw}
        for k, v in vals.items():
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise ParamError(f"stick {k} must be a finite number, got {v!r}")
        # min/max rather than np.clip: this runs on every stabiliser frame (50 Hz), np.clip costs ~20 us a call
        self._sticks = {
            "roll": min(max(float(roll), -1.0), 1.0), "pitch": min(max(float(pitch), -1.0), 1.0),
            "collective": min(max(float(collective), 0.0), 1.0), "yaw": min(max(float(yaw), -1.0), 1.0),
        }
        self._commands[:] = sticks_to_commands(self._sticks, self.params)

    def set_commands(self, commands) -> None:
        """Pilot commands directly: [delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg]."""
        c = np.asarray(commands, float)
        if c.shape != (4,) or not np.all(np.isfinite(c)):
            raise ParamError("commands must be 4 finite numbers "
                             "(delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg)")
        self._commands[:] = c
        self._sticks = commands_to_sticks(c, self.params)

    def sticks(self) -> dict:
        return dict(self._sticks)

    def commands(self) -> dict:
        return dict(zip(L.COMMAND_FIELDS, (float(c) for c in self._commands), strict=True))

    def set_disturbance(self, moment_B_Nm=(0.0, 0.0, 0.0), force_B_N=(0.0, 0.0, 0.0)) -> None:
        d = np.concatenate([np.asarray(moment_B_Nm, float).reshape(3), np.asarray(force_B_N, float).reshape(3)])
        if not np.all(np.isfinite(d)):
            raise ParamError("disturbance must be finite")
        self._dist[:6] = d         # the gust part (effect wind) is the turbulence generator's

    # -- stepping ------------------------------------------------------------
    def step(self, duration_s: float) -> list[Event]:
        """Advance by ``duration_s`` (rounded to whole physics steps); returns the events."""
        if (isinstance(duration_s, bool) or not isinstance(duration_s, (int, float, np.integer, np.floating))
                or not math.isfinite(duration_s) or duration_s < 0):
            raise ParamError(f"step duration_s must be a non-negative finite number of seconds, got {duration_s!r}")
        return self._advance(int(round(duration_s / self.dt_s)))

    def _advance(self, n_steps: int) -> list[Event]:
        if n_steps == 0:
            return []
        if self.turbulence is None:
            n_ev = integrate(self._x, self._commands, self._kp, self._fid, self._stand, 1 if self.armed else 0,
                             self._dist, self.dt_s, n_steps, self._contact, self._landed, self._events_buf, self._aux)
            return self._after_integrate(n_steps, n_ev)
        # wind: a new gust every GUST_FRAME_S of simulated time, held over the frame (an input to the kernel)
        per_frame = int(round(GUST_FRAME_S / self.dt_s))
        events: list[Event] = []
        done = 0
        while done < n_steps:
            k = self._step_count
            frame = k // per_frame
            if frame != self._gust_frame:
                self._dist[6:9] = self.turbulence.step()
                self._gust_frame = frame
            m = min(n_steps - done, per_frame - k % per_frame)
            n_ev = integrate(self._x, self._commands, self._kp, self._fid, self._stand, 1 if self.armed else 0,
                             self._dist, self.dt_s, m, self._contact, self._landed, self._events_buf, self._aux)
            evs = self._after_integrate(m, n_ev)
            events += evs
            done += m
            if any(e.kind == "blowup" for e in evs):
                break
        return events

    def _after_integrate(self, n_steps: int, n_ev: int) -> list[Event]:
        """Clock, events and blow-up reset after the kernel advanced ``self._x`` by ``n_steps``.

        Shared by :meth:`_advance` and :class:`sitl.batch.Fleet`, which runs the same kernel
        on many simulators in one call.
        """
        if n_ev == 0:           # the common case: only the clock moves
            self._step_count += n_steps
            if self._pending_liftoff is None:
                return []
            return self._debounce([], self._step_count)
        t0 = self._step_count
        events = []
        blown = False
        for k in range(n_ev):
            code, idx, val = self._events_buf[k]
            t = (t0 + int(idx) + 1) * self.dt_s
            code = int(code)
            if code == L.EV_LIFTOFF:
                events.append(Event(t, "liftoff", "lift-off"))
            elif code == L.EV_TOUCHDOWN:
                events.append(Event(t, "touchdown", f"touchdown at {val:.2f} m/s sink rate"))
            elif code == L.EV_HARD_LANDING:
                events.append(Event(t, "hard_landing", f"hard landing: {val:.2f} m/s sink rate or excessive tilt"))
            elif code == L.EV_BLOWUP:
                blown = True
                events.append(Event(t, "blowup", "physics diverged (non-finite state or attitude beyond +-89 deg); "
                                    "vehicle reset to rest"))
        if blown:
            steps_done = int(self._events_buf[n_ev - 1, 1])
            self._step_count = t0 + steps_done
            keep_t = self._step_count
            seed_rng, imu_rng, wind_rng = self.rng, self.imu_rng, self.wind_rng
            turbulence, gust, gust_frame = self.turbulence, self._dist[6:9].copy(), self._gust_frame
            armed = self.armed
            self.reset()
            self.rng, self.imu_rng, self.wind_rng = seed_rng, imu_rng, wind_rng  # the noise streams go on
            self.turbulence, self._gust_frame = turbulence, gust_frame
            self._dist[6:9] = gust
            self._make_sensors()
            self._step_count = keep_t
            self.armed = armed
            return events
        self._step_count = t0 + n_steps
        return self._debounce(events, self._step_count)

    def _debounce(self, raw: list[Event], step_now: int) -> list[Event]:
        """The kernel's contact events as reported: a lift-off once LIFTOFF_HOLD_S has passed off the ground
        (stamped when the skids left), a touchdown within it dropped (a hard landing is always reported).
        Updates :attr:`on_ground`."""
        out = []
        for ev in raw:
            p = self._pending_liftoff
            if p is not None and ev.time_s - p.time_s >= LIFTOFF_HOLD_S - 1e-9:
                out.append(p)                        # it flew: the lift-off stands
                self._pending_liftoff, self._on_ground = None, False
            if ev.kind == "liftoff":
                if self._on_ground:
                    self._pending_liftoff = ev
                else:
                    out.append(ev)
            elif ev.kind in ("touchdown", "hard_landing"):
                hop = self._pending_liftoff is not None
                self._pending_liftoff = None
                if not hop or ev.kind == "hard_landing":
                    out.append(ev)
                self._on_ground = True
            else:
                out.append(ev)
        p = self._pending_liftoff
        if p is not None and step_now * self.dt_s - p.time_s >= LIFTOFF_HOLD_S - 1e-9:
            out.append(p)
            self._pending_liftoff, self._on_ground = None, False
        return out

    # -- outputs -------------------------------------------------------------
    def truth(self) -> Truth:
        x = self._x
        xdot, aux = derivative(x, self._commands, self._kp, self._fid, self._stand, 1 if self.armed else 0, self._dist)
        eul = x[L.X_EUL:L.X_EUL + 3].copy()
        eul_out = eul.copy()
        eul_out[2] = wrap_pi(eul[2])
        return Truth(
            time_s=self.time_s,
            pos_I_m=x[L.X_POS:L.X_POS + 3].copy(),
            vel_I_m_s=x[L.X_VEL:L.X_VEL + 3].copy(),
            euler_rad=eul_out,
            omega_B_rad_s=x[L.X_OMG:L.X_OMG + 3].copy(),
            accel_B_m_s2=aux[L.A_FX:L.A_FZ + 1].copy() if not self.landed else
            np.array([0.0, 0.0, -self.params["body.g_m_s2"]]),
            quat_IB=quat_from_euler(*eul),
            theta_o_rad=float(x[L.X_TH0]),
            beta_c_rad=float(x[L.X_BC]),   # averaged fidelity; zero in the blade model (see beta_rad, xi_rad)
            beta_s_rad=float(x[L.X_BS]),
            xi_rad=float(x[L.X_XI]),
            beta_rad=float(x[L.X_BETA]),
            thrust_N=float(aux[L.A_T]),
            landed=self.landed,
            height_m=float(-x[L.X_POS + 2] - self.params["ground.cg_height_landed_m"]),
            on_ground=self._on_ground,
        )

    def measure(self) -> Measurement:
        """A tracker reading of the current state (draws noise from this simulator's generator)."""
        x = self._x
        return self.tracker.measure(self.time_s, x[L.X_POS:L.X_POS + 3], x[L.X_EUL:L.X_EUL + 3])

    def measure_imu(self, truth: Truth | None = None) -> ImuReading:
        """An IMU reading of the current state (draws from the simulator's IMU generator).

        ``truth``: this instant's :meth:`truth`, if the caller has it already.
        """
        t = truth if truth is not None else self.truth()
        return self.imu.measure(self.time_s, t.accel_B_m_s2, t.omega_B_rad_s, t.xi_rad)
