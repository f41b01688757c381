"""sysid.structure: the paper's simplification and the constrained output-error fit."""

import numpy as np
import pytest
from scipy import signal

from sysid.arx import IdentificationError
from sysid.d2c import c2d_tf
from sysid.structure import StructuredOE, _zoh, delta_method, expm_small, nested_mode_test, simplify_tf

DT = 0.02


def test_simplify_reproduces_the_papers_roll_pitch_yaw_numbers():
    # section 4.1: (0.559 s^2 + 45.8 s + 1540)/(s^2 + 10.2 s + 4.85) ~ 1540/(s (s + 9.65))
    r = simplify_tf([0.559, 45.8, 1540], [1, 10.2, 4.85], "integrator_pole")
    assert r["K"] == 1540
    p = np.roots([1, 10.2, 4.85])
    assert r["a"] == pytest.approx(-p.real.min(), rel=1e-12)
    assert r["a"] == pytest.approx(9.65, abs=0.06)  # the paper prints 9.65 from rounded coefficients
    assert r["pole_moved_to_origin"] == pytest.approx(-0.503, abs=0.005)
    r = simplify_tf([0.234, 18.2, 610], [1, 4.04, 0.946], "integrator_pole")
    assert (r["K"], round(r["a"], 2)) == (610, 3.79)  # paper: 3.80
    # section 4.2: (0.289 s + 30.1)/(s^2 + 12.3 s + 0.301) ~ 30.1/(s (s + 12.3))
    r = simplify_tf([0.289, 30.1], [1, 12.3, 0.301], "integrator_pole")
    assert r["K"] == 30.1 and r["a"] == pytest.approx(12.3, abs=0.03)


def test_simplify_reproduces_the_papers_heave_factors():
    # section 4.3: den s^4 + 29.6 s^3 + 5030 s^2 + 4740 s + 5070 ~ (s^2+0.942s+1.01)(s^2+28.7s+5004)
    r = simplify_tf([-0.887, 129, -10131, 326000], [1, 29.6, 5030, 4740, 5070], "two_second_order")
    assert r["K"] == 326000
    np.testing.assert_allclose([r["K1"], r["K2"], r["K5"], r["K6"]], [0.942, 1.01, 28.7, 5004], rtol=0.02)
    np.testing.assert_allclose(np.polymul([1, r["K1"], r["K2"]], [1, r["K5"], r["K6"]]),
                               [1, 29.6, 5030, 4740, 5070], rtol=1e-9)


def test_simplify_rejects_complex_poles_for_integrator_structure():
    with pytest.raises(IdentificationError, match="complex"):
        simplify_tf([1.0], [1, 2, 50], "integrator_pole")


def test_expm_small_matches_scipy():
    from scipy.linalg import expm

    rng = np.random.default_rng(0)
    for _ in range(20):
        M = rng.standard_normal((5, 5)) * rng.uniform(0.01, 5)
        np.testing.assert_allclose(expm_small(M), expm(M), rtol=1e-11, atol=1e-12 * np.abs(expm(M)).max())


def _data(num, den, n, rng, noise, u_offset=0.0, zi=None, delay=0):
    t = np.arange(n) * DT
    u = np.zeros(n)
    for f in np.arange(0.1, 3.0, 0.1):
        u += np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    u *= 1e-3 / np.abs(u).max()
    numd, dend = c2d_tf(num, den, DT)
    ud = np.concatenate([np.full(delay, u[0]), u[: n - delay]]) if delay else u
    y = (signal.lfilter(numd, dend, ud + u_offset, zi=zi)[0] if zi is not None
         else signal.lfilter(numd, dend, ud + u_offset))
    return u, y + noise * rng.standard_normal(n)


def test_oe_noise_free_is_exact_with_offset_initial_state_and_delay():
    rng = np.random.default_rng(1)
    u, y = _data([1241.5], [1, 6.84, 0], 1500, rng, 0.0, u_offset=2e-5, zi=[0.2, -0.1], delay=2)
    oe = StructuredOE("integrator_pole", nk="auto").fit(u, y)
    assert oe.nk_ == 2
    assert oe.params_["K"] == pytest.approx(1241.5, rel=1e-7)
    assert oe.params_["a"] == pytest.approx(6.84, rel=1e-7)
    assert oe.residual_std_ < 1e-9


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_oe_with_tracker_noise_is_unbiased_and_its_std_is_honest(seed):
    """Yaw model, 0.5 N m peak tail moment, 2 deg RMS tracker noise: within 3.5 sigma, sigma < 5 %."""
    rng = np.random.default_rng(seed)
    u, y = _data([30.96], [1, 12.38, 0], 2000, rng, 0.0)
    u, y = 500 * u, 500 * y + np.radians(2.0) * rng.standard_normal(u.size)
    oe = StructuredOE("integrator_pole", nk=0).fit(u, y)
    for name, truth in (("K", 30.96), ("a", 12.38)):
        assert abs(oe.params_[name] - truth) < 3.5 * oe.std_[name]
        assert oe.std_[name] / truth < 0.05
    assert oe.residual_std_ == pytest.approx(np.radians(2.0), rel=0.05)


