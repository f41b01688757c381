"""The swashplate mapping, both ways, against ArduPilot's own mixer arithmetic written out here from
AP_MotorsHeli_Single::move_actuators, AP_MotorsHeli_Swash::calculate/rc_write and
SRV_Channels::set_output_pwm_trimmed (an independent forward implementation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.swashplate import (
    Linkage,
    LinkageError,
    OutputMap,
    linkage_from_ardupilot,
    mixer_arrays_to_commands,
    servo_arrays_to_commands,
)

LOGP = {"H_SW_TYPE": 3, "H_SW_H3_PHANG": 0, "H_SW_COL_DIR": 0, "H_CYC_MAX": 2500, "H_COL_MIN": 1460,
        "H_COL_MAX": 1787, "H_COL_ANG_MIN": -2, "H_COL_ANG_MAX": 12, "H_COL_ZERO_THRST": 0, "H_COL2YAW": 1.8,
        "H_TAIL_TYPE": 0, "SERVO1_FUNCTION": 33, "SERVO2_FUNCTION": 34, "SERVO3_FUNCTION": 35, "SERVO4_FUNCTION": 36,
        "SERVO8_FUNCTION": 31, "SERVO1_TRIM": 1500, "SERVO2_TRIM": 1500, "SERVO3_TRIM": 1500, "SERVO4_TRIM": 1500}


def ardupilot_servos(r, p, c, y, logp):
    """ArduPilot's servo PWM for mixer commands (roll, pitch -1..1, collective 0..1, yaw -1..1)."""
    lim = logp["H_CYC_MAX"] / 4500.0
    n = math.hypot(r, p)
    if n > lim:
        r, p = r * lim / n, p * lim / n
    s_c = c * (logp["H_COL_MAX"] - logp["H_COL_MIN"]) * 1e-3 + (logp["H_COL_MIN"] - 1000) * 1e-3
    zero = (logp["H_COL_ZERO_THRST"] - logp["H_COL_ANG_MIN"]) / (logp["H_COL_ANG_MAX"] - logp["H_COL_ANG_MIN"])
    tail = min(max(y + logp["H_COL2YAW"] * abs(c - zero) ** 1.5, -1.0), 1.0)
    out = {}
    for ch, az in zip((1, 2, 3), (-60.0, 60.0, 180.0), strict=True):
        a = math.radians(az - logp["H_SW_H3_PHANG"])
        s = 0.45 * math.cos(a + math.pi / 2) * r + 0.45 * math.cos(a) * p + s_c
        v = 1500 + 500 * (2 * s - 1)
        out[ch] = (1500 - v + logp[f"SERVO{ch}_TRIM"]) if logp.get(f"SERVO{ch}_REVERSED") else (
            v - 1500 + logp[f"SERVO{ch}_TRIM"])
    out[4] = 1500 + 500 * tail - 1500 + logp["SERVO4_TRIM"]
    return out


@pytest.mark.parametrize("reversed_", [False, True])
def test_mixer_commands_and_servo_outputs_give_the_same_swashplate(reversed_):
    logp = dict(LOGP, SERVO2_REVERSED=int(reversed_), SERVO2_TRIM=1520 if reversed_ else 1500)
    k = linkage_from_ardupilot(logp)
    assert k.servo_reversed == (False, reversed_, False)
    rng = np.random.default_rng(1)
    r, p = rng.uniform(-0.5, 0.5, 40), rng.uniform(-0.5, 0.5, 40)
    c, y = rng.uniform(0.1, 0.9, 40), rng.uniform(-0.4, 0.4, 40)
    pwm = {ch: np.array([ardupilot_servos(*x, logp)[ch] for x in zip(r, p, c, y, strict=True)]) for ch in (1, 2, 3, 4)}
    from_servos = servo_arrays_to_commands(pwm, k)
    from_mixer = mixer_arrays_to_commands(r, p, c, y, logp, k)
    for name in from_servos:
        assert np.allclose(from_servos[name], from_mixer[name], rtol=0, atol=1e-9), name
    # and the JSON physics' per-frame map reads the same servos the same way
    om = OutputMap(k)
    for i in range(5):
        frame = [pwm[1][i], pwm[2][i], pwm[3][i], pwm[4][i], 1500, 1500, 1500, 1700]
        cmd, running = om(frame)
        assert running
        assert np.allclose(cmd, [from_servos[n][i] for n in ("delta_phi_m", "delta_theta_m", "delta_o_deg",
                                                              "delta_psi_deg")], atol=1e-9)


