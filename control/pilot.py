"""The virtual pilot: flies the helicopter from the tracker readings, with the gains of :func:`control.design.design`.

Used by the scenarios (:mod:`scenarios.pilot`, flying from outside over MAVLink);
its :class:`FlightPlan` also sets the onboard stabiliser's take-off
(:mod:`control.stabiliser`). Pure maths: no I/O, no clock, deterministic.

The pilot reads only what the vehicle sends (the 50 Hz tracker reading:
LOCAL_POSITION_NED position and ATTITUDE Euler angles, both noisy) and writes only
sticks.

Flight phases (:class:`VirtualPilot`): ``ground`` (disarmed or idle, collective
low) -> ``takeoff`` (climb along a ramp to the hover height) -> ``hold`` (hover
at a set point; :meth:`VirtualPilot.goto` moves it along a speed-limited ramp)
-> ``land`` (descend at a fixed rate until the skids are down) -> ``landed``
(collective low; the caller disarms).

Frames: the model is linearised at zero heading; the pilot works in a frame
turned by the reference heading, so any initial heading flies the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from control import kernels
from control.design import STICK_HI, STICK_LO, PilotDesign, reset_estimate
from sitl.errors import HeliSitlError


@dataclass(frozen=True)
class FlightPlan:
    """Speeds and heights of the pilot's manoeuvres (m, m/s, s)."""

    hover_height_m: float = 1.0
    climb_rate_m_s: float = 0.4
    descent_rate_m_s: float = 0.3
    speed_m_s: float = 0.5
    accel_m_s2: float = 0.4       # set-point moves accelerate and brake at this rate
    spool_s: float = 1.0          # collective ramp-up on the ground before the climb
    liftoff_height_m: float = 0.05
    landed_hold_s: float = 1.0     # skids down and still this long -> landed