def test_oe_heave_structure_recovers_the_slow_pair():
    rng = np.random.default_rng(7)
    num, den = [18871.0], np.polymul([1, 0.885, 1.12], [1, 27.7, 5760])
    u, y = _data(num, den, 2000, rng, 0.0)
    u, y = 60 * u, 60 * y + 0.46 + 0.0127 * rng.standard_normal(u.size)  # ~0.06 deg collective, 0.5 in noise
    oe = StructuredOE("two_second_order", nk=0).fit(u, y)
    for name, truth in (("K1", 0.885), ("K2", 1.12)):
        assert abs(oe.params_[name] - truth) < 3.5 * oe.std_[name]
        assert oe.std_[name] / truth < 0.05
    # the static gain K3K4 / (K2 K6) is identified even where K5 and K6 are not
    static = oe.params_["K"] / (oe.params_["K2"] * oe.params_["K6"])
    assert static == pytest.approx(18871.0 / (1.12 * 5760), rel=0.05)


def test_simulate_refits_only_the_initial_state():
    rng = np.random.default_rng(8)
    u, y = _data([769.6], [1, 4.24, 0], 1500, rng, 0.0, u_offset=1e-5)
    oe = StructuredOE("integrator_pole", nk=0).fit(u, y)
    np.testing.assert_allclose(oe.simulate(u, y_measured=y), y, atol=1e-9)


def test_delta_method_linear_map_is_exact():
    cov = np.array([[4.0, 1.0], [1.0, 9.0]])
    mean, c = delta_method(lambda x: np.array([2 * x[0] + x[1]]), np.array([1.0, 2.0]), cov)
    assert mean[0] == 4.0
    assert c[0, 0] == pytest.approx(4 * 4 + 4 * 1 + 9, rel=1e-8)


def test_bad_inputs():
    with pytest.raises(IdentificationError, match="constant"):
        StructuredOE().fit(np.ones(200), np.zeros(200))
    with pytest.raises(IdentificationError, match="too short"):
        StructuredOE().fit(np.arange(10.0), np.zeros(10))


def test_describe_names_terms_physically_and_shares_sum_to_one():
    rng = np.random.default_rng(9)
    u, y = _data([1241.5], [1, 6.84, 0], 1500, rng, np.radians(2.0))
    oe = StructuredOE("integrator_pole", nk=0).fit(u, y)
    text = oe.describe(u, y)
    assert "control gain K" in text and "rate-damping pole a" in text
    shares = oe.term_shares(u, y)
    assert sum(shares.values()) == pytest.approx(1.0)
    assert shares["dynamics (gain)"] > 0.9  # the input explains the output, not the initial state


def test_reduced_second_order_structure_is_exact_noise_free():
    rng = np.random.default_rng(10)
    u, y = _data([50.0], [1, 0.885, 1.12], 1500, rng, 0.0)
    oe = StructuredOE("second_order", nk=0).fit(u, y + 0.46)
    assert oe.params_["K1"] == pytest.approx(0.885, rel=1e-6)
    assert oe.params_["K2"] == pytest.approx(1.12, rel=1e-6)
    assert "inflow damping K1" in oe.describe()


def _heave_height_and_accel(n, rng, delay_a=0):
    """Height and vertical acceleration of K3K4/((s^2+K1 s+K2)(s^2+K5 s+K6)) under a 0.1-15 Hz multisine,
    each discretised independently by scipy's exact zero-order hold (the acceleration as s^2 x height)."""
    t = np.arange(n) * DT
    u = np.zeros(n)
    for f in np.arange(0.1, 15.0, 0.1):
        u += np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    u *= 0.5 / np.abs(u).max()  # deg of collective
    den = np.polymul([1, 0.885, 1.12], [1, 27.7, 5760])
    out = []
    for num, d in (([18871.0], 0), ([18871.0, 0.0, 0.0], delay_a)):
        numd, dend, _ = signal.cont2discrete((num, den), DT, method="zoh")
        ud = np.concatenate([np.full(d, u[0]), u[: n - d]]) if d else u
        out.append(signal.lfilter(np.ravel(numd), dend, ud))
    return u, out[0], out[1]


def test_joint_heave_fit_is_exact_noise_free_with_offsets_and_separate_delays():
    from sysid.structure import HeaveJointOE

    u, h, a = _heave_height_and_accel(2000, np.random.default_rng(11), delay_a=1)
    oe = HeaveJointOE(nk_h=0, nk_a=1, sigma_h_m=0.0127, sigma_a_m_s2=0.05).fit(u, h + 0.46, a - 9.81)
    for name, truth in (("K", 18871.0), ("K1", 0.885), ("K2", 1.12), ("K5", 27.7), ("K6", 5760.0)):
        assert oe.params_[name] == pytest.approx(truth, rel=1e-6), name
    assert oe.residual_std_h_ < 1e-8 and oe.residual_std_a_ < 1e-6
    # the per-channel models reproduce their own signals (offsets included)
    np.testing.assert_allclose(oe.height_model().simulate(u, y_measured=h + 0.46), h + 0.46, atol=1e-8)
    np.testing.assert_allclose(oe.accel_model().simulate(u, y_measured=a - 9.81), a - 9.81, atol=1e-6)


