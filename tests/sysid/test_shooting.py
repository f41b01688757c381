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
    w = [(3 * (3 * m * m + 3 * m - 1) - 15 * i * i) / ((2 * m - 1) * (2 * m + 1) * (2 * m + 3))
         for i in range(-m, m + 1)]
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


def _linear_problem(seed=0, h=5, n=20, m=3, s=2, p=2):
    """Outputs linear in each horizon's initial state and in theta: Y_j = Sx_j x_j + St_j theta."""
    rng = np.random.default_rng(seed)
    Sx = rng.standard_normal((h, n, m, s))
    St = rng.standard_normal((h, n, m, p))
    w = np.array([2.0, 0.5, 1.0])[:m]
    x_true = rng.standard_normal((h, s))
    th_true = rng.standard_normal(p)
    Ym = np.einsum("hnms,hs->hnm", Sx, x_true) + np.einsum("hnmp,p->hnm", St, th_true)
    Ym = Ym + 0.01 * rng.standard_normal(Ym.shape)
    return Sx, St, w, Ym


def _joint_least_squares(Sx, St, w, Ym):
    """The independent oracle: one weighted least-squares problem over theta and every initial state."""
    h, n, m, s = Sx.shape
    p = St.shape[-1]
    A = np.zeros((h * n * m, p + h * s))
    for j in range(h):
        rows = slice(j * n * m, (j + 1) * n * m)
        A[rows, :p] = (St[j] * w[None, :, None]).reshape(-1, p)
        A[rows, p + j * s:p + (j + 1) * s] = (Sx[j] * w[None, :, None]).reshape(-1, s)
    b = (Ym * w).reshape(-1)
    sol = np.linalg.lstsq(A, b, rcond=None)[0]
    return sol[:p], sol[p:].reshape(h, s), A, b


def test_vp_step_is_the_joint_least_squares_solution_of_a_linear_problem():
    """On outputs linear in theta and the initial states, one Gauss-Newton step from zero (lam = 0) gives the
    joint weighted least-squares solution; H is the Schur complement of the joint normal matrix and the
    Gauss-Newton covariance its inverse times s2."""
    from sysid.shooting import parameter_covariance, vp_step

    Sx, St, w, Ym = _linear_problem()
    th, X, A, b = _joint_least_squares(Sx, St, w, Ym)
    dth, dX, H, gj = vp_step(Sx, Ym, St, w, 0.0)
    np.testing.assert_allclose(dth, th, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(dX, X, rtol=1e-9, atol=1e-12)
    N = A.T @ A
    p = th.size
    schur = N[:p, :p] - N[:p, p:] @ np.linalg.solve(N[p:, p:], N[p:, :p])
    np.testing.assert_allclose(H, schur, rtol=1e-9)
    np.testing.assert_allclose(gj.sum(axis=0), H @ th, rtol=1e-8)
    s2 = 0.3
    cov = parameter_covariance(H, gj, s2)
    np.testing.assert_allclose(cov["covariance"], s2 * np.linalg.inv(N)[:p, :p], rtol=1e-9)
    np.testing.assert_allclose(cov["gauss_newton"], np.sqrt(np.diag(cov["covariance"])), rtol=1e-12)


def test_fit_initial_states_reaches_each_horizons_least_squares_state():
    """theta known: the per-horizon Levenberg-Marquardt on a linear model converges to each horizon's own
    weighted least-squares initial state; a horizon whose replay fails keeps its start."""
    from sysid.shooting import fit_initial_states

    Sx, St, w, Ym = _linear_problem(seed=1)
    th = np.array([0.3, -0.2])
    Yt = Ym - np.einsum("hnmp,p->hnm", St, th)
    bad = 2

    def simulate(X):
        Y = np.einsum("hnms,hs->hnm", Sx, X)
        Y[bad] = np.nan
        return Y, np.arange(X.shape[0]) != bad

    X0 = np.zeros((Sx.shape[0], Sx.shape[-1]))
    X, Y, ok = fit_initial_states(simulate, lambda Y: Yt - Y, w, X0, Sx, 6)
    for j in range(Sx.shape[0]):
        if j == bad:
            np.testing.assert_array_equal(X[j], X0[j])
            assert not ok[j]
            continue
        A = (Sx[j] * w[None, :, None]).reshape(-1, Sx.shape[-1])
        xj = np.linalg.lstsq(A, (Yt[j] * w).reshape(-1), rcond=None)[0]
        np.testing.assert_allclose(X[j], xj, rtol=1e-6, atol=1e-9)
        assert ok[j]


def test_fit_initial_states_with_min_decrease_stops_replaying_converged_horizons():
    """min_decrease: each horizon ends within min_decrease of its own least-squares cost (on a linear model the
    linearised gain of the next step is the exact one), and a horizon is not replayed once its next step would
    gain less; ``rows`` name the horizons replayed. Without it every horizon is replayed on every iteration."""
    from sysid.shooting import fit_initial_states

    Sx, St, w, Ym = _linear_problem(seed=2)
    h = Sx.shape[0]
    calls = []

    def simulate(X, rows):
        calls.append(np.asarray(rows).tolist())
        return np.einsum("hnms,hs->hnm", Sx[rows], X), np.ones(len(rows), bool)

    X0 = np.zeros((h, Sx.shape[-1]))
    fit_initial_states(lambda X: simulate(X, np.arange(h)), lambda Y: Ym - Y, w, X0, Sx, 6)
    assert calls == [list(range(h))] * 7   # the start and six iterations
    calls.clear()
    min_decrease = 1e-3
    X, Y, ok = fit_initial_states(simulate, lambda Y, rows: Ym[rows] - Y, w, X0, Sx, 6, min_decrease)
    assert ok.all() and not X0.any()   # the start is not modified
    for j in range(h):
        A = (Sx[j] * w[None, :, None]).reshape(-1, Sx.shape[-1])
        b = (Ym[j] * w).reshape(-1)
        c_ls = float(np.sum((b - A @ np.linalg.lstsq(A, b, rcond=None)[0]) ** 2))
        c_j = float(np.sum(((Ym[j] - Y[j]) * w) ** 2))
        assert -1e-12 * c_ls <= c_j - c_ls < min_decrease
    # the start and the step that converges every horizon (lam 1e-6: the Gauss-Newton step), then nothing
    assert calls == [list(range(h))] * 2