def test_hand_values_of_the_default_linkage():
    k = linkage_from_ardupilot(LOGP)
    # full roll at H_CYC_MAX 2500: r = 2500/4500, a servo at 90 deg to the axis travels 450 r us = 250 us = 6 mm
    out = mixer_arrays_to_commands([1.0], [0.0], [0.5], [0.0], LOGP, k)
    assert out["delta_phi_m"][0] == pytest.approx(0.006)
    # collective 0.5: swash at 1460 + 0.5 * 327 us = 1623.5 us -> -2 + 163.5 * 14/327 deg = 5.0 deg
    assert out["delta_o_deg"][0] == pytest.approx(5.0)
    # tail: zero thrust at (0 + 2) / 14 of the collective; 1.8 (0.5 - 1/7)^1.5 = 0.384 -> 1500 + 192.1 us -> 19.2 deg
    assert out["delta_psi_deg"][0] == pytest.approx(0.1 * 500 * 1.8 * (0.5 - 1 / 7) ** 1.5)


def test_ardupilots_tail_and_phase_rules():
    """get_yaw_offset: no feed-forward with an external gyro (H_TAIL_TYPE 1), H_COL2YAW limited to +-5; the
    H3-120 mix ignores H_SW_H3_PHANG (the generic H3 applies it)."""
    ext = dict(LOGP, H_TAIL_TYPE=1)
    k = linkage_from_ardupilot(ext)
    assert mixer_arrays_to_commands([0.0], [0.0], [0.5], [0.0], ext, k)["delta_psi_deg"][0] == pytest.approx(0.0)
    ddvp = dict(LOGP, H_TAIL_TYPE=2, H_COL2YAW=9.0)       # direct-drive variable pitch, COL2YAW beyond the range
    offset = 5.0 * (0.5 - 1 / 7) ** 1.5                    # limited to 5: servo 1500 + 500 * 1.0 (clipped) ...
    assert mixer_arrays_to_commands([0.0], [0.0], [0.5], [0.0], ddvp, k)["delta_psi_deg"][0] == pytest.approx(
        0.1 * 500 * min(offset, 1.0))
    assert linkage_from_ardupilot(dict(LOGP, H_SW_H3_PHANG=20)).phase_deg == 0.0
    generic = dict(LOGP, H_SW_TYPE=0, H_SW_H3_SV1_POS=-60, H_SW_H3_SV2_POS=60, H_SW_H3_SV3_POS=180, H_SW_H3_PHANG=20)
    assert linkage_from_ardupilot(generic).phase_deg == 20.0


def test_swashplates_the_mapping_cannot_invert_are_named():
    with pytest.raises(LinkageError, match="H_SW_TYPE 4 .H4-90"):
        linkage_from_ardupilot(dict(LOGP, H_SW_TYPE=4))
    with pytest.raises(LinkageError, match="Motor3"):
        linkage_from_ardupilot({k: v for k, v in LOGP.items() if k != "SERVO3_FUNCTION"})
    with pytest.raises(LinkageError, match="H_SW_H3_SV1_POS"):
        linkage_from_ardupilot(dict(LOGP, H_SW_TYPE=0))
    with pytest.raises(LinkageError, match="channel 3"):
        servo_arrays_to_commands({1: [1500.0], 2: [1500.0], 4: [1500.0]}, Linkage())
