"""The paper's analytic SISO forms, evaluated with a parameter set.

These are the oracles the linearisation is tested against:
- roll and pitch: eq. (30) (quasi-steady flybar);
- yaw: Psi / M_dpsi = (1/I_zz) / (s (s + K_g / I_zz)) (section 4.2);
- heave: Z / delta_o = K3K4 / ((s^2 + K1 s + K2)(s^2 + K5 s + K6)) (section 4.3), with
  K1, K2, K3 derived here in closed form for this model's inflow (momentum theory
  with the descent correction kappa, eq. 8) and ground effect; K3 reduces to the
  paper's nacrho pi R^3 Omega^2 B^3 / (6 m) when the induced velocity is frozen.
"""

from __future__ import annotations

import math

from sitl.params import Params, derived


def roll_pitch_eq30(params: Params, axis: str) -> dict:
    """Eq. (30): Phi/delta_phi = K / (s (s + a)), K and a per axis (delta in m)."""
    d = derived(params)
    P1, P2, P3, Om = d["P1_per_s2"], d["P2_per_m"], d["P3_N"], d["Omega_rad_s"]
    a1, a2 = params["flybar.alpha1"], params["flybar.alpha2"]
    a3, a4 = params["hub.alpha3"], params["hub.alpha4"]
    L = {i: params[f"hub.L{i}_m"] for i in range(1, 10)}
    inertia = params["body.I_xx_kg_m2"] if axis == "roll" else params["body.I_yy_kg_m2"]
    fb = 1.0 if params.effect_enabled("flybar") else 0.0
    num = a3 * P3 * L[3] * L[8] / L[9] + fb * a1 * a3 / a2 * P2 * P3 * L[2] * L[4]
    damp = fb * 2 * a3 * P3 * L[2] * L[4] * Om / (a2 * P1) + a4 * P3 * L[1] * (L[2] + L[3]) / Om
    return {"K": num / inertia, "a": damp / inertia, "M_delta_Nm_per_m": num, "M_rate_Nms": damp}


def yaw(params: Params) -> dict:
    """Psi / M_dpsi = (1/I_zz) / (s (s + K_g/I_zz)); M_dpsi in N m."""
    I_zz = params["body.I_zz_kg_m2"]
    K_g = params["effects.tail_gyro.K_g_Nms_per_rad"] if params.effect_enabled("tail_gyro") else 0.0
    return {"K": 1.0 / I_zz, "a": K_g / I_zz}


def heave(params: Params, hub_height_m: float | None = None) -> dict:
    """K1..K6 of section 4.3 for this model at hover at ``hub_height_m`` (heave stand).

    With T = G(h) T_oge, T_oge = k1 theta - k2 (kappa V_c + v_i) (eqs. 8, 20) and
    T_oge = 2 rho A v_i |V_c + v_i| (momentum theory), linearising at V_c = 0,
    v_i = v_h with c = 2 rho A v_h gives
      dT/dtheta = G k1 2c / (2c + k2),   dT/dV_c = -G k2 (kappa - 1/2) 2c / (2c + k2),
    and with G = 1/(1 - k x^2), x = R/(4h): dT/dh = -T 2 k x^2 / (h (1 - k x^2)).
    """
    d = derived(params)
    m, g, rho = params["body.mass_kg"], params["body.g_m_s2"], params["body.rho_kg_m3"]
    B, R = params["rotor.tip_loss_B"], params["rotor.radius_R_m"]
    h = params["stands.heave_hub_height_m"] if hub_height_m is None else hub_height_m
    kge = params["effects.ground_effect.strength"] if params.effect_enabled("ground_effect") else 0.0
    x2 = min((R / (4 * h)) ** 2, 0.25)
    G = 1.0 / (1.0 - kge * x2)
    T = m * g
    v_h = math.sqrt(T / G / (2 * rho * d["disc_area_m2"]))
    c = 2 * rho * d["disc_area_m2"] * v_h
    k1 = d["k_T_N"] * B**3 / 3
    k2 = d["k_T_N"] * B**2 / 2 / d["tip_speed_m_s"]
    kappa = params["inflow.descent_correction_kappa"]
    f = 2 * c / (2 * c + k2)
    K3_per_rad = G * k1 * f / m
    K1 = G * k2 * (kappa - 0.5) * f / m
    K2 = g * 2 * kge * x2 / (h * (1 - kge * x2)) if (R / (4 * h)) ** 2 < 0.25 else 0.0
    cc = params.effect_enabled("collective_compliance")
    K5 = params["effects.collective_compliance.K5_per_s"] if cc else None
    K6 = params["effects.collective_compliance.K6_per_s2"] if cc else None
    K3 = K3_per_rad * math.pi / 180
    K4 = d["K4_per_s2"] if cc else None
    return {"K1": K1, "K2": K2, "K3_per_deg": K3, "K4": K4, "K5": K5, "K6": K6,
            "K3K4": K3 * K4 if cc else None, "G": G, "v_h_m_s": v_h}