@pytest.mark.parametrize("seed", [12, 13])
def test_accelerometer_makes_the_compliance_pair_identifiable(seed):
    """40 s with the paper's 0.5 in tracker and a 0.05 m/s^2 accelerometer: the height alone does not
    resolve K5, K6 (the likelihood-ratio test says so); with the acceleration they come within 3.5 of
    their (small) std."""
    from sysid.structure import HeaveJointOE

    rng = np.random.default_rng(seed)
    u, h, a = _heave_height_and_accel(2000, rng)
    h = h + 0.0127 * rng.standard_normal(u.size)
    a = a + 0.05 * rng.standard_normal(u.size)
    alone = StructuredOE("two_second_order", nk=0).fit(u, h)
    assert not nested_mode_test(u, h, 0, full=alone)["resolved"]
    oe = HeaveJointOE(nk_h=0, nk_a=0, sigma_h_m=0.0127, sigma_a_m_s2=0.05).fit(u, h, a)
    for name, truth in (("K", 18871.0), ("K1", 0.885), ("K2", 1.12), ("K5", 27.7), ("K6", 5760.0)):
        assert abs(oe.params_[name] - truth) < 3.5 * oe.std_[name], name
    for name, truth in (("K", 18871.0), ("K5", 27.7), ("K6", 5760.0)):
        assert oe.std_[name] / truth < 0.02, name
    assert oe.chi2_per_dof_ == pytest.approx(1.0, abs=0.1)


def test_joint_heave_fit_rejects_bad_noise_levels_and_shapes():
    from sysid.structure import HeaveJointOE

    with pytest.raises(IdentificationError, match="sigma_a_m_s2"):
        HeaveJointOE(sigma_a_m_s2=0.0)
    with pytest.raises(IdentificationError, match="equal length"):
        HeaveJointOE().fit(np.arange(100.0), np.zeros(100), np.zeros(99))


def test_compliance_test_separates_resolved_from_unresolved_modes():
    """Monte Carlo oracle for the likelihood-ratio test. 0.5 in noise on the height: the fits of the
    compliance pair scatter over orders of magnitude (measured: K6 from 1.2e3 to 1.2e7 over 20 seeds,
    while the local Gauss-Newton std claimed 1-5 %): the test must say "not resolved". With 10x less
    noise the mode is in the data (statistic ~100): "resolved". Without any compliance in the truth it
    is not resolved either."""
    for seed in range(4):
        rng = np.random.default_rng(300 + seed)
        u, h, _ = _heave_height_and_accel(2000, rng)
        noisy = nested_mode_test(u, h + 0.0127 * rng.standard_normal(u.size), 0)
        quiet = nested_mode_test(u, h + 0.00127 * rng.standard_normal(u.size), 0)
        assert not noisy["resolved"] and quiet["resolved"], (noisy["statistic"], quiet["statistic"])
        numd, dend, _ = signal.cont2discrete(([3.27], [1, 0.885, 1.12]), DT, method="zoh")
        y = signal.lfilter(np.ravel(numd), dend, u) + 0.00127 * rng.standard_normal(u.size)
        assert not nested_mode_test(u, y, 0)["resolved"]


def test_zoh_is_exact_where_ss2tf_cancels():
    """The heave structure's numerator is ~1e-8 of its denominator; against a 60-digit reference
    (mpmath, computed offline for these coefficients) the ZOH is exact to 1e-12 relative, where the
    characteristic-polynomial difference of ss2tf keeps 8 digits."""
    num, den = [1.0], np.polymul([1, 0.885, 1.12], [1, 27.7, 5760])
    ref_num = [0.0, 5.549052996781734e-09, 4.8247484948217925e-08, 4.250518811308417e-08, 3.910398945299843e-09]
    ref_den = [1.0, -2.1007406427735558, 1.7924245309183706, -1.2556022618591256, 0.5645648621751325]
    numd, dend = _zoh(num, den, DT)
    np.testing.assert_allclose(numd, ref_num, rtol=1e-11, atol=1e-12 * max(ref_num))
    np.testing.assert_allclose(dend, ref_den, rtol=1e-12)
    # and it agrees with scipy's zero-order hold wherever that is well conditioned (roll, yaw)
    for n_, d_ in (([1241.5], [1, 6.84, 0]), ([30.96], [1, 12.38, 0])):
        sn, sd, _ = signal.cont2discrete((n_, d_), DT, method="zoh")
        nd, dd = _zoh(n_, d_, DT)
        np.testing.assert_allclose(nd, np.ravel(sn), rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(dd, sd, rtol=1e-12)
