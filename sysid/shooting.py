"""Multiple shooting: what the gray-box fit (:mod:`sysid.graybox`) and the discrepancy replay
(:mod:`sysid.discrepancy`) share.

Both cut a record into short horizons and start each from a state estimated from the readings
around its first sample; the estimate is defined here once:

* :func:`local_fit` - value and time derivative of each signal at each start, from a least-squares
  quadratic over +-``half_width`` samples (a local Savitzky-Golay fit: it passes a parabola exactly
  and averages white noise over the 2 ``half_width`` + 1 samples);
* :func:`body_rates` - body rates from Euler angles and their rates, eq. (1)
  (:func:`sitl.rigid_body.omega_B_from_euler_rates`).
"""

from __future__ import annotations

import numpy as np

from sitl.rigid_body import omega_B_from_euler_rates
from sitl.sensors import FRAME_S

__all__ = ["HALF_WIDTH", "body_rates", "local_fit"]

#: Samples each side of a start used by :func:`local_fit` (0.12 s at 50 Hz).
HALF_WIDTH = 6


def local_fit(Y: np.ndarray, starts, half_width: int = HALF_WIDTH, dt_s: float = FRAME_S):
    """``(value, derivative)``, each ``(len(starts), m)``: a quadratic in time fitted by least squares to
    ``Y[k - half_width : k + half_width + 1]`` (``Y`` is ``(n, m)`` or ``(n,)``) around each start ``k``,
    evaluated at ``k``. Starts closer than ``half_width`` to either end are an error."""
    Y = np.asarray(Y, float)
    flat = Y.ndim == 1
    Y = Y[:, None] if flat else Y
    starts = np.asarray(starts, int)
    if starts.size and (starts.min() < half_width or starts.max() + half_width >= Y.shape[0]):
        raise ValueError(f"shooting starts must lie {half_width} samples inside the record of {Y.shape[0]}")
    tt = np.arange(-half_width, half_width + 1) * dt_s
    pinv = np.linalg.pinv(np.vander(tt, 3, increasing=True))  # rows: value, slope, curvature / 2
    segs = np.stack([Y[k - half_width:k + half_width + 1] for k in starts]) if starts.size \
        else np.zeros((0, 2 * half_width + 1, Y.shape[1]))
    c = np.einsum("ij,hjm->him", pinv, segs)
    value, slope = c[:, 0], c[:, 1]
    return (value[:, 0], slope[:, 0]) if flat else (value, slope)


def body_rates(euler_rad: np.ndarray, euler_dot_rad_s: np.ndarray) -> np.ndarray:
    """omega_B (rad/s), ``(h, 3)``, from Euler angles and their rates ``(h, 3)``: eq. (1)."""
    euler_rad = np.atleast_2d(np.asarray(euler_rad, float))
    euler_dot_rad_s = np.atleast_2d(np.asarray(euler_dot_rad_s, float))
    out = np.empty((euler_rad.shape[0], 3))
    for i in range(euler_rad.shape[0]):
        out[i] = omega_B_from_euler_rates(euler_rad[i, 0], euler_rad[i, 1], euler_dot_rad_s[i])  # eq. (1)
    return out
