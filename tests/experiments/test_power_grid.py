"""The strengths of the detection-power grid (scripts/detection_power.py): what 0.25x-2x sets in the truth."""

from __future__ import annotations

import math

import pytest

from experiments.discrepancy_cases import POWER_EFFECTS, power_spec
from sitl.governor import governor_equilibrium
from sitl.params import derived, load_params
from sitl.trim import trim_hover


def _vals(name, s):
    return dict(power_spec(name, s, 5000, "designed").truth_values)


@pytest.mark.parametrize("s", [0.25, 0.5, 2.0])
def test_a_plain_strength_multiplies_and_a_slowness_divides(s):
    assert _vals("tail_gyro", s)["effects.tail_gyro.K_g_Nms_per_rad"] == pytest.approx(0.4 * s)
    bw = _vals("servo_dynamics", s)
    assert [bw[f"effects.servo_dynamics.{a}_bandwidth_hz"] for a in ("cyclic", "collective", "tail")] == \
        pytest.approx([5.0 / s, 5.0 / s, 8.0 / s])
    # the compliance: stiffness K6 / s, damping ratio K5 / (2 sqrt(K6)) as at 1x
    c = _vals("collective_compliance", s)
    K5, K6 = c["effects.collective_compliance.K5_per_s"], c["effects.collective_compliance.K6_per_s2"]
    assert K6 == pytest.approx(6000.0 / s)
    assert K5 / (2 * math.sqrt(K6)) == pytest.approx(27.5 / (2 * math.sqrt(6000.0)))
    # an edit's rate limit is overridden once, not scaled twice (the servo_dynamics "off" values are not scaled)
    r = _vals("edit:rate_limit", s)
    assert r["effects.servo_dynamics.cyclic_rate_max_m_s"] == pytest.approx(0.02 / s)
    assert r["effects.servo_dynamics.cyclic_bandwidth_hz"] == 50.0


@pytest.mark.parametrize("s", [0.25, 2.0])
def test_a_weaker_governor_keeps_the_files_hover_rotor_speed(s):
    """2x rotor_speed is half the governor gain, twice the droop under load; the set speed is tied so that the
    hover speed (the torque balance at the hover collective) is the file's, as the candidate ties it."""
    p = load_params()
    v = _vals("rotor_speed", s)
    assert v["effects.rotor_speed.governor_gain_Nm_s_per_rad"] == pytest.approx(0.3 / s)
    d_o = float(trim_hover(p).commands[2])
    Om0 = derived(p)["Omega_rad_s"]
    K_m = p["effects.motor_torque.K_m_Nm_per_deg"]

    def hover(gain, rpm):
        return governor_equilibrium(d_o, Om0, rpm * 2 * math.pi / 60, gain, p["effects.rotor_speed.torque_max_Nm"],
                                    K_m)[0]
    file_speed = hover(0.3, p["effects.rotor_speed.setpoint_rpm"])
    assert hover(v["effects.rotor_speed.governor_gain_Nm_s_per_rad"], v["effects.rotor_speed.setpoint_rpm"]) == \
        pytest.approx(file_speed, rel=1e-9)
    assert v["effects.rotor_speed.setpoint_rpm"] != pytest.approx(p["effects.rotor_speed.setpoint_rpm"], rel=1e-4)


def test_only_the_switches_and_the_control_have_no_strength():
    assert sorted(n for n, pe in POWER_EFFECTS.items() if not pe.scaled) == ["flybar", "none", "tail_side_force"]
