"""Bell-Hiller flybar (paper section 3.4, eqs. 11-18, and 27).

Three forms share the physics of eq. (17), second row:
- :func:`flap_acceleration_blade`: the rotating-frame flap angle beta(xi) of eq. (17)
  with omega_F of eq. (12), for the blade fidelity;
- :func:`tilt_rates_first_harmonic`: beta = beta_c cos xi + beta_s sin xi (eq. 27)
  substituted into the small-angle eq. (18) generalised to roll and pitch, keeping the
  first-order terms in the slowly varying beta_c, beta_s (the ~80 ms lag) and
  dropping their second derivatives (the 2-Omega nutation);
- :func:`tilt_quasi_steady`: the same with beta_c, beta_s in equilibrium, which is the
  paper's section 4.1 solution (beta_max, xi_max) extended to both axes.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def tilt_quasi_steady(delta_phi_m, delta_theta_m, p_rad_s, q_rad_s, P1, P2, alpha1, alpha2, Omega_rad_s):
    """Quasi-steady flybar tilt (beta_c, beta_s).

    On the roll stand (q = 0) this is the paper's
    beta_max = alpha1 P2 / alpha2 delta_phi - 2 Omega / (alpha2 P1) phi_dot with xi_max = pi,
    i.e. beta_c = -beta_max (section 4.1).
    """
    D = P1 * alpha2 / Omega_rad_s                     # damping of eq. (18), 1/s
    beta_c = (2.0 * Omega_rad_s * p_rad_s - D * q_rad_s - P1 * P2 * alpha1 * delta_phi_m) / (D * Omega_rad_s)
    beta_s = (2.0 * Omega_rad_s * q_rad_s + D * p_rad_s - P1 * P2 * alpha1 * delta_theta_m) / (D * Omega_rad_s)
    return beta_c, beta_s


@njit(cache=True)
def tilt_rates_first_harmonic(beta_c_rad, beta_s_rad, delta_phi_m, delta_theta_m, p_rad_s, q_rad_s,
                              p_dot_rad_s2, q_dot_rad_s2, P1, P2, alpha1, alpha2, Omega_rad_s):
    """(beta_c_dot, beta_s_dot) of the first-harmonic flybar.

    Substituting eq. (27) into eq. (18) (both axes) and collecting cos xi and sin xi:
      D bc' + 2 Omega bs' = p' + 2 Omega q + D p - P1 P2 alpha1 d_theta - D Omega bs
     -2 Omega bc' + D bs' = q' - 2 Omega p + D q + P1 P2 alpha1 d_phi  + D Omega bc
    with D = P1 alpha2 / Omega. The eigenvalues are about -D/2 = -12 1/s: the lag.
    """
    D = P1 * alpha2 / Omega_rad_s
    W = 2.0 * Omega_rad_s
    b1 = p_dot_rad_s2 + W * q_rad_s + D * p_rad_s - P1 * P2 * alpha1 * delta_theta_m - D * Omega_rad_s * beta_s_rad
    b2 = q_dot_rad_s2 - W * p_rad_s + D * q_rad_s + P1 * P2 * alpha1 * delta_phi_m + D * Omega_rad_s * beta_c_rad
    det = D * D + W * W
    return (D * b1 - W * b2) / det, (W * b1 + D * b2) / det


@njit(cache=True)
def flap_acceleration_blade(beta_rad, beta_dot_rad_s, xi_rad, omega_B, omega_dot_B, delta_fly_m,
                            P1, alpha1, alpha2, L5, L6, L7, Omega_rad_s):
    """beta_ddot from the second row of eq. (17) with omega_F of eq. (12).

    xi' = xi + pi/2 is the flybar azimuth; xi_dot' = Omega (constant rotor speed).
    tau_F2 / I_f = P1 theta_fly with theta_fly of eq. (15) integrated as in eq. (14).
    """
    xp = xi_rad + 0.5 * math.pi
    cxp, sxp = math.cos(xp), math.sin(xp)
    cb, sb = math.cos(beta_rad), math.sin(beta_rad)
    p, q, r = omega_B[0], omega_B[1], omega_B[2]
    pd, qd = omega_dot_B[0], omega_dot_B[1]
    w = p * cxp + q * sxp
    omega_F1 = -r * sb + cb * w - Omega_rad_s * sb                # eq. (12)
    omega_F2 = q * cxp - p * sxp + beta_dot_rad_s                 # eq. (12)
    omega_F3 = r * cb + sb * w + Omega_rad_s * cb                 # eq. (12)
    theta_fly = alpha1 * L7 / (L5 * L6) * delta_fly_m - alpha2 * omega_F2 / Omega_rad_s   # eq. (15)
    # eq. (17): I_f omega_F2_dot - I_f omega_F1 omega_F3 = tau_F2 = I_f P1 theta_fly
    omega_F2_dot = P1 * theta_fly + omega_F1 * omega_F3
    # omega_F2_dot = q_dot cos xi' - p_dot sin xi' - Omega (q sin xi' + p cos xi') + beta_ddot
    return omega_F2_dot - (qd * cxp - pd * sxp) + Omega_rad_s * (q * sxp + p * cxp)
