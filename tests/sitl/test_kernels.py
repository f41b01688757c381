"""Each physics kernel against a hand calculation or a closed form of the paper: the rotor (eqs. 6-10,
20-22), the tail (23-25), ground effect, and fuselage drag. (The flybar's kernels are checked against
the blade model and eq. 17 in their own tests.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl import fuselage, ground, rotor, tail
from sitl.params import derived, load_params

P = load_params()
D = derived(P)


def test_hub_velocity_is_omega_cross_q_plus_v_eq6():
    omega, v = np.array([0.3, -0.2, 0.5]), np.array([1.0, 2.0, -0.5])
    l_r, h_r = 0.02, 0.25
    q = np.array([l_r, 0.0, -h_r])
    np.testing.assert_allclose(rotor.hub_velocity_B(omega, v, l_r, h_r), np.cross(omega, q) + v, atol=1e-15)


@pytest.mark.parametrize("theta_deg,v_climb,v_side", [(5.0, 0.0, 0.0), (8.0, 1.5, 0.0), (4.0, -0.8, 3.0)])
def test_thrust_satisfies_eq20_and_momentum_theory_at_once(theta_deg, v_climb, v_side):
    """T of eq. (20) with the inflow of eq. (8) equals the momentum-theory thrust 2 rho A v_i sqrt((V_c + v_i)^2
    + V_h^2) at the returned v_i: both relations hold to the solver's tolerance."""
    k_T, B, R, Om = D["k_T_N"], P["rotor.tip_loss_B"], P["rotor.radius_R_m"], D["Omega_rad_s"]
    rho, A, kappa = P["body.rho_kg_m3"], D["disc_area_m2"], P["inflow.descent_correction_kappa"]
    T, v_i, lam = rotor.thrust_and_inflow(math.radians(theta_deg), v_side, 0.0, -v_climb, k_T, B, R, Om, rho, A,
                                          kappa, 0.0)
    assert T == pytest.approx(k_T * (B**3 / 3 * math.radians(theta_deg) - B**2 / 2 * lam), rel=1e-12)
    assert lam == pytest.approx((kappa * v_climb + v_i) / (R * Om), rel=1e-12)
    S = math.sqrt((v_climb + v_i) ** 2 + v_side**2 + 1e-4)
    assert T == pytest.approx(2 * rho * A * v_i * S, rel=1e-9)
    if theta_deg == 5.0:  # hover: the induced velocity of the parameter file's derived hover state
        assert T > 0 and v_i == pytest.approx(math.sqrt(T / (2 * rho * A)), rel=1e-3)


def test_swashplate_eqs_9_10_by_hand():
    L8, L9 = P["hub.L8_m"], P["hub.L9_m"]
    dphi, dth = 0.002, -0.001
    for xi in (0.0, math.pi / 2, 1.0):
        cyc, fly = rotor.swashplate(dphi, dth, xi, L8, L9)
        assert cyc == pytest.approx(-L8 / L9 * (dth * math.sin(xi) + dphi * math.cos(xi)), abs=1e-15)
        assert fly == pytest.approx(-L8 / L9 * (dth * math.cos(xi) - dphi * math.sin(xi)), abs=1e-15)
    # at xi = pi/2 the cyclic sees pitch only
    assert rotor.swashplate(dphi, 0.0, math.pi / 2, L8, L9)[0] == pytest.approx(0.0, abs=1e-18)


def test_blade_moment_averages_to_the_closed_form_eq21():
    """The average over a revolution of the blade model's moment (eq. 21 integrand) is the closed form the
    averaged model uses (with P3 of the parameter file), for the flybar's beta = beta_c cos xi + beta_s sin xi
    (eq. 27)."""
    L1, L2, L3, L4, L8, L9 = (P[f"hub.L{i}_m"] for i in (1, 2, 3, 4, 8, 9))
    a3, a4 = P["hub.alpha3"], P["hub.alpha4"]
    n, rho, a, c, R, B = (P["rotor.n_blades"], P["body.rho_kg_m3"], P["rotor.lift_slope_a_per_rad"],
                          P["rotor.chord_c_m"], P["rotor.radius_R_m"], P["rotor.tip_loss_B"])
    Om = D["Omega_rad_s"]
    dphi, dth, bc, bs, p, q = 0.0015, -0.001, 0.01, -0.004, 0.3, -0.2
    xi = np.linspace(0, 2 * np.pi, 4001)[:-1]
    m = np.array([rotor.cyclic_moments_blade(dphi, dth, bc * math.cos(x) + bs * math.sin(x), x, p, q, n, rho, a, c, R,
                                             B, Om, a3, a4, L1, L2, L3, L4, L8, L9) for x in xi])
    M_phi, M_theta = rotor.cyclic_moments_averaged(dphi, dth, bc, bs, p, q, D["P3_N"], a3, a4, L1, L2, L3, L4, L8,
                                                   L9, Om)
    assert abs(M_phi) > 0.01 and abs(M_theta) > 0.01  # a case where every term counts
    assert m[:, 0].mean() == pytest.approx(M_phi, rel=1e-9)
    assert m[:, 1].mean() == pytest.approx(M_theta, rel=1e-9)


def test_tail_eqs_23_to_25_by_hand():
    assert tail.tail_thrust(4.0, 0.25) == pytest.approx(1.0)
    assert tail.yaw_moment(1.0, 0.4, 2.0, 0.05) == pytest.approx(0.4 - 0.1)   # T_T L_T - K_g r
    assert tail.motor_torque(5.0, 0.02) == pytest.approx(-0.1)                # -K_m delta_o


def test_ground_effect_cheeseman_bennett():
    R = 0.7
    for h, k in ((1.4, 1.0), (0.9, 0.5)):
        assert ground.ground_effect_factor(h, R, k) == pytest.approx(1 / (1 - k * (R / (4 * h)) ** 2), rel=1e-12)
    assert ground.ground_effect_factor(100.0, R, 1.0) == pytest.approx(1.0, abs=1e-5)   # out of ground effect
    assert ground.ground_effect_factor(0.0, R, 1.0) == pytest.approx(4 / 3)             # the documented cap
    assert ground.ground_effect_factor(0.3, R, 0.0) == 1.0                              # switched off


def test_fuselage_drag_is_quadratic_and_opposes_motion_along_each_axis():
    v = np.array([3.0, -2.0, 0.5])
    d = np.array(fuselage.drag_B(v, 1.2, 0.02, 0.05, 0.1))
    np.testing.assert_allclose(d, 0.5 * 1.2 * np.array([0.02, 0.05, 0.1]) * np.abs(v) * v, rtol=1e-14)
    d2 = np.array(fuselage.drag_B(2 * v, 1.2, 0.02, 0.05, 0.1))
    np.testing.assert_allclose(d2, 4 * d, rtol=1e-14)   # twice the speed, four times the drag
