"""Servo dynamics (not in the paper): which servos the ``servo_delay`` lag acts on, and the rate limit and
2nd-order bandwidth of the effect ``servo_dynamics``.

Each servo channel (cyclic roll and pitch share the cyclic parameters; collective; tail)
is a position loop of natural frequency omega_n and damping zeta whose speed saturates
at the rate limit R:

    a      = omega_n^2 (c - y) - 2 zeta omega_n v
    y'     = sat(v, -R, R)
    v'     = a, held at 0 while |v| >= R and a pushes v further out

Below the rate limit this is the linear H(s) = omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2);
a large step is followed at the slope R. omega_n comes from the -3 dB bandwidth
(:func:`omega_n_from_bandwidth`). Units are those of the command: m of swashplate
displacement for the cyclic (the paper's delta_phi, delta_theta), deg for collective
and tail pitch. The input c is the command after the servo_delay lag when that effect is on.
"""

from __future__ import annotations

import math

from numba import njit

#: The commands (indices into the command vector: delta_phi, delta_theta, delta_o, delta_psi) that the
#: servo_delay lag acts on, per value of ``effects.servo_delay.axes``.
SERVO_DELAY_AXES = {"all": (0, 1, 2, 3), "cyclic": (0, 1), "collective": (2,), "tail": (3,)}


def lagged_commands(axes: str) -> tuple:
    """Command indices the servo_delay lag acts on for ``effects.servo_delay.axes`` = ``axes``."""
    return SERVO_DELAY_AXES[axes]


@njit(cache=True, error_model="numpy")
def servo_rates(c, y, v, rate_max, omega_n_rad_s, zeta):
    """(y_dot, v_dot) of one servo channel."""
    a = omega_n_rad_s * omega_n_rad_s * (c - y) - 2.0 * zeta * omega_n_rad_s * v
    if (v >= rate_max and a > 0.0) or (v <= -rate_max and a < 0.0):
        a = 0.0
    yd = v
    if yd > rate_max:
        yd = rate_max
    elif yd < -rate_max:
        yd = -rate_max
    return yd, a


def omega_n_from_bandwidth(bandwidth_hz: float, zeta: float) -> float:
    """Natural frequency (rad/s) whose 2nd-order |H| = 1/sqrt(2) at ``bandwidth_hz``.

    |H(j w)|^2 = 1 / ((1 - x^2)^2 + (2 zeta x)^2), x = w / omega_n; = 1/2 at
    x^2 = 1 - 2 zeta^2 + sqrt((1 - 2 zeta^2)^2 + 1) (x = 1 for zeta = 1/sqrt 2).
    """
    k = 1.0 - 2.0 * zeta * zeta
    x = math.sqrt(k + math.sqrt(k * k + 1.0))
    return 2.0 * math.pi * bandwidth_hz / x
