"""The stand pilot: holds one axis of a stand, as in the paper's identification sessions (Fig. 11).

Its single-axis LQG comes from :func:`control.design.design_axis`. Pure maths: no
I/O, no clock, deterministic.
"""

from __future__ import annotations

import numpy as np

from control import kernels
from control.design import STICK_HI, STICK_LO, STICKS, AxisDesign


class StandPilot:
    """Holds one stand axis at its trim (angle zero, or the heave stand's trim height).

    The other sticks stay at the stand trim. Excitation offsets on the stand's
    axis ride on top, so the helicopter stays near the operating point the
    linear identification assumes, as the paper's pilot did by hand.
    """

    def __init__(self, design: AxisDesign, ramp_s: float = 2.0):
        self.d = design
        self.u_trim = np.asarray(design.model.u_trim, float)
        self.x_trim = np.asarray(design.model.x_trim, float)
        self.n = len(design.model.state_names)
        self.xhat = np.zeros(self.n)
        self.u_prev = self.u_trim[design.stick]
        self.q = 0.0
        self.offset = 0.0
        self.ramp_s = ramp_s
        self.t0 = None
        self.ref = 0.0
        self.y0 = None
        self.active = False
        self.last_sticks = np.zeros(4)

    def set_offsets(self, offsets: dict | None) -> None:
        axis = "heave" if self.d.stand == "heave" else self.d.stand
        self.offset = float((offsets or {}).get(axis, 0.0))

    def start(self) -> None:
        """Spool up and start holding the axis."""
        self.active = True
        self.t0 = None

    def step(self, t_s: float, pos_ned_m, euler_rad) -> dict:
        d = self.d
        meas = float(pos_ned_m[2]) if d.stand == "heave" else float(euler_rad[("roll", "pitch", "yaw").index(d.stand)])
        if self.y0 is None:
            self.y0 = meas
            self.xhat[d.measured] = meas - self.x_trim[d.measured] if d.stand != "yaw" else 0.0
            self.psi0 = meas
        if d.stand == "yaw":
            meas = kernels.wrap(meas - self.psi0)
        if not self.active:
            self.last_sticks = np.zeros(4)
            return dict(zip(STICKS, (0.0, 0.0, 0.0, 0.0), strict=True))
        if self.t0 is None:
            self.t0 = t_s
        frac = min(1.0, (t_s - self.t0) / self.ramp_s)
        y = meas - self.x_trim[d.measured]
        innov = y - self.xhat[d.measured]
        if d.stand == "yaw":
            innov = kernels.wrap(innov)
        self.xhat = self.xhat + (d.L[:, 0] * innov)
        # Reference: zero deviation from trim (for heave, rise from the rest height to trim).
        if d.stand == "heave":
            ref = (self.y0 - self.x_trim[d.measured]) * (1.0 - frac)
        else:
            ref = 0.0
        dx = self.xhat.copy()
        dx[d.measured] -= ref
        z = np.concatenate([dx, [self.u_prev - self.u_trim[d.stick]], [self.q]])
        u_axis = self.u_trim[d.stick] + float(-(d.K @ z)[0]) + (self.offset if frac >= 1.0 else 0.0)
        sticks = self.u_trim.copy()
        if frac < 1.0 and d.stand != "heave":
            sticks[2] = self.u_trim[2] * frac  # spool the collective up on the stand
        sticks[d.stick] = u_axis
        sticks = np.clip(sticks, STICK_LO, STICK_HI)
        if frac >= 1.0 and np.isclose(sticks[d.stick], u_axis):
            self.q += d.dt_s * dx[d.measured]
        # time update with the command that acts next frame
        self.xhat = d.Ad @ self.xhat + d.Bd[:, 0] * (self.u_prev - self.u_trim[d.stick])
        self.u_prev = sticks[d.stick]
        self.last_sticks = sticks
        return dict(zip(STICKS, (float(v) for v in sticks), strict=True))
