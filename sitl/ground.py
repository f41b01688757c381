"""Ground: ground effect on thrust and the skid contact."""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy")
def ground_effect_factor(hub_height_m, R_m, strength):
    """T / T_oge = 1 / (1 - k (R / 4 h)^2) (Cheeseman-Bennett), h the hub height.

    The paper's heave identification (section 4.3) linearises this as K_2 z.
    The ratio (R/4h)^2 is capped at 0.25 so the factor stays finite (<= 4/3 at k = 1)
    when the hub is very close to the ground.
    """
    h = hub_height_m if hub_height_m > 1e-3 else 1e-3
    x2 = (R_m / (4.0 * h)) ** 2
    if x2 > 0.25:
        x2 = 0.25
    return 1.0 / (1.0 - strength * x2)
