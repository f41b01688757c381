"""Stick mapping: RC PWM -> normalised sticks -> the paper's pilot commands.

Channels (configurable in ``[sticks]``): roll 1, pitch 2, collective 3, yaw 4,
1000-2000 us, 1500 us centre. PWM outside 1000-2000 us is clamped.

- roll: +1 (2000 us) = right stick = positive delta_phi (swashplate, m) = roll right.
- pitch: +1 (2000 us) = stick back = positive delta_theta (m) = nose up.
  (MAVLink MANUAL_CONTROL's x is forward-positive; the bridge negates it.)
- collective: 0 (1000 us) .. 1 (2000 us) -> delta_o from collective_min_deg to
  collective_max_deg (hover, ~4.9 deg, at about 40 % stick).
- yaw: +1 = nose right = positive tail pitch delta_psi (deg); the transmitter's
  revo mix adds revo_mix_deg_per_deg * delta_o so that a centred yaw stick cancels
  the motor torque K_m delta_o (eq. 23) at any collective.
"""

from __future__ import annotations

import numpy as np

from sitl.params import Params, derived

PWM_MIN_US, PWM_MID_US, PWM_MAX_US = 1000.0, 1500.0, 2000.0


AXES = ("roll", "pitch", "collective", "yaw")


def channel_map(params: Params) -> dict:
    """``{axis: RC channel}`` from the parameter file's ``[sticks]``."""
    return {a: int(params[f"sticks.ch_{a}"]) for a in AXES}


def stick_to_pwm(stick, centred: bool):
    """The vehicle's PWM (us) of a normalised stick: the inverse of :func:`normalise_pwm` with the
    default calibration. Scalars stay Python floats (this runs per frame in the pilots)."""
    if isinstance(stick, np.ndarray):
        lo = -1.0 if centred else 0.0
        s = np.clip(stick, lo, 1.0)
    else:
        s = min(max(float(stick), -1.0 if centred else 0.0), 1.0)
    if centred:
        return PWM_MID_US + s * (PWM_MAX_US - PWM_MID_US)
    return PWM_MIN_US + s * (PWM_MAX_US - PWM_MIN_US)


