"""Rotor speed with a governor (effect ``rotor_speed``; not in the paper, which holds Omega constant).

The rotor speed Omega is a state. A proportional governor demands motor torque
K_gov (Omega_set - Omega), limited to [0, Q_max] (the motor drives, it does not brake),
and the motor delivers it through a first-order lag tau_gov. The aerodynamic load on the
shaft is the paper's motor-torque curve, eq. (23), K_m delta_o, measured at the nominal
speed Omega_0, scaled with (Omega / Omega_0)^2 as blade-element torque at fixed pitch:

    tau_gov Q_m'  = sat(K_gov (Omega_set - Omega), 0, Q_max) - Q_m
    I_R Omega'    = Q_m - K_m delta_o (Omega / Omega_0)^2

A proportional governor droops under load: in equilibrium
K_gov (Omega_set - Omega) = K_m delta_o (Omega / Omega_0)^2 (:func:`governor_equilibrium`).
Thrust, flybar and cyclic moments and the tail thrust (geared to the rotor) then follow
Omega (their Omega^2 scale) in :func:`sitl.dynamics.state_derivative`.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def rotor_speed_rates(Omega_rad_s, Q_motor_Nm, delta_o_deg, Omega_0_rad_s, Omega_set_rad_s, K_gov_Nms_per_rad,
                      tau_gov_s, Q_max_Nm, I_R_kg_m2, K_m_Nm_per_deg):
    """(Omega_dot, Q_motor_dot) of the governed rotor; also returns the load torque (N m)."""
    Q_dem = K_gov_Nms_per_rad * (Omega_set_rad_s - Omega_rad_s)
    if Q_dem > Q_max_Nm:
        Q_dem = Q_max_Nm                                   # torque limit
    elif Q_dem < 0.0:
        Q_dem = 0.0                                        # the motor does not brake
    ratio = Omega_rad_s / Omega_0_rad_s
    Q_load = K_m_Nm_per_deg * delta_o_deg * ratio * ratio  # eq. (23) at Omega, scaled with Omega^2
    return (Q_motor_Nm - Q_load) / I_R_kg_m2, (Q_dem - Q_motor_Nm) / tau_gov_s, Q_load


@njit(cache=True, error_model="numpy")
def governor_equilibrium(delta_o_deg: float, Omega_0_rad_s: float, Omega_set_rad_s: float,
                         K_gov_Nms_per_rad: float, Q_max_Nm: float, K_m_Nm_per_deg: float) -> tuple[float, float]:
    """Steady (Omega_rad_s, Q_motor_Nm) at collective ``delta_o_deg``: the torque balance.

    Demand and load cross where K_gov (Omega_set - Omega) = a Omega^2, a = K_m delta_o / Omega_0^2,
    unless the crossing needs more than Q_max: then Q_m = Q_max and Omega = Omega_0 sqrt(Q_max / (K_m delta_o)).
    """
    a = K_m_Nm_per_deg * delta_o_deg / Omega_0_rad_s**2
    K = K_gov_Nms_per_rad
    if a <= 0.0:
        return float(Omega_set_rad_s), 0.0                 # no load (or a driving one): no droop, motor idle
    Omega = (-K + math.sqrt(K * K + 4.0 * a * K * Omega_set_rad_s)) / (2.0 * a)
    Q = a * Omega * Omega
    if Q > Q_max_Nm:
        Omega = math.sqrt(Q_max_Nm / a)
        Q = Q_max_Nm
    return float(Omega), float(Q)


def rotor_internal_state(params, delta_o_deg: float) -> tuple[float, float]:
    """(Omega_rad_s, Q_motor_Nm) in equilibrium at collective ``delta_o_deg``.

    Effect rotor_speed on: the governor's torque balance (droop); off: the paper's constant
    Omega and the eq. (23) torque (the kernel ignores both then; they keep the state ready
    for the effect to be switched on).
    """
    from sitl.params import derived

    d = derived(params)
    K_m = params["effects.motor_torque.K_m_Nm_per_deg"]
    if not params.effect_enabled("rotor_speed"):
        return d["Omega_rad_s"], K_m * delta_o_deg
    Omega_set = params["effects.rotor_speed.setpoint_rpm"] * 2 * math.pi / 60
    return governor_equilibrium(delta_o_deg, d["Omega_rad_s"], Omega_set,
                                params["effects.rotor_speed.governor_gain_Nm_s_per_rad"],
                                params["effects.rotor_speed.torque_max_Nm"], K_m)


def setpoint_for_hover_speed(Omega_hover_rad_s: float, delta_o_deg: float, Omega_0_rad_s: float,
                             K_gov_Nms_per_rad: float, K_m_Nm_per_deg: float) -> float:
    """Governor set speed Omega_set (rad/s) at which the rotor runs at ``Omega_hover_rad_s`` under collective
    ``delta_o_deg``: the torque balance of :func:`governor_equilibrium` solved for the set speed,
    Omega_set = Omega + K_m delta_o (Omega / Omega_0)^2 / K_gov (below the torque limit)."""
    ratio = Omega_hover_rad_s / Omega_0_rad_s
    return float(Omega_hover_rad_s + K_m_Nm_per_deg * delta_o_deg * ratio * ratio / K_gov_Nms_per_rad)
