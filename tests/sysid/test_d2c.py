"""sysid.d2c: the matrix-log ZOH conversion inverts scipy's exact ZOH discretisation."""

import numpy as np
import pytest
from scipy import signal

from sysid.d2c import D2CError, c2d_tf, d2c_ss, d2c_tf

DT = 0.02


def _random_system(rng, n, m, p, marginal):
    """Random real continuous system with poles inside |Im s| < pi/dt (no aliasing).

    ``marginal``: poles on the imaginary axis, one of: an integrator, a double
    integrator (a Jordan block), an undamped oscillator.
    """
    blocks = []
    if marginal:
        kind = int(rng.integers(3)) if n >= 2 else 0
        if kind == 0:
            blocks.append(np.zeros((1, 1)))
        elif kind == 1:
            blocks.append(np.array([[0.0, 1.0], [0.0, 0.0]]))
        else:
            w = rng.uniform(0.5, 30.0)
            blocks.append(np.array([[0.0, w], [-w, 0.0]]))
    size = sum(b.shape[0] for b in blocks)
    while size < n:
        if n - size >= 2 and rng.random() < 0.5:
            re, im = -rng.uniform(0.05, 40.0), rng.uniform(0.5, 0.8 * np.pi / DT)
            blocks.append(np.array([[re, im], [-im, re]]))
        else:
            blocks.append(np.array([[-rng.uniform(0.05, 60.0)]]))
        size = sum(b.shape[0] for b in blocks)
    J = np.zeros((n, n))
    k = 0
    for b in blocks:
        s = b.shape[0]
        J[k:k + s, k:k + s] = b
        k += s
    T = rng.standard_normal((n, n)) + 2 * np.eye(n)
    A = T @ J @ np.linalg.inv(T)
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    D = rng.standard_normal((p, m))
    return A, B, C, D


@pytest.mark.parametrize("marginal", [False, True])
def test_inverts_scipy_zoh_on_random_systems(marginal):
    rng = np.random.default_rng(20260 + marginal)
    worst = 0.0
    for _trial in range(60):
        n = int(rng.integers(1, 6))
        if marginal and n < 2:
            n = 2
        m, p = int(rng.integers(1, 3)), int(rng.integers(1, 3))
        A, B, C, D = _random_system(rng, n, m, p, marginal)
        Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), DT, method="zoh")
        A2, B2, C2, D2 = d2c_ss(Ad, Bd, Cd, Dd, DT)
        scale = max(1.0, np.abs(A).max(), np.abs(B).max())
        err = max(np.abs(A2 - A).max(), np.abs(B2 - B).max()) / scale
        worst = max(worst, err)
        np.testing.assert_array_equal(C2, C)
        np.testing.assert_array_equal(D2, D)
    assert worst < 1e-9, worst


def test_transfer_function_round_trip():
    # the paper's roll model, the yaw model and the heave model (section 4)
    for num, den in (([1540.0], [1, 9.65, 0]), ([30.1], [1, 12.3, 0]),
                     ([326000.0], np.polymul([1, 0.942, 1.01], [1, 28.7, 5004])),
                     ([0.559, 45.8, 1540], [1, 10.2, 4.85])):
        numd, dend = c2d_tf(num, den, DT)
        num2, den2 = d2c_tf(numd, dend, DT)
        den = np.asarray(den, float)
        num_full = np.concatenate([np.zeros(den.size - len(num)), num])
        np.testing.assert_allclose(den2, den, rtol=1e-9, atol=1e-9 * np.abs(den).max())
        np.testing.assert_allclose(num2, num_full, rtol=1e-9, atol=1e-9 * np.abs(num_full).max())


def test_negative_real_discrete_pole_is_a_clear_error():
    with pytest.raises(D2CError, match="negative real axis"):
        d2c_tf([0.0, 0.1, 0.05], [1.0, -0.5, -0.3], DT)  # poles 0.85 and -0.35
    with pytest.raises(D2CError, match="z = 0"):
        d2c_tf([0.0, 0.0, 1.0], [1.0, -0.9, 0.0], DT)


def test_error_is_a_user_error():
    from sitl.errors import HeliSitlError

    assert issubclass(D2CError, HeliSitlError)
