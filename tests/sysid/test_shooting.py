"""The shared multiple-shooting start-state estimate against hand calculations."""

import math

import numpy as np
import pytest

from sysid.shooting import body_rates, local_fit


def test_local_fit_is_exact_on_a_parabola_and_names_bad_starts():
    dt = 0.02
    t = np.arange(100) * dt
    Y = np.stack([3.0 - 2.0 * t + 5.0 * t**2, np.sin(0.0 * t) + 7.0], axis=1)
    starts = [6, 40, 93]
    val, der = local_fit(Y, starts, dt_s=dt)
    for i, k in enumerate(starts):
        assert val[i, 0] == pytest.approx(3.0 - 2.0 * t[k] + 5.0 * t[k] ** 2, abs=1e-10)
        assert der[i, 0] == pytest.approx(-2.0 + 10.0 * t[k], abs=1e-9)
        assert val[i, 1] == pytest.approx(7.0) and der[i, 1] == pytest.approx(0.0, abs=1e-9)
    v1, d1 = local_fit(Y[:, 0], starts, dt_s=dt)  # a 1-D signal gives 1-D results
    np.testing.assert_allclose(v1, val[:, 0])
    np.testing.assert_allclose(d1, der[:, 0])
    with pytest.raises(ValueError, match="6 samples inside"):
        local_fit(Y, [5], dt_s=dt)
    with pytest.raises(ValueError, match="6 samples inside"):
        local_fit(Y, [94], dt_s=dt)


def test_local_fit_averages_white_noise():
    """Variance of the value of a least-squares quadratic over 13 points: the centre element of
    (V^T V)^-1 V^T ... = sum of the squared centre-row weights, 0.1748 for 13 points (by hand:
    weights (3 (3m^2 + 3m - 1) - 15 i^2) / ((2m - 1)(2m + 1)(2m + 3)) with m = 6)."""
    m = 6
    w = [(3 * (3 * m * m + 3 * m - 1) - 15 * i * i) / ((2 * m - 1) * (2 * m + 1) * (2 * m + 3)) for i in range(-m, m + 1)]
    assert sum(w) == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    Y = rng.normal(size=(20000, 1))
    val, _ = local_fit(Y, np.arange(6, 19994, 13))
    assert np.var(val) == pytest.approx(sum(x * x for x in w), rel=0.05)


def test_body_rates_eq1_by_hand():
    # level: omega = Euler rates
    np.testing.assert_allclose(body_rates([[0, 0, 1.0]], [[0.1, 0.2, 0.3]]), [[0.1, 0.2, 0.3]])
    # theta = 90 deg: a yaw rate is a roll rate of -psi_dot (p = phi_dot - psi_dot sin theta)
    np.testing.assert_allclose(body_rates([[0, math.pi / 2, 0]], [[0.0, 0.0, 0.5]]), [[-0.5, 0, 0]], atol=1e-12)
    # phi = 90 deg: theta_dot appears as -r, psi_dot (cos theta = 1) as q
    np.testing.assert_allclose(body_rates([[math.pi / 2, 0, 0]], [[0.0, 0.4, 0.3]]), [[0.0, 0.3, -0.4]], atol=1e-12)
