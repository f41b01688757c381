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

The averaged forms keep the yaw rate omega_B3 = r of eq. (12): it adds to the rotor speed
in the gyroscopic coupling (2 Omega + r) and in the restoring term (Omega + r)^2 beta,
so that they reproduce the exact eq. (17) in combined roll, pitch and yaw.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def tilt_quasi_steady(delta_phi_m, delta_theta_m, p_rad_s, q_rad_s, r_rad_s, P1, P2, alpha1, alpha2, Omega_rad_s):
    """Quasi-steady flybar tilt (beta_c, beta_s): the first-harmonic equations with beta_c' = beta_s' = 0.

      E bc + K bs = D p + (2 Omega + r) q - P1 P2 alpha1 d_theta
     -K bc + E bs = D q - (2 Omega + r) p + P1 P2 alpha1 d_phi
    with D = P1 alpha2 / Omega, K = D Omega and E = 2 Omega r + r^2 (the yaw-rate part of
    the (Omega + r)^2 beta term of eq. 17). With r = 0 (E = 0) and q = 0 this is the paper's
    beta_max = alpha1 P2 / alpha2 delta_phi - 2 Omega / (alpha2 P1) phi_dot with xi_max = pi,
    i.e. beta_c = -beta_max (section 4.1).
    """
    D = P1 * alpha2 / Omega_rad_s                     # damping of eq. (18), 1/s
    K = D * Omega_rad_s                               # restoring term of beta_dot in eq. (18), 1/s^2
    W = 2.0 * Omega_rad_s + r_rad_s                   # gyroscopic coupling (2 Omega + r), eqs. (12), (17)
    E = (2.0 * Omega_rad_s + r_rad_s) * r_rad_s       # (Omega + r)^2 - Omega^2, eqs. (12), (17)
    b1 = D * p_rad_s + W * q_rad_s - P1 * P2 * alpha1 * delta_theta_m
    b2 = D * q_rad_s - W * p_rad_s + P1 * P2 * alpha1 * delta_phi_m
    e = E / K                                         # written so that r = 0 gives the r-free form bit for bit
    den = K + E * e
    return (e * b1 - b2) / den, (b1 + e * b2) / den


@njit(cache=True, error_model="numpy")
def tilt_rates_first_harmonic(beta_c_rad, beta_s_rad, delta_phi_m, delta_theta_m, p_rad_s, q_rad_s, r_rad_s,
                              p_dot_rad_s2, q_dot_rad_s2, P1, P2, alpha1, alpha2, Omega_rad_s):
    """(beta_c_dot, beta_s_dot) of the first-harmonic flybar.

    The second row of eq. (17) with omega_F of eq. (12), small beta, is
      beta'' + D beta' + (Omega + r)^2 beta = P1 alpha1 L7/(L5 L6) delta_fly
          + D (q sin xi + p cos xi) + (2 Omega + r)(q cos xi - p sin xi) + p' cos xi + q' sin xi
    (xi' = xi + pi/2; the beta w^2 term, w the in-plane rate, is second order and dropped).
    Substituting eq. (27), beta = bc cos xi + bs sin xi, and collecting cos xi and sin xi:
      D bc' + 2 Omega bs' = p' + (2 Omega + r) q + D p - P1 P2 alpha1 d_theta - D Omega bs - E bc
     -2 Omega bc' + D bs' = q' - (2 Omega + r) p + D q + P1 P2 alpha1 d_phi  + D Omega bc - E bs
    with D = P1 alpha2 / Omega and E = 2 Omega r + r^2. The second derivatives bc'', bs''
    (the 2-Omega nutation) are dropped. The eigenvalues are about -D/2 = -12 1/s: the lag.
    """
    D = P1 * alpha2 / Omega_rad_s
    W = 2.0 * Omega_rad_s
    Wr = W + r_rad_s                                   # (2 Omega + r), eqs. (12), (17)
    E = Wr * r_rad_s                                   # 2 Omega r + r^2, eqs. (12), (17)
    b1 = (p_dot_rad_s2 + Wr * q_rad_s + D * p_rad_s - P1 * P2 * alpha1 * delta_theta_m
          - D * Omega_rad_s * beta_s_rad - E * beta_c_rad)
    b2 = (q_dot_rad_s2 - Wr * p_rad_s + D * q_rad_s + P1 * P2 * alpha1 * delta_phi_m
          + D * Omega_rad_s * beta_c_rad - E * beta_s_rad)
    det = D * D + W * W
    return (D * b1 - W * b2) / det, (W * b1 + D * b2) / det


@njit(cache=True, error_model="numpy")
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
