"""Fuselage profile drag D_F of eq. (3); the paper gives no model, see docs/model.md."""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy")
def drag_B(v_B, rho_kg_m3, CdA_x_m2, CdA_y_m2, CdA_z_m2):
    """(D_Fx, D_Fy, D_Fz) = 1/2 rho CdA_i |v_i| v_i along each body axis (still air)."""
    h = 0.5 * rho_kg_m3
    return (h * CdA_x_m2 * abs(v_B[0]) * v_B[0],
            h * CdA_y_m2 * abs(v_B[1]) * v_B[1],
            h * CdA_z_m2 * abs(v_B[2]) * v_B[2])
