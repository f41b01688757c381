"""Sensors: the paper's 6-DOF tracker (Polhemus, section 4) and a strapdown IMU.

The tracker gives 50 Hz position and attitude; its noise is white and Gaussian,
0.5 in RMS per position axis and 2 deg RMS per attitude angle by default.

The IMU is not in the paper (its helicopter flew none): it reads the specific
force and the body rates with white Gaussian noise per axis
(``sensors.accel_noise_m_s2``, ``sensors.gyro_noise_rad_s``); no bias, no scale
error, no vibration beyond what the model itself produces. It is what a user's
flight controller would have, and it makes the collective compliance (eq. 19)
observable on the heave stand (docs/identification.md, finding 3).

Every draw comes from an explicit ``numpy.random.Generator``; the tracker and the
IMU have generators of their own, so reading the IMU never changes the tracker's
noise sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: The frame of the paper's 50 Hz 6-DOF tracker, and so of the vehicle's telemetry, the pilots'
#: loops and the analyses' grid, s. The one definition of the 50 Hz frame.
FRAME_S = 0.02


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


@dataclass(frozen=True)
class ImuReading:
    time_s: float
    accel_B_m_s2: np.ndarray   # specific force, body FRD, m/s^2
    omega_B_rad_s: np.ndarray  # body rates, rad/s


class Imu:
    """IMU noise model. ``rng`` is the only source of randomness."""

    def __init__(self, accel_noise_m_s2: float, gyro_noise_rad_s: float, rng: np.random.Generator):
        self.accel_noise_m_s2 = float(accel_noise_m_s2)
        self.gyro_noise_rad_s = float(gyro_noise_rad_s)
        self.rng = rng

    def measure(self, time_s: float, accel_B_m_s2, omega_B_rad_s) -> ImuReading:
        noise = self.rng.standard_normal(6)
        acc = np.asarray(accel_B_m_s2, float) + self.accel_noise_m_s2 * noise[:3]
        gyr = np.asarray(omega_B_rad_s, float) + self.gyro_noise_rad_s * noise[3:]
        return ImuReading(time_s, acc, gyr)


def wrap_pi(angle_rad: float) -> float:
    """Wrap to (-pi, pi]."""
    a = math.fmod(angle_rad + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi
