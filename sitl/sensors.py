"""Sensors: the paper's 6-DOF tracker (Polhemus, section 4) and a strapdown IMU.

The tracker gives 50 Hz position and attitude; its noise is white and Gaussian,
0.5 in RMS per position axis and 2 deg RMS per attitude angle by default.

The IMU is not in the paper (its helicopter flew none): it reads the specific
force and the body rates with white Gaussian noise per axis
(``sensors.accel_noise_m_s2``, ``sensors.gyro_noise_rad_s``); no bias, no scale
error, no vibration beyond what the model itself produces. It is what a user's
flight controller would have, and it makes the collective compliance (eq. 19)
observable on the heave stand (docs/identification.md, finding 3).

Two measurement-side effects (not in the paper) are options of these classes:
``sensor_bias`` adds a constant attitude bias (a small misalignment of the tracker's
receiver, added to the Euler angles) and a position offset (NED) to every tracker
reading; ``vibration`` adds rotor-synchronous terms to every IMU reading, at the rotor
azimuth xi (1/rev: in-plane imbalance force and rate wobble; 2/rev: the two-bladed
rotor's vertical shake and hub moment ripple):

    f_x += A1 cos xi,  f_y += A1 sin xi,  f_z += A2 cos 2 xi
    p   += G1 cos xi + G2 cos 2 xi,  q += G1 sin xi + G2 sin 2 xi

Neither draws random numbers, so neither changes a noise sequence.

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
#: :data:`FRAME_S` in whole microseconds (the vehicle's clock), derived from it.
FRAME_US = round(FRAME_S * 1e6)


@dataclass(frozen=True)
class Measurement:
    time_s: float
    pos_I_m: np.ndarray      # NED, m
    euler_rad: np.ndarray    # roll, pitch, yaw; yaw wrapped to (-pi, pi]


class Tracker:
    """Tracker noise model. ``rng`` is the only source of randomness."""

    def __init__(self, position_noise_m: float, attitude_noise_deg: float, rng: np.random.Generator,
                 attitude_bias_rad=None, position_offset_I_m=None):
        self.position_noise_m = float(position_noise_m)
        self.attitude_noise_rad = math.radians(attitude_noise_deg)
        self.rng = rng
        self.attitude_bias_rad = None if attitude_bias_rad is None else np.asarray(attitude_bias_rad, float)
        self.position_offset_I_m = None if position_offset_I_m is None else np.asarray(position_offset_I_m, float)

    def measure(self, time_s: float, pos_I_m, euler_rad) -> Measurement:
        noise = self.rng.standard_normal(6)
        pos = np.asarray(pos_I_m, float) + self.position_noise_m * noise[:3]
        eul = np.asarray(euler_rad, float) + self.attitude_noise_rad * noise[3:]
        if self.position_offset_I_m is not None:
            pos = pos + self.position_offset_I_m        # effect sensor_bias: tracker origin offset
        if self.attitude_bias_rad is not None:
            eul = eul + self.attitude_bias_rad          # effect sensor_bias: receiver misalignment
        eul[2] = wrap_pi(eul[2])
        return Measurement(time_s, pos, eul)


@dataclass(frozen=True)
class ImuReading:
    time_s: float
    accel_B_m_s2: np.ndarray   # specific force, body FRD, m/s^2
    omega_B_rad_s: np.ndarray  # body rates, rad/s


class Imu:
    """IMU noise model. ``rng`` is the only source of randomness."""

    def __init__(self, accel_noise_m_s2: float, gyro_noise_rad_s: float, rng: np.random.Generator,
                 vibration=None):
        self.accel_noise_m_s2 = float(accel_noise_m_s2)
        self.gyro_noise_rad_s = float(gyro_noise_rad_s)
        self.rng = rng
        #: (A1 m/s^2, A2 m/s^2, G1 rad/s, G2 rad/s) of the 1/rev and 2/rev vibration, or None
        self.vibration = None if vibration is None else tuple(float(v) for v in vibration)

    def measure(self, time_s: float, accel_B_m_s2, omega_B_rad_s, xi_rad: float = 0.0) -> ImuReading:
        """A reading; ``xi_rad`` is the rotor azimuth (phase of the vibration, if on)."""
        noise = self.rng.standard_normal(6)
        acc = np.asarray(accel_B_m_s2, float) + self.accel_noise_m_s2 * noise[:3]
        gyr = np.asarray(omega_B_rad_s, float) + self.gyro_noise_rad_s * noise[3:]
        if self.vibration is not None:
            A1, A2, G1, G2 = self.vibration
            c1, s1, c2, s2 = math.cos(xi_rad), math.sin(xi_rad), math.cos(2 * xi_rad), math.sin(2 * xi_rad)
            acc = acc + np.array([A1 * c1, A1 * s1, A2 * c2])
            gyr = gyr + np.array([G1 * c1 + G2 * c2, G1 * s1 + G2 * s2, 0.0])
        return ImuReading(time_s, acc, gyr)


def wrap_pi(angle_rad: float) -> float:
    """Wrap to (-pi, pi]."""
    a = math.fmod(angle_rad + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi
