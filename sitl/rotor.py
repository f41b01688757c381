"""Main rotor: inflow (eqs. 6-8), thrust (20), swashplate (9-10) and cyclic moments (21-22, 29).

Pure numba functions; arguments carry units in their names.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def hub_velocity_B(omega_B, v_B, l_r_m, h_r_m):
    """v_q^b = omega_B x q_b + v_B with q_b = [l_r, 0, -h_r], eq. (6)."""
    qx, qy, qz = l_r_m, 0.0, -h_r_m
    p, q, r = omega_B[0], omega_B[1], omega_B[2]
    return (q * qz - r * qy + v_B[0], r * qx - p * qz + v_B[1], p * qy - q * qx + v_B[2])


@njit(cache=True, error_model="numpy")
def thrust_and_inflow(theta_o_rad, v_hub_x, v_hub_y, v_hub_z, k_T_N, B_tip, R_m, Omega_rad_s,
                      rho_kg_m3, area_m2, kappa_nu, v_i_guess_m_s):
    """Main-rotor thrust T (eq. 20) with the inflow ratio of eqs. (7-8).

    The induced velocity v_i, which the paper leaves open, comes from momentum
    theory (Glauert): T = 2 rho A v_i sqrt((V_c + v_i)^2 + V_h^2), solved together
    with eq. (20) by Newton's method. V_c = -v_hub_z is the climb speed (z_B down),
    V_h the in-plane hub speed. ``kappa_nu`` scales the descent ratio nu in eq. (8).
    ``v_i_guess_m_s`` (0 for none) starts the iteration; the result does not depend
    on it beyond the 1e-12 m/s convergence tolerance.

    Returns (T_N, v_i_m_s, lambda).
    """
    tip_speed = R_m * Omega_rad_s
    V_c = -v_hub_z                      # climb speed along -z_B, from nu of eq. (7)
    Vh2 = v_hub_x * v_hub_x + v_hub_y * v_hub_y + 1e-4
    c_theta = k_T_N * B_tip**3 / 3.0 * theta_o_rad
    c_lam = k_T_N * B_tip**2 / 2.0 / tip_speed
    two_rho_A = 2.0 * rho_kg_m3 * area_m2
    # initial guess: hover induced velocity for the blade-element thrust at zero inflow
    T0 = c_theta - c_lam * kappa_nu * V_c
    v = math.copysign(math.sqrt(abs(T0) / two_rho_A + 1e-6), T0)
    if v_i_guess_m_s != 0.0 and abs(v_i_guess_m_s - v) < 0.5 * abs(v) + 0.5:
        v = v_i_guess_m_s
    for _ in range(30):
        w = V_c + v
        S = math.sqrt(w * w + Vh2)
        g = c_theta - c_lam * (kappa_nu * V_c + v) - two_rho_A * v * S
        dg = -c_lam - two_rho_A * (S + v * w / S)
        step = g / dg
        if step > 2.0:
            step = 2.0
        elif step < -2.0:
            step = -2.0
        v -= step
        if abs(step) < 1e-12:
            break
    lam = (kappa_nu * V_c + v) / tip_speed   # eq. (8): lambda = -kappa nu + v_i / (R Omega)
    T = k_T_N * (B_tip**3 / 3.0 * theta_o_rad - B_tip**2 / 2.0 * lam)   # eq. (20)
    return T, v, lam


@njit(cache=True, error_model="numpy")
def cyclic_moments_averaged(delta_phi_m, delta_theta_m, beta_c_rad, beta_s_rad, p_rad_s, q_rad_s,
                            P3_N, alpha3, alpha4, L1, L2, L3, L4, L8, L9, Omega_rad_s):
    """Per-revolution roll and pitch moments, closed form of eqs. (21-22) with (27).

    beta = beta_c cos(xi) + beta_s sin(xi) is eq. (27) with
    beta_c = beta_max cos(xi_max), beta_s = beta_max sin(xi_max).
    """
    M_phi = P3_N * (alpha3 * (L3 * L8 / L9 * delta_phi_m - L2 * L4 * beta_c_rad)
                    - alpha4 * L1 * (L2 + L3) * p_rad_s / Omega_rad_s)
    M_theta = P3_N * (alpha3 * (L3 * L8 / L9 * delta_theta_m - L2 * L4 * beta_s_rad)
                      - alpha4 * L1 * (L2 + L3) * q_rad_s / Omega_rad_s)
    return M_phi, M_theta


@njit(cache=True, error_model="numpy")
def swashplate(delta_phi_m, delta_theta_m, xi_rad, L8, L9):
    """delta_cyc (eq. 9) and delta_fly (eq. 10) at rotor azimuth xi."""
    s, c = math.sin(xi_rad), math.cos(xi_rad)
    delta_cyc = -L8 / L9 * (delta_theta_m * s + delta_phi_m * c)   # eq. (9)
    delta_fly = -L8 / L9 * (delta_theta_m * c - delta_phi_m * s)   # eq. (10)
    return delta_cyc, delta_fly


@njit(cache=True, error_model="numpy")
def cyclic_moments_blade(delta_phi_m, delta_theta_m, beta_rad, xi_rad, p_rad_s, q_rad_s,
                         n_blades, rho_kg_m3, a_per_rad, c_m, R_m, B_tip, Omega_rad_s,
                         alpha3, alpha4, L1, L2, L3, L4, L8, L9):
    """Instantaneous roll and pitch moments of the blades at azimuth xi (integrand of eq. 21).

    Both blades of the two-bladed hub give the same moment (the second blade sees
    -theta_cyc at xi + pi), so the sum is n times the first blade's; its average over
    a revolution is the closed form of :func:`cyclic_moments_averaged`, and the
    remainder is the 2/rev ripple.
    """
    s, c = math.sin(xi_rad), math.cos(xi_rad)
    delta_cyc, _ = swashplate(delta_phi_m, delta_theta_m, xi_rad, L8, L9)
    omega_M2 = -q_rad_s * s - p_rad_s * c                                   # main blade rate, section 3.5.2
    k = L1 * (L2 + L3)
    theta_cyc = alpha3 * (L3 / k * delta_cyc + L2 * L4 / k * beta_rad) - alpha4 * omega_M2 / Omega_rad_s
    K = rho_kg_m3 * Omega_rad_s**2 * a_per_rad * c_m * B_tip**4 * R_m**4 / 8.0   # eq. (22) integrated over r
    M_phi = n_blades * K * theta_cyc * (-c)     # -sin(xi + pi/2), eq. (21)
    M_theta = n_blades * K * theta_cyc * (-s)   # cos(xi + pi/2), eq. (21)
    return M_phi, M_theta
