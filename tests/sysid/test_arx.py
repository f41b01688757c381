"""sysid.arx: least squares recovers known difference equations; initial state and simulation."""

import numpy as np
import pytest
from scipy import signal

from sysid.arx import ARX, IdentificationError, fit_percent, rms, simulate_discrete
from sysid.d2c import c2d_tf

DT = 0.02


def _u(n, seed=0):
    return np.random.default_rng(seed).standard_normal(n)


def test_noise_free_recovers_zoh_coefficients_exactly():
    numd, dend = c2d_tf([1540.0], [1, 9.65, 0], DT)  # ZOH: strictly proper, nb=2, nk=1
    u = _u(800)
    y = signal.lfilter(numd, dend, u)
    m = ARX(na=2, nb=2, nk=1, fit_offset=False).fit(u, y)
    np.testing.assert_allclose(m.den_, dend, atol=1e-10)
    np.testing.assert_allclose(m.num_, numd, rtol=1e-8, atol=1e-12)


def test_offset_and_delay():
    u = _u(1000, 1)
    y = np.zeros_like(u)
    for k in range(3, u.size):  # y[k] = 1.2 y[k-1] - 0.35 y[k-2] + 0.4 u[k-3] + 0.1 u[k-4] + 0.05
        y[k] = 1.2 * y[k - 1] - 0.35 * y[k - 2] + 0.4 * u[k - 3] + (0.1 * u[k - 4] if k >= 4 else 0) + 0.05
    m = ARX(na=2, nb=2, nk=3).fit(u[4:], y[4:])
    np.testing.assert_allclose(m.a_, [-1.2, 0.35], atol=1e-10)
    np.testing.assert_allclose(m.b_, [0.4, 0.1], atol=1e-10)
    assert m.offset_ == pytest.approx(0.05, abs=1e-10)


def test_equation_error_noise_is_unbiased_and_covariance_covers():
    rng = np.random.default_rng(5)
    n = 4000
    u = rng.standard_normal(n)
    e = 0.05 * rng.standard_normal(n)
    y = signal.lfilter([0, 0.5, 0.2], [1, -1.5, 0.7], u) + signal.lfilter([1], [1, -1.5, 0.7], e)
    m = ARX(na=2, nb=2, nk=1, fit_offset=False).fit(u, y)
    theta = np.concatenate([m.a_, m.b_])
    truth = np.array([-1.5, 0.7, 0.5, 0.2])
    sd = np.sqrt(np.diag(m.covariance_))
    assert np.all(np.abs(theta - truth) < 4 * sd)
    assert m.residual_std_ == pytest.approx(0.05, rel=0.05)


def test_initial_condition_from_first_50_points():
    numd, dend = c2d_tf([1540.0], [1, 9.65, 0], DT)
    u = 1e-3 * _u(500, 2)
    # a record that starts mid-motion: x0 != 0
    zi = np.array([0.3, -0.25])
    y = signal.lfilter(numd, dend, u, zi=zi)[0]
    m = ARX(na=2, nb=2, nk=1, fit_offset=False).fit(u, y)
    ys = m.simulate(u, y_measured=y, n_init=50)
    assert rms(ys, y) < 1e-8
    assert fit_percent(y, ys) > 99.999
    # with no initial state the simulation is off
    assert rms(m.simulate(u), y) > 0.1


def test_simulate_discrete_with_noise_uses_least_squares_state():
    numd, dend = c2d_tf([30.1], [1, 12.3, 0], DT)
    rng = np.random.default_rng(3)
    u = 0.1 * rng.standard_normal(1000)
    y = signal.lfilter(numd, dend, u, zi=[0.5, -0.45])[0]
    ym = y + 0.035 * rng.standard_normal(y.size)
    ys = simulate_discrete(numd, dend, u, y_measured=ym, n_init=50)
    # the initial state is estimated to within the noise averaged over 50 points
    assert rms(ys, y) < 0.035 / np.sqrt(50) * 4


@pytest.mark.parametrize("bad", ["short", "constant", "mismatch", "nan"])
def test_bad_input(bad):
    u, y = _u(200), _u(200, 1)
    if bad == "short":
        u, y = u[:8], y[:8]
    if bad == "constant":
        u = np.ones(200)
    if bad == "mismatch":
        y = y[:150]
    if bad == "nan":
        y[3] = np.nan
    with pytest.raises(IdentificationError):
        ARX(2, 2, 1).fit(u, y)