class VirtualPilot:
    """Flies the helicopter from tracker readings; one :meth:`step` per 50 Hz frame.

    Parameters
    ----------
    design : PilotDesign
        Gains from :func:`design`.
    plan : FlightPlan, optional

    Notes
    -----
    The pilot keeps its own clock from the readings' time stamps (time_boot_ms),
    never the wall clock, so it flies the same at any speedup. Its filter works
    in a frame ``E`` whose origin is the first reading's position and whose x axis
    points along the first reading's heading.
    """

    def __init__(self, design: PilotDesign, plan: FlightPlan | None = None):
        self.d = design
        self.plan = plan or FlightPlan()
        m = design.model
        self.n = len(m.state_names)
        self.x_trim = np.asarray(m.x_trim, float)
        self.u_trim = np.asarray(m.u_trim, float)
        self.phase = "ground"
        self.offsets = np.zeros(4)  # roll, pitch, collective, yaw
        self.xhat = np.zeros(self.n)
        self.u_hist = np.tile(self.u_trim, (max(design.delay_frames, 1), 1))
        self.q = np.zeros(4)
        self.p0 = None            # NED origin of frame E
        self.psi_ref = None       # heading of frame E
        self.ref_e = np.zeros(3)  # set point in use (ramped), frame E
        self.vref_e = np.zeros(3)
        self.target_e = np.zeros(3)
        self.ref_speed = self.plan.speed_m_s
        self._v_ref = 0.0
        self.t_last = None
        self.t_phase = None
        self._still_since = None
        self.last_sticks = np.zeros(4)
        self._R = self._RT = self._R_psi = None
        # gain blocks, so each frame is a few small products (no concatenation)
        n, k = self.n, design.delay_frames * 4
        self._Kx = design.K[:, :n].copy()
        self._Ku = design.K[:, n:n + k].copy()
        self._Kq = design.K[:, n + k:].copy()
        self._Lp = design.L[:, :3].copy()
        self._y_trim = np.concatenate([self.x_trim[design.i_pos], self.x_trim[design.i_eul]])
        self._i_meas = np.ascontiguousarray(np.concatenate([design.i_pos, design.i_eul]), dtype=np.int64)
        self._y = np.empty(6)
        self._u = np.zeros(4)
        self._zero4 = np.zeros(4)
        self._xtmp = np.empty(self.n)

    # -- commands ---------------------------------------------------------
    def takeoff(self, height_m: float | None = None) -> None:
        """Start the take-off: spool up, climb to ``height_m`` above the ground, hold."""
        if height_m is not None:
            self.plan = replace(self.plan, hover_height_m=float(height_m))
        self._set_phase("takeoff")

    def goto(self, north_m: float, east_m: float, down_m: float, speed_m_s: float | None = None) -> None:
        """Move the hover set point to a NED position along a straight, speed-limited ramp."""
        self._require_reading()
        self.target_e = self._to_e(np.array([north_m, east_m, down_m], float))
        self.ref_speed = float(speed_m_s or self.plan.speed_m_s)
        self._set_phase("hold")

    def land(self) -> None:
        """Descend at the plan's rate until the skids are down and still."""
        self._set_phase("land")
        self._still_since = None

    def set_offsets(self, offsets: dict | None) -> None:
        """Excitation added to the sticks: ``{"roll", "pitch", "yaw", "heave"}``, normalised units."""
        o = offsets or {}
        self.offsets = np.array([o.get("roll", 0.0), o.get("pitch", 0.0), o.get("heave", 0.0), o.get("yaw", 0.0)],
                                float)

    def _set_phase(self, phase):
        self.phase = phase
        self.t_phase = self.t_last

    def _require_reading(self):
        if self.p0 is None:
            raise HeliSitlError("the pilot has had no tracker reading yet")

    # -- frames -----------------------------------------------------------
    def _rot(self):
        if self._R is None or self._R_psi != self.psi_ref:
            c, s = math.cos(self.psi_ref), math.sin(self.psi_ref)
            self._R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # E -> NED
            self._RT = self._R.T.copy()
            self._R_psi = self.psi_ref
        return self._R

    def _to_e(self, p_ned):
        self._rot()
        return self._RT @ (p_ned - self.p0)

    def _to_ned(self, p_e):
        return self._rot() @ p_e + self.p0

    @property
    def setpoint_ned(self):
        """The NED position the pilot is holding now (None before the first reading)."""
        return None if self.p0 is None else self._to_ned(self.ref_e)

    @property
    def ground_z_m(self):
        """NED z of the ground under the skids, from the first reading."""
        return None if self.p0 is None else float(self.p0[2])

    def estimate(self) -> dict:
        """The filter's current estimate: NED position, velocity (m, m/s) and Euler angles (rad)."""
        if self.p0 is None:
            return {}
        d = self.d
        x = self.xhat + self.x_trim
        eul = x[d.i_eul].copy()
        eul[2] = kernels.wrap(eul[2] + self.psi_ref)
        return {
            "pos_ned_m": self._to_ned(x[d.i_pos]),
            "vel_ned_m_s": self._rot() @ x[d.i_vel],
            "euler_rad": eul,
        }

    # -- run time ---------------------------------------------------------
    def step(self, t_s: float, pos_ned_m, euler_rad) -> dict:
        """Take one tracker reading and return the sticks to send.

        Parameters
        ----------
        t_s : float
            Time stamp of the reading (vehicle time_boot_ms / 1000), s.
        pos_ned_m : array_like (3,)
            LOCAL_POSITION_NED x, y, z, m.
        euler_rad : array_like (3,)
            ATTITUDE roll, pitch, yaw, rad.

        Returns
        -------
        dict
            Normalised sticks ``roll, pitch, yaw`` in -1..1 and ``collective`` in 0..1.
        """
        d, p = self.d, self.plan
        pos = np.asarray(pos_ned_m, float)
        eul = np.asarray(euler_rad, float)
        if self.p0 is None:
            self.p0 = pos.copy()
            self.psi_ref = float(eul[2])
            reset_estimate(self.xhat, d, self.x_trim, eul)
            if self.t_phase is None:
                self.t_phase = t_s
        dt = d.dt_s if self.t_last is None else min(max(t_s - self.t_last, 1e-6), 1.0)
        self.t_last = t_s
        if self.t_phase is None:
            self.t_phase = t_s

        # Kalman measurement update (frame E, deviations from trim, yaw wrapped).
        y = self._y
        y[:3] = self._to_e(pos)
        y[3:] = eul
        y[5] -= self.psi_ref
        y -= self._y_trim
        kernels.kf_update(self.xhat, y, d.L, self._i_meas)

        height = self.p0[2] - pos[2]
        airborne = height > p.liftoff_height_m
        self._advance_reference(t_s, dt, airborne)

        u = self._u
        if self.phase in ("ground", "landed"):
            u[:] = 0.0
            acting_model = self.u_trim  # resting on the skids: the ground cancels the net force
            self.xhat[d.i_vel] = 0.0
        else:
            cap = np.inf
            if self.phase == "takeoff" and not airborne:
                # Spool-up on the skids: the collective follows a ramp to just above
                # trim, so the lift-off is gentle whatever the filter thinks.
                frac = min(1.0, (t_s - self.t_phase) / max(p.spool_s, 1e-6))
                cap = self.u_trim[2] * (0.5 + 0.55 * frac)
            offsets = self.offsets if self.phase == "hold" else self._zero4
            saturated = kernels.pilot_law(self.xhat, self.ref_e, self.vref_e, d.i_pos, d.i_vel, self._Kx, self._Ku,
                                          self._Kq, self.q, self.u_hist, self.u_trim, offsets, cap, STICK_LO,
                                          STICK_HI, u)
            # Integral action only in the air and not against a saturated stick.
            if airborne and not saturated:
                kernels.integrate(self.q, self.xhat, self.ref_e, d.i_pos, int(d.i_eul[2]),
                                  float(self.x_trim[d.i_eul[2]]), dt)
            acting_model = u if airborne else self.u_trim
            if not airborne:
                self.xhat[d.i_vel[:2]] = 0.0
            if self.phase == "land" and self._landed(t_s, height):
                self._set_phase("landed")
                u[:] = 0.0

        # Kalman time update with the command acting over the next frame.
        kernels.predict(self.xhat, self.u_hist, acting_model, self.u_trim, d.Ad, d.Bd, d.delay_frames, self._xtmp)
        self.last_sticks = u.copy()
        return {"roll": float(u[0]), "pitch": float(u[1]), "collective": float(u[2]), "yaw": float(u[3])}

    def _advance_reference(self, t_s, dt, airborne):
        p = self.plan
        before = self.ref_e.copy()
        if self.phase == "takeoff":
            goal = np.array([self.ref_e[0], self.ref_e[1], -p.hover_height_m])
            if t_s - self.t_phase >= p.spool_s:
                self.ref_e = _ramp(self.ref_e, goal, p.climb_rate_m_s * dt)
            if np.allclose(self.ref_e, goal):
                self.target_e = goal.copy()
                self._set_phase("hold")
        elif self.phase == "hold":
            # trapezoidal speed profile: accelerate, cruise, brake to stop at the target
            dist = float(np.linalg.norm(self.target_e - self.ref_e))
            v_brake = math.sqrt(2.0 * p.accel_m_s2 * dist)
            self._v_ref = min(self.ref_speed, self._v_ref + p.accel_m_s2 * dt, v_brake)
            self.ref_e = _ramp(self.ref_e, self.target_e, max(self._v_ref, 1e-3) * dt)
            if dist == 0.0:
                self._v_ref = 0.0
        elif self.phase == "land":
            # Aim a little below the ground so the skids are pressed down at the end.
            goal = np.array([self.ref_e[0], self.ref_e[1], 0.3])
            self.ref_e = _ramp(self.ref_e, goal, p.descent_rate_m_s * dt)
        self.vref_e = (self.ref_e - before) / dt

    def _landed(self, t_s, height) -> bool:
        vz = self.xhat[self.d.i_vel[2]]
        if height < 0.03 and abs(vz) < 0.1:
            if self._still_since is None:
                self._still_since = t_s
            return t_s - self._still_since >= self.plan.landed_hold_s
        self._still_since = None
        return False


def _ramp(cur, goal, step):
    delta = goal - cur
    dist = math.sqrt(float(delta @ delta))
    if dist <= step or dist == 0.0:
        return goal.copy()
    return cur + delta * (step / dist)
