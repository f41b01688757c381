"""Tail rotor, electronic gyro and motor torque (paper section 3.5.3, eqs. 23-25)."""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy")
def tail_thrust(delta_psi_deg, k_tail_N_per_deg):
    """Tail thrust T_T of eq. (24) with lambda_T neglected, as the paper's section 4.2.

    The geometric constant (n/2) a_T c_T rho pi R_T^3 Omega_T^2 B^3/3 is not given;
    it is taken from the measured moment M_dpsi = T_T L_T = 0.0474 N m/deg.
    """
    return k_tail_N_per_deg * delta_psi_deg


@njit(cache=True, error_model="numpy")
def yaw_moment(T_T_N, L_T_m, r_rad_s, K_g_Nms):
    """M_psi = T_T L_T - K_g omega_B3, eq. (25)."""
    return T_T_N * L_T_m - K_g_Nms * r_rad_s


@njit(cache=True, error_model="numpy")
def motor_torque(delta_o_deg, K_m_Nm_per_deg):
    """tau_m = -K_m delta_o, eq. (23)."""
    return -K_m_Nm_per_deg * delta_o_deg
