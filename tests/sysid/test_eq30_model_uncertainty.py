"""Eq. (30)'s consistency test with the coefficients' own uncertainty (sysid.physical)."""

from __future__ import annotations

import math

import pytest

from sysid.physical import EQ30_MODEL_REL, inertia_from_integrator_pole

M_DELTA, M_RATE = 170.2, 0.9374          # roll's eq. (30) coefficients for I_xx = 0.137 (K 1242, a 6.842)


def test_chi2_by_hand_with_the_model_term():
    # K and a independent, each with std 1 % of its value, a 3 % high: r = [K - M x, a - M x] at the
    # generalised-least-squares x; with variances s_K^2 and s_a^2 (statistical + model) the 1-dof chi2
    # is (dK/K - da/a)^2 / (var_K/K^2 + var_a/a^2) for relative errors
    K, a = 1242.0, 6.842 * 1.03
    cov = [[(0.01 * K) ** 2, 0.0], [0.0, (0.01 * a) ** 2]]
    got = inertia_from_integrator_pole(K, a, cov, M_DELTA, M_RATE)["chi2"]
    rel_var = 2 * (0.01 ** 2 + EQ30_MODEL_REL ** 2)
    ratio = (K / a) / (M_DELTA / M_RATE)
    assert got == pytest.approx(math.log(ratio) ** 2 / rel_var, rel=0.03)


def test_a_clean_log_of_the_files_own_physics_passes_and_a_rate_loop_fails():
    cov = [[4.6 ** 2, 0.99 * 4.6 * 0.031], [0.99 * 4.6 * 0.031, 0.031 ** 2]]   # strongly correlated, as OE fits are
    # the file's own physics flown by ArduPilot: K/a 0.7 % off eq. (30)'s ratio
    clean = inertia_from_integrator_pole(1267.0, 7.021, cov, M_DELTA, M_RATE)
    assert clean["chi2"] < 15.1
    assert inertia_from_integrator_pole(1267.0, 7.021, cov, M_DELTA, M_RATE, model_rel=0.0)["chi2"] > 15.1
    # a rate loop behind the sticks: the pole at the loop's bandwidth, 9.7 rad/s, not the rotor's 6.84
    loop = inertia_from_integrator_pole(1242.0, 9.7, cov, M_DELTA, M_RATE)
    assert loop["chi2"] > 15.1
