"""sysid.structure: the paper's simplification and the constrained output-error fit."""

import numpy as np
import pytest
from scipy import signal

from sysid.arx import IdentificationError
from sysid.d2c import c2d_tf
from sysid.structure import StructuredOE, delta_method, expm_small, simplify_tf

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
    y = signal.lfilter(numd, dend, ud + u_offset, zi=zi)[0] if zi is not None else signal.lfilter(numd, dend, ud + u_offset)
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
