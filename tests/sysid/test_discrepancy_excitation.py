"""The excitation report's bounds against hand calculations (sysid.discrepancy.excitation)."""

import math

import numpy as np
import pytest

from sysid.discrepancy.excitation import _null_bound, _separation_bound, _spread


def test_the_null_bound_is_three_sandwich_sigmas_of_the_linearly_fitted_strength():
    """Three horizons with d = 2 (one frame): <d, d> = 4 each, and r = 2, 4, 0 give <d, r> = 4, 8, 0:
    s_hat = 12/12 = 1, the per-horizon departures 0, 4, -4, so var = 32 x 3/2 / 12^2 = 1/3 (above the
    white-noise 1/12) and the bound is 3 sqrt(1/3) = 1.732. On a residual that is the change itself (no
    spread) the white-noise 3 / g remains."""
    D = [np.array([[2.0]])] * 3
    assert _null_bound(D, [np.array([2.0]), np.array([4.0]), np.array([0.0])], 3.0) == pytest.approx(3 / math.sqrt(3))
    assert _null_bound(D, [np.array([2.0])] * 3, 3.0) == pytest.approx(3 / math.sqrt(12))
    assert _null_bound(D[:2], [np.array([2.0]), np.array([4.0])], 3.0) == 0.0   # too few horizons to tell
    assert _null_bound(D + [None], [np.array([2.0]), np.array([4.0]), np.array([0.0]), None], 3.0) == \
        pytest.approx(3 / math.sqrt(3))


def test_the_null_bound_counts_the_other_free_parameters_as_the_sandwich_does():
    """With a second free parameter (the wind's east component) the strength's std is the marginal of the
    two-parameter sandwich, written out here: A^-1 (sum g_j g_j') A^-1 G/(G - 1), at least sqrt(A^-1[0, 0]);
    it is larger than the one-parameter bound when the second column is correlated with the first."""
    rng = np.random.default_rng(4)
    G, n = 8, 30
    D = [rng.standard_normal((n, 2)) for _ in range(G)]
    for d in D:
        d[:, 1] += 0.8 * d[:, 0]
    R = [d @ np.array([1.0, 0.2]) + rng.standard_normal(n) * (1 + 2 * (j % 2)) for j, d in enumerate(D)]
    H = sum(d.T @ d for d in D)
    theta = np.linalg.solve(H, sum(d.T @ r for d, r in zip(D, R, strict=True)))
    gj = np.array([d.T @ (r - d @ theta) for d, r in zip(D, R, strict=True)])
    Hi = np.linalg.inv(H)
    want = math.sqrt(max((Hi @ gj.T @ gj @ Hi)[0, 0] * G / (G - 1), Hi[0, 0]))
    assert _null_bound(D, R, 3.0) == pytest.approx(3 * want, rel=1e-10)
    assert _null_bound(D, R, 3.0) > _null_bound([d[:, :1] for d in D], R, 3.0)


def test_the_null_bound_at_another_strength_takes_its_columns_there_and_the_residual_from_the_file_strength():
    """D_at: the change per unit strength at another strength (an effect twice as steep there). The residual
    beyond the effect is the one fitted with D (the first test's s_hat = 1: e = 0, 2, -2), and A and g_j come
    from D_at: A = 48, g_j = 4 x (0, 2, -2), var = 128 x 3/2 / 48^2 = 1/12, a quarter of the first test's 1/3:
    half the bound. A D_at of another shape (1, 3, 2 on the three horizons) with the residual still D's: A = 14,
    g = (0, 6, -4), var = 52 x 3/2 / 14^2."""
    D = [np.array([[2.0]])] * 3
    R = [np.array([2.0]), np.array([4.0]), np.array([0.0])]
    assert _null_bound(D, R, 3.0, [2.0 * d for d in D]) == pytest.approx(0.5 * _null_bound(D, R, 3.0))
    D_at = [np.array([[1.0]]), np.array([[3.0]]), np.array([[2.0]])]
    e = [0.0, 2.0, -2.0]                              # r_j - D_j s_hat with s_hat = 1 from D
    A = 1.0 + 9.0 + 4.0
    g = [1.0 * e[0], 3.0 * e[1], 2.0 * e[2]]
    var = max(sum(x * x for x in g) * 1.5 / A ** 2, 1.0 / A)
    assert _null_bound(D, R, 3.0, D_at) == pytest.approx(3.0 * math.sqrt(var), rel=1e-12)
    assert _null_bound(D, R, 3.0, D_at[:2] + [None]) == 0.0   # two horizons left: too few to tell


