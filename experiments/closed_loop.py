"""Closed-loop flights with a known truth: the vehicle's onboard stabiliser flies the helicopter in one
of its modes while the sticks command it, so the sticks are not what moved the swashplate.

These are the test data of identification from a closed loop's actuator commands
(:mod:`flightlog.actuators`): the tlog holds the sticks (RC_CHANNELS_OVERRIDE) and the commands the
stabiliser sent to the swashplate (DEBUG_FLOAT_ARRAY "ROTOR"); the truth is the parameter file.
"""

from __future__ import annotations

import numpy as np

from mavlink_bridge.headless import simulate
from scenarios.maneuvers import design_multisine, multisine
from sitl.sticks import PWM_MAX_US, PWM_MID_US

#: Stick channel of each axis (the vehicle's AETR convention) and the flight's phases (s).
CHANNEL = {"roll": 1, "pitch": 2, "yaw": 4}
CLIMB_S, SETTLE_S = 3.0, 3.0
CLIMB_US = 1750.0


def stabilised_flight(tlog, axis: str = "roll", mode: str = "ALT_HOLD", duration_s: float = 60.0,
                      amplitude: float = 0.5, band_hz=(0.1, 1.5), seed: int = 0, params=None,
                      stand: str = "free") -> dict:
    """Fly ``mode`` (default ALT_HOLD: the stabiliser holds attitude and height): climb for
    :data:`CLIMB_S` at :data:`CLIMB_US` collective, settle, then a random-phase multisine of
    ``amplitude`` (normalised stick) on ``axis``'s stick for ``duration_s``; write the tlog.
    Returns :func:`mavlink_bridge.headless.simulate`'s summary."""
    if axis not in CHANNEL:
        raise ValueError(f"axis must be one of {', '.join(CHANNEL)}, got {axis!r}")
    rng = np.random.default_rng(seed)
    design = design_multisine(duration_s, rng, band_hz[0], band_hz[1])
    start = CLIMB_S + SETTLE_S
    ch = CHANNEL[axis]

    def sticks(tel):
        t = tel.time_s
        pwm = {1: PWM_MID_US, 2: PWM_MID_US, 3: CLIMB_US if t < CLIMB_S else PWM_MID_US, 4: PWM_MID_US}
        if t >= start:   # sitl.sticks' mapping, unclamped (the vehicle counts and clamps PWM out of range)
            stick = float(multisine(t - start, amplitude, design, taper_s=2.0))
            pwm[ch] = PWM_MID_US + (PWM_MAX_US - PWM_MID_US) * stick
        return pwm

    return simulate(params, tlog=tlog, seed=seed, duration_s=start + duration_s, input_provider=sticks, mode=mode,
                    stand=stand)
