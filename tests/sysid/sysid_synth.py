"""Synthetic stand data for the sysid tests: known continuous transfer functions,
exact zero-order-hold discretisation, a pilot-like input, and the paper's tracker
noise (2 deg RMS attitude, 0.5 in RMS position), packed as a read tlog
(``{message: {field: ndarray}}``, the form of ``flightlog.tlog.read_tlog``).

The truth is computed here independently of ``sysid``: ``scipy.signal`` for the
dynamics, the ``[sticks]`` linear mapping written out by hand for PWM to
command units.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

DT = 0.02
ATT_NOISE_RAD = math.radians(2.0)
POS_NOISE_M = 0.5 * 0.0254

CHANNEL = {"roll": 1, "pitch": 2, "heave": 3, "yaw": 4}


def pilot_multisine(n, rng, amp=0.35, f_lo=0.1, f_hi=3.0, dt=DT):
    """Zero-mean random-phase multisine in normalised stick units (peak ``amp``)."""
    t = np.arange(n) * dt
    T = n * dt
    ks = np.arange(max(1, int(np.ceil(f_lo * T))), int(f_hi * T) + 1)
    ph = rng.uniform(0, 2 * np.pi, ks.size)
    x = np.zeros(n)
    for k, p in zip(ks, ph, strict=True):
        x += np.sin(2 * np.pi * k / T * t + p)
    return amp * x / np.max(np.abs(x))


def stick_to_pwm(stick, axis):
    """Normalised stick (-1..1; collective 0..1) to integer PWM us."""
    if axis == "heave":
        return np.round(1000 + 1000 * np.clip(stick, 0, 1)).astype(int)
    return np.round(1500 + 500 * np.clip(stick, -1, 1)).astype(int)


def pwm_to_command(pwm, axis, cyclic_max_m=0.006, coll_max_deg=12.0, yaw_max_deg=15.0, m_dpsi=0.0474):
    """The [sticks] linear mapping, written out independently of sysid."""
    pwm = np.asarray(pwm, float)
    if axis in ("roll", "pitch"):
        return (pwm - 1500) / 500 * cyclic_max_m
    if axis == "heave":
        return (pwm - 1000) / 1000 * coll_max_deg
    return (pwm - 1500) / 500 * yaw_max_deg * m_dpsi


def closed_loop_stand(num, den, n, rng, axis, kp=0.0, kd=0.0, amp=0.35, trim=0.0, x0_out=0.0, f_hi=3.0):
    """Simulate a stand: pilot stick = multisine + trim - feedback on the *true* output.

    The pilot looks at the helicopter, not at the tracker, so the feedback
    uses the noise-free output (no correlation of input and sensor noise).
    Returns (pwm int array, true output, command input).
    """
    A, B, C, D = signal.tf2ss(num, den)
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), DT, method="zoh")
    ms = pilot_multisine(n, rng, amp=amp, f_hi=f_hi)
    x = np.zeros(Ad.shape[0])
    y = np.zeros(n)
    ydot = np.zeros(n)
    pwm = np.zeros(n, int)
    u = np.zeros(n)
    prev = 0.0
    for k in range(n):
        y[k] = float((Cd @ x)[0]) + x0_out
        ydot[k] = (y[k] - prev) / DT if k else 0.0
        prev = y[k]
        stick = ms[k] + trim - kp * (y[k] - x0_out) - kd * ydot[k]
        pwm[k] = stick_to_pwm(stick, axis)
        u[k] = pwm_to_command(pwm[k], axis)
        x = Ad @ x + Bd[:, 0] * u[k]
    return pwm, y, u


def make_log(axis, pwm, y_true, rng, t0_boot=5.0, tlog_epoch=1.7e9, extra_pwm=None):
    """Pack a stand run as a read tlog: RC_CHANNELS_OVERRIDE (tlog clock) and the tracker output.

    The input at sample k is applied over [t_k, t_k+1); the output at t_k is
    the state before that input acts (what the tracker reads then).
    """
    n = y_true.size
    t_boot = t0_boot + DT * np.arange(n)
    chans = {f"chan{c}_raw": np.full(n, 1500 if c != 3 else 1400) for c in range(1, 9)}
    chans[f"chan{CHANNEL[axis]}_raw"] = pwm
    for ax, p in (extra_pwm or {}).items():
        chans[f"chan{CHANNEL[ax]}_raw"] = p
    log = {
        "RC_CHANNELS_OVERRIDE": {"_time_s": tlog_epoch + t_boot, **chans,
                                 "_srcSystem": np.full(n, 255), "_srcComponent": np.full(n, 190)},
    }
    att = {"_time_s": tlog_epoch + t_boot + 0.001, "time_boot_ms": np.round(t_boot * 1000).astype(np.int64),
           "roll": ATT_NOISE_RAD * rng.standard_normal(n), "pitch": ATT_NOISE_RAD * rng.standard_normal(n),
           "yaw": ATT_NOISE_RAD * rng.standard_normal(n)}
    pos = {"_time_s": tlog_epoch + t_boot + 0.001, "time_boot_ms": att["time_boot_ms"],
           "x": POS_NOISE_M * rng.standard_normal(n), "y": POS_NOISE_M * rng.standard_normal(n),
           "z": -0.3 + POS_NOISE_M * rng.standard_normal(n)}
    if axis == "heave":
        pos["z"] = pos["z"] - y_true
    else:
        att[axis] = att[axis] + y_true
    log["ATTITUDE"] = att
    log["LOCAL_POSITION_NED"] = pos
    return log