def test_the_spread_is_the_clustered_noise_of_the_statistic_along_the_effect_over_the_white_one():
    """One frame per horizon, the change u = (2, 0, 0, 0, 0, 0) on x (channel 0) and a residual of c_j u with
    c = 1, 2, 0, 1 plus an orthogonal part on y: the effect fitted linearly takes theta = mean(c) = 1, so the
    residual beyond it along u is (c_j - 1) |u|^2 = 0, 4, -4, 0 on x. Clustered variance 32 x 4/3, white
    |u|^2 G = 16: kappa^2 = 8/3 on x and over all channels; 1 on the channels u does not touch. A residual that is
    the effect itself (no spread) gives 1 (white noise is the floor: never below 1); fewer than 3 horizons, 1."""
    u = np.zeros(6)
    u[0] = 2.0
    c = [1.0, 2.0, 0.0, 1.0]
    U = [u.copy() for _ in c]
    D = [u.reshape(-1, 1) for _ in c]
    R = [cj * u + np.array([0, 5.0 * (j - 1), 0, 0, 0, 0]) for j, cj in enumerate(c)]
    kappa = _spread(U, D, R)
    assert kappa.shape == (7,)
    assert kappa[0] == pytest.approx(math.sqrt(8 / 3), rel=1e-12) and kappa[6] == pytest.approx(math.sqrt(8 / 3))
    np.testing.assert_array_equal(kappa[1:6], 1.0)
    np.testing.assert_array_equal(_spread(U, D, [1.5 * u for _ in c]), 1.0)
    np.testing.assert_array_equal(_spread(U[:2], D[:2], R[:2]), 1.0)
    # horizons that did not replay are left out: three left, c = 1, 2, 0 (theta 1): 32 x 3/2 / 12, kappa^2 = 4
    assert _spread(U[:3] + [None], D, R)[6] == pytest.approx(2.0, rel=1e-12)
    # a residual of the candidate replayed near its fitted strength in place of the model's: fitted as R is (a
    # Gauss-Newton step from there), so one without the orthogonal part gives the same spread; its missing
    # horizons are left out as the changes' are
    assert _spread(U, D, [cj * u for cj in c])[0] == pytest.approx(math.sqrt(8 / 3), rel=1e-12)
    assert _spread(U, D, [cj * u for cj in c[:3]] + [None])[6] == pytest.approx(2.0, rel=1e-12)


def test_the_separation_bound_needs_the_part_the_other_candidate_cannot_produce():
    """d = (1, 0) against the other's (1, 1): the other explains <d, o>^2 / |o|^2 = 1/2 of |d|^2 = 1, so
    |d_perp| = sqrt(1/2) and with no extra parameters s > (2 + 2) / sqrt(1/2) = 5.657; a penalty of 6 gives
    (2 + sqrt(16)) / sqrt(1/2). Identical changes cannot be told apart (infinite); an orthogonal one from
    another horizon is told apart at (2 + 2) / 1. Horizons where either did not replay are left out."""
    d, o = [np.array([1.0, 0.0])], [np.array([1.0, 1.0])]
    assert _separation_bound(d, o, 0.0) == pytest.approx(4 / math.sqrt(0.5))
    assert _separation_bound(d, o, 6.0) == pytest.approx(6 / math.sqrt(0.5))
    assert _separation_bound(d, [np.array([2.0, 0.0])], 0.0) == math.inf
    assert _separation_bound([np.array([1.0, 0.0]), None], [np.array([0.0, 1.0]), np.array([5.0, 5.0])],
                             0.0) == pytest.approx(4.0)


def test_variants_of_one_mechanism_are_no_competitors_but_other_variants_are():
    """Two candidates with the same change cannot be told apart (infinite bound), except the flybar's two
    models, which are the same mechanism at two fidelities (naming either names the flybar): for those the
    nearest candidate is the next other effect, whose bound is the hand-calculated 4 / sqrt(1/2)."""
    from sysid.discrepancy.candidates import Candidate
    from sysid.discrepancy.excitation import _nearest, _Signature

    d = [np.array([1.0, 0.0])]
    other = [np.array([1.0, 1.0])]

    def sig(cand, ds):
        return _Signature(cand, None, ds, None, None, 1, np.array([]), np.zeros(0, bool))

    def never(*_):
        raise AssertionError("no candidate with a strength to replay")

    qs = Candidate("flybar", (), (("effects.flybar.model", "quasi_steady"),))
    fh = Candidate("flybar", (), (("effects.flybar.model", "first_harmonic"),))
    hinge = Candidate("hinge_offset", ())
    sigs = [sig(qs, d), sig(fh, d), sig(hinge, other)]
    label, bound = _nearest(sigs[0], sigs, 0.0, 0.0, never)
    assert label == "hinge_offset" and bound == pytest.approx(4 / math.sqrt(0.5))
    allax = Candidate("servo_delay", (), (("effects.servo_delay.axes", "all"),))
    cyc = Candidate("servo_delay", (), (("effects.servo_delay.axes", "cyclic"),))
    sigs = [sig(allax, d), sig(cyc, d), sig(hinge, other)]
    label, bound = _nearest(sigs[0], sigs, 0.0, 0.0, never)
    assert label == "servo_delay (axes=cyclic)" and bound == math.inf
