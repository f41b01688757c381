"""The onboard stabiliser behind the vehicle's flight modes: the virtual pilot's LQG, with a general set point.

:mod:`mavlink_bridge.modes` makes a :class:`Setpoint` once per 50 Hz frame and
the :class:`Stabiliser` flies it. Pure maths: no I/O, no clock, deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from control import kernels
from control.design import STICK_HI, STICK_LO, PilotDesign, reset_estimate
from control.pilot import FlightPlan


@dataclass
class Setpoint:
    """What the onboard stabiliser holds for one 50 Hz frame (NED, rad, normalised sticks).

    Attributes
    ----------
    pos_ned_m : ndarray (3,)
        Position to hold, NED from the origin of the local frame, m.
    vel_ned_m_s : ndarray (3,)
        Feed-forward velocity of the set point, m/s.
    yaw_rad : float
        Heading to hold, rad (NED, from north).
    att_rad : ndarray (2,) or None
        Roll and pitch to hold, rad, as offsets from the hover trim attitude; with
        it the horizontal position and velocity are not controlled (attitude modes).
    collective : float or None
        Collective stick 0..1 to fly directly (None: the controller's).
    hold_z : bool
        Control the height (False: no vertical feedback, e.g. STABILIZE).
    """

    pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0
    att_rad: np.ndarray | None = None
    collective: float | None = None
    hold_z: bool = True


class Stabiliser:
    """The virtual pilot's LQG as an onboard controller: Kalman filter always on, law on demand.

    One :meth:`observe` per tracker reading (50 Hz), then either :meth:`control`
    (the controller flies) or nothing (the sticks fly), then :meth:`predict`
    with the sticks that act over the next frame. The filter therefore runs in
    every mode, so the estimate is converged when a mode engages in flight.

    Frames: the design model is linearised at zero heading, so the controller
    works in a frame ``E`` turned by the heading set point (origin: the first
    reading, which is on the ground). When the heading set point changes, the
    estimate's horizontal vectors and integrators are turned with it.

    Parameters
    ----------
    design : PilotDesign
        Gains from :func:`design`.
    plan : FlightPlan, optional
        Spool-up time and lift-off height (the take-off's collective ramp).
    """

    def __init__(self, design: PilotDesign, plan: FlightPlan | None = None):
        self.d = design
        self.plan = plan or FlightPlan()
        m = design.model
        self.n = len(m.state_names)
        self.x_trim = np.asarray(m.x_trim, float)
        self.u_trim = np.asarray(m.u_trim, float)
        n, k = self.n, design.delay_frames * 4
        self._Kx = design.K[:, :n].copy()
        self._Ku = design.K[:, n:n + k].copy()
        self._Kq = design.K[:, n + k:].copy()
        self._y_trim = np.concatenate([self.x_trim[design.i_pos], self.x_trim[design.i_eul]])
        self._i_meas = np.ascontiguousarray(np.concatenate([design.i_pos, design.i_eul]), dtype=np.int64)
        self._y = np.empty(6)
        self._u = np.zeros(4)
        self._zero4 = np.zeros(4)
        self._xtmp = np.empty(self.n)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate; the next reading is the new origin (on the ground)."""
        self.xhat = np.zeros(self.n)
        self.u_hist = np.tile(self.u_trim, (max(self.d.delay_frames, 1), 1))
        self.q = np.zeros(4)
        self.p0 = None
        self.psi_e = 0.0
        self.spool_t_s = None

    # -- frame E -----------------------------------------------------------
    def _to_e(self, v_ned):
        c, s = math.cos(self.psi_e), math.sin(self.psi_e)
        return np.array([c * v_ned[0] + s * v_ned[1], -s * v_ned[0] + c * v_ned[1], v_ned[2]])

    def _to_ned(self, v_e):
        c, s = math.cos(self.psi_e), math.sin(self.psi_e)
        return np.array([c * v_e[0] - s * v_e[1], s * v_e[0] + c * v_e[1], v_e[2]])

    # -- run time ----------------------------------------------------------
    def observe(self, pos_ned_m, euler_rad) -> None:
        """Kalman measurement update with one tracker reading (NED position m, Euler angles rad)."""
        d = self.d
        pos = np.asarray(pos_ned_m, float)
        eul = np.asarray(euler_rad, float)
        if self.p0 is None:
            self.p0 = pos.copy()
            self.psi_e = float(eul[2])
            reset_estimate(self.xhat, d, self.x_trim, eul)
        kernels.stab_observe(self.xhat, pos, eul, self.p0, self.psi_e, self._y_trim, d.L, self._i_meas, self._y)

    def estimate(self) -> dict:
        """The filter's estimate: NED position (m, from the local origin), velocity (m/s), Euler angles (rad)."""
        d = self.d
        x = self.xhat + self.x_trim
        eul = x[d.i_eul].copy()
        eul[2] = kernels.wrap(eul[2] + self.psi_e)
        return {"pos_ned_m": self._to_ned(x[d.i_pos]) + self.p0, "vel_ned_m_s": self._to_ned(x[d.i_vel]),
                "euler_rad": eul}

    def position_ned_m(self) -> np.ndarray:
        """The estimate's NED position alone (m, from the local origin): ``estimate()["pos_ned_m"]``, cheaper."""
        i = self.d.i_pos
        x0, x1, x2 = (self.xhat[i[0]] + self.x_trim[i[0]], self.xhat[i[1]] + self.x_trim[i[1]],
                      self.xhat[i[2]] + self.x_trim[i[2]])
        c, s = math.cos(self.psi_e), math.sin(self.psi_e)
        return np.array([c * x0 - s * x1 + self.p0[0], s * x0 + c * x1 + self.p0[1], x2 + self.p0[2]])

    @property
    def ground_z_m(self) -> float:
        """NED z of the first reading (the helicopter on its skids)."""
        return float(self.p0[2])

    def height_m(self) -> float:
        """Estimated height of the first reading's point above the ground, m."""
        return float(-(self.xhat[self.d.i_pos[2]] + self.x_trim[self.d.i_pos[2]]))

    def control(self, sp: Setpoint, dt_s: float, airborne: bool, spool_frac: float = 1.0) -> np.ndarray:
        """Sticks (roll, pitch, collective, yaw) that hold ``sp`` over the next frame.

        ``airborne`` enables the integrators; ``spool_frac`` (0..1) caps the
        collective on the skids along the take-off ramp (0.5 .. 1.05 of trim).
        Frame E turns to the heading set point first (the estimate's horizontal
        vectors and the integrators with it); in the attitude modes (``sp.att_rad``)
        the horizontal position and velocity errors are zero, without ``sp.hold_z``
        the vertical ones. The arithmetic is :func:`control.kernels.stab_control`.
        """
        d = self.d
        cap = np.inf
        if not airborne and spool_frac < 1.0:
            cap = self.u_trim[2] * (0.5 + 0.55 * spool_frac)
        att = sp.att_rad
        u = self._u
        self.psi_e = kernels.stab_control(
            self.xhat, self.q, float(self.psi_e), np.asarray(sp.pos_ned_m, float), np.asarray(sp.vel_ned_m_s, float),
            float(sp.yaw_rad), 0.0 if att is None else float(att[0]), 0.0 if att is None else float(att[1]),
            att is not None, bool(sp.hold_z), 0.0 if sp.collective is None else float(sp.collective),
            sp.collective is not None, self.p0, d.i_pos, d.i_vel, d.i_eul, float(self.x_trim[d.i_eul[2]]),
            self._Kx, self._Ku, self._Kq, self.u_hist, self.u_trim, self._zero4, cap, STICK_LO, STICK_HI,
            bool(airborne), float(dt_s), self._xtmp, u)
        return u.copy()

    def predict(self, sticks, on_ground: bool) -> None:
        """Kalman time update with the sticks acting over the next frame (on the ground: trim, at rest)."""
        d = self.d
        acting = self.u_trim if on_ground else np.asarray(sticks, float)
        if on_ground:
            self.xhat[d.i_vel] = 0.0
        kernels.predict(self.xhat, self.u_hist, acting, self.u_trim, d.Ad, d.Bd, d.delay_frames, self._xtmp)
