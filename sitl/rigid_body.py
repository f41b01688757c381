"""Rigid-body kinematics and dynamics of the fuselage (paper section 3.2).

All functions are numba-compiled and pure. Frames: I is the inertial frame (NED,
z down, as the paper's with gravity +m g along z_I), B the body frame.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def rotation_IB(phi_rad, theta_rad, psi_rad):
    """R_IB from ZYX Euler angles (section 3.1): v_I = R_IB v_B."""
    R_IB = np.empty((3, 3))
    rotation_into(phi_rad, theta_rad, psi_rad, R_IB)
    return R_IB


@njit(cache=True, error_model="numpy")
def rotation_into(phi_rad, theta_rad, psi_rad, R_IB):
    """Write R_IB (section 3.1) into a preallocated 3x3 array; returns (cos phi, sin phi, cos theta, sin theta)."""
    cph, sph = math.cos(phi_rad), math.sin(phi_rad)
    cth, sth = math.cos(theta_rad), math.sin(theta_rad)
    cps, sps = math.cos(psi_rad), math.sin(psi_rad)
    R_IB[0, 0] = cps * cth
    R_IB[0, 1] = cps * sth * sph - sps * cph
    R_IB[0, 2] = cps * sth * cph + sps * sph
    R_IB[1, 0] = sps * cth
    R_IB[1, 1] = sps * sth * sph + cps * cph
    R_IB[1, 2] = sps * sth * cph - cps * sph
    R_IB[2, 0] = -sth
    R_IB[2, 1] = cth * sph
    R_IB[2, 2] = cth * cph
    return cph, sph, cth, sth


@njit(cache=True, error_model="numpy")
def euler_rates_from_omega_B(phi_rad, theta_rad, omega_B):
    """[phi_dot, theta_dot, psi_dot] = Upsilon omega_B, Upsilon the inverse of eq. (1)."""
    return euler_rates_from_trig(math.cos(phi_rad), math.sin(phi_rad), math.cos(theta_rad), math.tan(theta_rad),
                                 omega_B)


@njit(cache=True, error_model="numpy")
def euler_rates_from_trig(cos_phi, sin_phi, cos_theta, tan_theta, omega_B):
    """:func:`euler_rates_from_omega_B` from the angles' cosines, sines and tangent (those of the rotation reused)."""
    p, q, r = omega_B[0], omega_B[1], omega_B[2]
    return (p + sin_phi * tan_theta * q + cos_phi * tan_theta * r,
            cos_phi * q - sin_phi * r,
            (sin_phi * q + cos_phi * r) / cos_theta)


@njit(cache=True, error_model="numpy")
def omega_B_from_euler_rates(phi_rad, theta_rad, euler_dot):
    """omega_B from Euler-angle rates, eq. (1)."""
    cph, sph = math.cos(phi_rad), math.sin(phi_rad)
    cth, sth = math.cos(theta_rad), math.sin(theta_rad)
    out = np.empty(3)
    out[0] = euler_dot[0] - euler_dot[2] * sth
    out[1] = euler_dot[1] * cph + euler_dot[2] * cth * sph
    out[2] = -euler_dot[1] * sph + euler_dot[2] * cth * cph
    return out


@njit(cache=True, error_model="numpy")
def angular_acceleration_B(omega_B, tau_B_Nm, I_xx, I_yy, I_zz):
    """omega_B_dot = I^-1 (tau_B - omega_B x I omega_B), eq. (5) with I_xz neglected (section 3.2)."""
    p, q, r = omega_B[0], omega_B[1], omega_B[2]
    return ((tau_B_Nm[0] - (q * r * I_zz - r * q * I_yy)) / I_xx,
            (tau_B_Nm[1] - (r * p * I_xx - p * r * I_zz)) / I_yy,
            (tau_B_Nm[2] - (p * q * I_yy - q * p * I_xx)) / I_zz)


@njit(cache=True, error_model="numpy")
def linear_acceleration_I(R_IB, f_B_N, mass_kg):
    """v_I_dot = R_IB f_B / m, eq. (5) (gravity is inside f_B, eq. 3)."""
    f0, f1, f2 = f_B_N
    return ((R_IB[0, 0] * f0 + R_IB[0, 1] * f1 + R_IB[0, 2] * f2) / mass_kg,
            (R_IB[1, 0] * f0 + R_IB[1, 1] * f1 + R_IB[1, 2] * f2) / mass_kg,
            (R_IB[2, 0] * f0 + R_IB[2, 1] * f1 + R_IB[2, 2] * f2) / mass_kg)