def pwm_to_sticks(pwm_us: dict, params: Params, previous: dict | None = None) -> dict:
    """Normalised sticks from a {channel: us} dict; channels not given keep ``previous``."""
    sticks = dict(previous or {"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0})
    for axis, ch in channel_map(params).items():
        if ch in pwm_us and pwm_us[ch] is not None:
            sticks[axis] = float(normalise_pwm(float(pwm_us[ch]), centred=axis != "collective"))
    return sticks


def sticks_to_pwm(sticks: dict, params: Params) -> dict:
    """Inverse of :func:`pwm_to_sticks` (for pilots and tests)."""
    return {ch: float(stick_to_pwm(sticks.get(axis, 0.0), centred=axis != "collective"))
            for axis, ch in channel_map(params).items()}


def sticks_to_commands(sticks: dict, params: Params) -> np.ndarray:
    """Pilot commands [delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg]."""
    cyc = params["sticks.cyclic_max_m"]
    lo, hi = params["sticks.collective_min_deg"], params["sticks.collective_max_deg"]
    roll = min(max(float(sticks["roll"]), -1.0), 1.0)       # min/max: np.clip on a scalar costs ~20 us
    pitch = min(max(float(sticks["pitch"]), -1.0), 1.0)
    coll = min(max(float(sticks["collective"]), 0.0), 1.0)
    yaw = min(max(float(sticks["yaw"]), -1.0), 1.0)
    delta_o = lo + coll * (hi - lo)
    delta_psi = yaw * params["sticks.yaw_max_deg"] + derived(params)["revo_mix_deg_per_deg"] * delta_o
    return np.array([roll * cyc, pitch * cyc, delta_o, delta_psi])


def commands_to_sticks(commands, params: Params) -> dict:
    """Inverse of :func:`sticks_to_commands` (used by trim to report stick positions)."""
    d_phi, d_theta, d_o, d_psi = (float(c) for c in commands)
    cyc = params["sticks.cyclic_max_m"]
    lo, hi = params["sticks.collective_min_deg"], params["sticks.collective_max_deg"]
    yaw = (d_psi - derived(params)["revo_mix_deg_per_deg"] * d_o) / params["sticks.yaw_max_deg"]
    return {"roll": d_phi / cyc, "pitch": d_theta / cyc, "collective": (d_o - lo) / (hi - lo), "yaw": yaw}


def pwm_to_commands(pwm_us: dict, params: Params) -> np.ndarray:
    """Pilot commands from a full set of PWM values (missing channels: centre / low collective)."""
    return sticks_to_commands(pwm_to_sticks(pwm_us, params), params)


def normalise_pwm(pwm_us, centred: bool, min_us: float = PWM_MIN_US, trim_us: float = PWM_MID_US,
                  max_us: float = PWM_MAX_US, reversed_: bool = False) -> np.ndarray:
    """Normalised stick from PWM with a channel's calibration (vectorised).

    ``centred`` (roll, pitch, yaw): ``trim_us`` is 0, ``max_us`` +1, ``min_us`` -1, each side
    scaled on its own (a transmitter's trim need not sit mid-way). Otherwise (collective):
    ``min_us`` is 0 and ``max_us`` is 1. Values beyond the end points are clamped. A reversed
    channel is mirrored (+1 <-> -1; 0 <-> 1). The defaults are this vehicle's convention
    (1000, 1500, 2000 us), where the result equals :func:`pwm_to_sticks`.
    """
    if not (min_us < max_us) or (centred and not (min_us < trim_us < max_us)):
        raise ValueError(f"channel calibration min {min_us}, trim {trim_us}, max {max_us} us is not ordered")
    us = np.clip(np.asarray(pwm_us, float), min_us, max_us)
    if centred:
        s = np.where(us >= trim_us, (us - trim_us) / (max_us - trim_us), (us - trim_us) / (trim_us - min_us))
        return -s if reversed_ else s
    s = (us - min_us) / (max_us - min_us)
    return 1.0 - s if reversed_ else s


def sticks_arrays_to_commands(roll, pitch, collective, yaw, params: Params) -> dict:
    """Vectorised :func:`sticks_to_commands` for logs: normalised stick arrays -> dict of command arrays.

    Returns delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg, and
    M_dpsi_stick_Nm: the tail moment commanded by the yaw stick alone, i.e. the
    tail moment net of the revo mix that cancels the motor torque (the yaw input of
    the paper's section 4.2).
    """
    cyc = params["sticks.cyclic_max_m"]
    lo, hi = params["sticks.collective_min_deg"], params["sticks.collective_max_deg"]
    d_o = lo + np.clip(np.asarray(collective, float), 0, 1) * (hi - lo)
    yaw_deg = np.clip(np.asarray(yaw, float), -1, 1) * params["sticks.yaw_max_deg"]
    return {
        "delta_phi_m": np.clip(np.asarray(roll, float), -1, 1) * cyc,
        "delta_theta_m": np.clip(np.asarray(pitch, float), -1, 1) * cyc,
        "delta_o_deg": d_o,
        "delta_psi_deg": yaw_deg + derived(params)["revo_mix_deg_per_deg"] * d_o,
        "M_dpsi_stick_Nm": yaw_deg * params["tail.M_dpsi_Nm_per_deg"],
    }


def pwm_arrays_to_commands(pwm_by_channel: dict, params: Params) -> dict:
    """Vectorised mapping for logs: {channel: ndarray us} -> dict of command arrays
    (:func:`sticks_arrays_to_commands`); missing channels are centred / low collective."""
    n = len(next(iter(pwm_by_channel.values())))

    def stick(axis):
        arr = pwm_by_channel.get(params[f"sticks.ch_{axis}"])
        if arr is None:
            return np.zeros(n)
        return normalise_pwm(arr, centred=axis != "collective")

    return sticks_arrays_to_commands(stick("roll"), stick("pitch"), stick("collective"), stick("yaw"), params)


def commands_arrays_to_sticks(delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg, params: Params) -> dict:
    """Vectorised :func:`commands_to_sticks`: command arrays -> the normalised sticks that give them through
    :func:`sticks_arrays_to_commands` (not clipped: a command beyond the sticks' throw stays beyond +-1)."""
    cyc = params["sticks.cyclic_max_m"]
    lo, hi = params["sticks.collective_min_deg"], params["sticks.collective_max_deg"]
    d_o = np.asarray(delta_o_deg, float)
    yaw = ((np.asarray(delta_psi_deg, float) - derived(params)["revo_mix_deg_per_deg"] * d_o)
           / params["sticks.yaw_max_deg"])
    return {"roll": np.asarray(delta_phi_m, float) / cyc, "pitch": np.asarray(delta_theta_m, float) / cyc,
            "collective": (d_o - lo) / (hi - lo), "yaw": yaw}
