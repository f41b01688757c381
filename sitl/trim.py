"""Hover trim: commands and attitude for which the helicopter is in equilibrium."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import root

from sitl import layout as L
from sitl.dynamics import derivative
from sitl.errors import SimulationError
from sitl.governor import rotor_internal_state
from sitl.params import Params, derived, kernel_vector
from sitl.sticks import commands_to_sticks

DEG = math.pi / 180


@dataclass
class Trim:
    """An equilibrium of the model."""

    stand: str
    state: np.ndarray          # packed state (sitl.layout)
    commands: np.ndarray       # delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg
    hub_height_m: float
    thrust_N: float
    residual: float
    sticks: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        x = self.state
        return {
            "stand": self.stand,
            "hub_height_m": self.hub_height_m,
            "roll_deg": math.degrees(x[L.X_EUL]),
            "pitch_deg": math.degrees(x[L.X_EUL + 1]),
            "delta_phi_m": float(self.commands[0]),
            "delta_theta_m": float(self.commands[1]),
            "delta_o_deg": float(self.commands[2]),
            "delta_psi_deg": float(self.commands[3]),
            "theta_o_deg": math.degrees(x[L.X_TH0]),
            "thrust_N": self.thrust_N,
            "sticks": self.sticks,
            "residual": self.residual,
        }


def _fill_internal(x, u, p: Params, kp):
    """Internal states at equilibrium for commands u and zero body rates."""
    x[L.X_SERVO:L.X_SERVO + 4] = u
    x[L.X_SPOS:L.X_SPOS + 4] = u
    x[L.X_SRATE:L.X_SRATE + 4] = 0.0
    x[L.X_OMR], x[L.X_QM] = rotor_internal_state(p, u[2])
    x[L.X_TH0] = p["effects.collective_compliance.static_gain"] * u[2] * DEG if p.effect_enabled(
        "collective_compliance") else u[2] * DEG
    x[L.X_TH0D] = 0.0
    _, aux = derivative(x, u, kp, L.FID_AVERAGED, L.STANDS.index("free"), 1)
    on = p.effect_enabled("flybar")
    x[L.X_BC] = aux[L.A_BCQ] if on else 0.0
    x[L.X_BS] = aux[L.A_BSQ] if on else 0.0


def trim_hover(params: Params, stand: str = "free", hub_height_m: float | None = None) -> Trim:
    """Trim the helicopter in hover.

    ``free``: solves for the four commands and roll and pitch so that all linear and
    angular accelerations vanish at the hub height ``hub_height_m`` (default: the
    heave-stand reference height for ``heave``, 3 m - out of ground effect - otherwise).
    Stands: only the constrained axis is trimmed; the others hold the free-flight trim
    commands.
    """
    if stand not in L.STANDS:
        raise SimulationError(f"unknown stand {stand!r}")
    kp = kernel_vector(params)
    h_r = params["rotor.hub_height_h_r_m"]
    if hub_height_m is None:
        hub_height_m = params["stands.heave_hub_height_m"] if stand == "heave" else 3.0
    d = derived(params)
    rev = d["revo_mix_deg_per_deg"]
    free = L.STANDS.index("free")

    def build(z):
        d_phi, d_theta, d_o, d_psi_stick, phi, theta = z
        u = np.array([d_phi, d_theta, d_o, d_psi_stick + rev * d_o])
        x = np.zeros(L.N_STATE)
        x[L.X_EUL] = phi
        x[L.X_EUL + 1] = theta
        # hub at the requested height: z_hub = z_cg - R_IB[2,2] h_r
        x[L.X_POS + 2] = -hub_height_m + math.cos(phi) * math.cos(theta) * h_r
        _fill_internal(x, u, params, kp)
        return x, u

    def resid(z):
        x, u = build(z)
        xdot, _ = derivative(x, u, kp, L.FID_AVERAGED, free, 1)
        r = np.concatenate([xdot[L.X_VEL:L.X_VEL + 3], xdot[L.X_OMG:L.X_OMG + 3] * np.array([0.1, 0.2, 0.03])])
        return r

    z0 = np.array([0.0, 0.0, 4.9, 0.0, 0.0, 0.0])
    if stand == "free":
        sol = root(resid, z0, method="hybr", options={"xtol": 1e-13})
        z = sol.x
        res = float(np.max(np.abs(resid(z))))
        if not sol.success and res > 1e-8:
            raise SimulationError(f"hover trim did not converge: {sol.message} (residual {res:.3g})")
    else:
        # vertical balance only, level attitude, no cyclic, yaw moment cancelled
        def r1(v):
            zz = np.array([0.0, 0.0, v[0], v[1], 0.0, 0.0])
            rr = resid(zz)
            return [rr[2], rr[5]]
        sol = root(r1, [4.9, 0.0], method="hybr", options={"xtol": 1e-13})
        z = np.array([0.0, 0.0, sol.x[0], sol.x[1], 0.0, 0.0])
        res = float(np.max(np.abs(r1(sol.x))))
        if res > 1e-8:
            raise SimulationError(f"stand trim did not converge (residual {res:.3g})")
    x, u = build(z)
    _, aux = derivative(x, u, kp, L.FID_AVERAGED, free, 1)
    return Trim(stand=stand, state=x, commands=u, hub_height_m=hub_height_m, thrust_N=float(aux[L.A_T]),
                residual=res, sticks=commands_to_sticks(u, params))
