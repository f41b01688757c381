"""The paper's 6-DOF tracker (Polhemus, section 4): 50 Hz position and attitude.

Noise is white and Gaussian, drawn from an explicit ``numpy.random.Generator``:
0.5 in RMS per position axis and 2 deg RMS per attitude angle by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measurement:
    time_s: float
    pos_I_m: np.ndarray      # NED, m
    euler_rad: np.ndarray    # roll, pitch, yaw; yaw wrapped to (-pi, pi]


class Tracker:
    """Tracker noise model. ``rng`` is the only source of randomness."""

    def __init__(self, position_noise_m: float, attitude_noise_deg: float, rng: np.random.Generator):
        self.position_noise_m = float(position_noise_m)
        self.attitude_noise_rad = math.radians(attitude_noise_deg)
        self.rng = rng

    def measure(self, time_s: float, pos_I_m, euler_rad) -> Measurement:
        noise = self.rng.standard_normal(6)
        pos = np.asarray(pos_I_m, float) + self.position_noise_m * noise[:3]
        eul = np.asarray(euler_rad, float) + self.attitude_noise_rad * noise[3:]
        eul[2] = wrap_pi(eul[2])
        return Measurement(time_s, pos, eul)


def wrap_pi(angle_rad: float) -> float:
    """Wrap to (-pi, pi]."""
    a = math.fmod(angle_rad + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi
