"""Turbulence as its own effect (issue 26, item 4): the Dryden gusts of the effect wind fitted from the residual's
covariance (sysid/discrepancy/turbulence.py), and the steady wind tested against them.

Oracles: the simulator's own gust sampler (sitl.wind.DrydenTurbulence, an exact discretisation of the shaping
filters) for the autocorrelation and for a synthetic residual of known spectrum; the hidden truth of simulated flights
(experiments.discrepancy_cases) for the workflow. Seeds 9261-9265 are used nowhere else.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from experiments.discrepancy_cases import CaseSpec, make_case
from sitl.wind import DrydenTurbulence
from sysid import discrepancy as D
from sysid.discrepancy import turbulence as T

#: The issue's case: Dryden turbulence of twice the file's intensities, no mean wind.
SIGMA = (1.2, 1.2, 0.6)
LENGTHS = (24.2, 24.2, 3.05)
GUSTS_ONLY = (("effects.wind.north_m_s", 0.0), ("effects.wind.east_m_s", 0.0),
              ("effects.wind.sigma_u_m_s", SIGMA[0]), ("effects.wind.sigma_v_m_s", SIGMA[1]),
              ("effects.wind.sigma_w_m_s", SIGMA[2]))


def test_the_dryden_autocorrelation_is_the_simulators_gust():
    """The autocorrelations the fit uses (exp(-t/T) along the wind, (1 - t/2T) exp(-t/T) across it) against the
    empirical ones of 2000 s of the simulator's sampler (T = 1.02 s: some 2000 independent samples, a standard error
    of about 0.03 on each estimate)."""
    rng = np.random.default_rng(9265)
    L, V = 3.05, 3.0
    d = DrydenTurbulence((1.0, 1.0, 1.0), (L, L, L), V, 0.02, 0.0, rng)
    w = np.array([d.step() for _ in range(100_000)])
    for lag_frames in (5, 25, 50, 100):
        for axis, lateral in ((0, False), (1, True), (2, True)):
            x = w[:, axis] - w[:, axis].mean()
            emp = float(np.mean(x[:-lag_frames] * x[lag_frames:]) / np.var(x))
            model = float(T.dryden_correlation(lag_frames * 0.02, L, V, lateral))
            assert abs(emp - model) < 0.1, (lag_frames, axis, emp, model)


def _draw(rng, mean, cov):
    """A normal draw through the Cholesky factor (unique, so the same draw on every platform; numpy's
    multivariate_normal goes through an eigen- or singular-value decomposition whose vectors' signs are not)."""
    jitter = 1e-12 * max(float(np.trace(cov)) / max(cov.shape[0], 1), 1e-300)
    return mean + np.linalg.cholesky(cov + jitter * np.eye(cov.shape[0])) @ rng.standard_normal(mean.size)


def _synthetic_blocks(columns: T.GustBlocks, sigma, seed) -> T.GustBlocks:
    """GustBlocks of a synthetic residual through the response columns of a real flight's blocks (``columns``: their
    Gram matrices and horizon times) with Dryden gusts of intensities ``sigma`` drawn as the fit's model has them:
    each horizon's fast coefficients (its cosines 2..K-1 and their products with its mean gust) on their own, the
    slow ones (mean gusts, their products, first cosines) jointly over the horizons, from the covariances of the
    Dryden autocorrelations (checked against the simulator's sampler above), plus white noise of unit variance. With
    ``C = Q R`` the columns, ``z = Q (R c + e1) + e_perp``: the residual's Gram entries are ``C'z = R'(R c + e1)`` and
    ``z'z = |R c + e1|^2 + chi2(N - p)``."""
    rng = np.random.default_rng(seed)
    blocks = T.GustBlocks(columns.t_frames_s, columns.gram, columns.n, columns.basis, 0.0, np.array(LENGTHS), 3.0, ())
    G = T.gust_covariances(blocks)
    fast_cov, slow_cov, slow_mean = T.coefficient_moments(np.square(sigma), G)
    H, m = slow_mean.shape
    slow = _draw(rng, slow_mean.reshape(-1), slow_cov.transpose(0, 2, 1, 3).reshape(H * m, H * m)).reshape(H, m)
    fast_idx, slow_idx = T.coefficient_layout(blocks)
    p = columns.gram.shape[1] - 1
    grams = []
    for j in range(H):
        c = np.zeros(p)
        c[fast_idx] = _draw(rng, np.zeros(fast_idx.size), fast_cov[j])
        c[slow_idx] = slow[j]
        M = columns.gram[j, :p, :p]
        R = np.linalg.cholesky(M + 1e-9 * np.trace(M) / p * np.eye(p)).T
        y = R @ c + rng.standard_normal(p)
        gram = np.zeros((p + 1, p + 1))
        gram[:p, :p] = M
        gram[:p, p] = gram[p, :p] = R.T @ y
        gram[p, p] = y @ y + rng.chisquare(columns.n[j] - p)
        grams.append(gram)
    return T.GustBlocks(blocks.t_frames_s, np.array(grams), columns.n, columns.basis, 0.0, np.array(LENGTHS), 3.0, ())


@pytest.fixture(scope="module")
def calm_pass():
    """A calm 30 s hover tour (seed 9264): its given model, first pass and replay."""
    data, model, _ = make_case(CaseSpec((), seed=9264))
    prep = D.prepare(data, model)
    return model, prep, D.replay(prep, model)


@pytest.fixture(scope="module")
def calm_columns(calm_pass):
    """The response columns of the calm hover tour on its given model's replay."""
    model, prep, base = calm_pass
    return T.gust_blocks(prep, base, model)


def test_the_spectral_fit_recovers_a_known_spectrum_and_finds_none_in_noise(calm_columns):
    """Synthetic residuals of known Dryden intensities (drawn as the model has them through a real hover's response
    columns, 24 horizons), six draws: each is significant (the likelihood ratio beats its threshold) with the noise
    scale within 5 % of 1, and the errors are of the size of the sigmas: over the 18 intensities the RMS of (fit -
    truth) / sigma lies between 0.4 and 1.75 and none exceeds 4.5. Measured over 36 draws (seeds 9265-9276): RMS
    1.29, 31 of 36 within 2 sigma, largest 2.55, so the fit's sigmas run about 1.3x small even on residuals of
    its own model (docs/discrepancy.md, "Turbulence"); with that, each bound fails about once in fifty draws of
    the test or less. (One draw's three errors each within 2 sigma, the test before, passes or fails with the
    platform's random draws.) White noise alone (intensities 0): the ratio stays below its threshold and nothing
    is significant. (Drawn with the simulator's sampler instead, the model's approximations show: over nine draws
    the intensities' errors are 1.2, 2.0 and 1.3 of their sigmas RMS.)"""
    z = []
    for seed in range(9265, 9271):
        fit = T.fit_turbulence(_synthetic_blocks(calm_columns, SIGMA, seed))
        assert fit.significant and fit.lr > fit.lr_required, (seed, fit.lr, fit.lr_required)
        assert abs(fit.noise_scale - 1.0) < 0.05, (seed, fit.noise_scale)
        z += [(v - truth) / s for v, s, truth in zip(fit.theta, fit.std, SIGMA, strict=True)]
    z = np.array(z)
    assert 0.4 <= float(np.sqrt(np.mean(z ** 2))) <= 1.75, z.round(2)
    assert float(np.max(np.abs(z))) <= 4.5, z.round(2)
    calm = T.fit_turbulence(_synthetic_blocks(calm_columns, (0.0, 0.0, 0.0), 9265))
    assert calm.lr < calm.lr_required and not calm.significant, (calm.lr, calm.description())


def test_the_gust_blocks_split_over_the_executor_are_those_in_one_piece(calm_pass, calm_columns):
    """The oracle is the same computation in one piece: every horizon's blocks are computed on their own, so split
    over the workflow's two workers they are the same, in the same order, to the rounding of the matrix products
    (BLAS called from two threads at once may sum in another order: on a fresh install 1.5 % of the Gram entries
    differed in the last bits, at most 5e-11 relative)."""
    model, prep, base = calm_pass
    with ThreadPoolExecutor(2) as ex:
        split = T.gust_blocks(prep, base, model, executor=ex)
    for name in ("t_frames_s", "n", "basis", "lengths_m", "horizons"):
        np.testing.assert_array_equal(getattr(split, name), getattr(calm_columns, name), err_msg=name)
    scale = float(np.max(np.abs(calm_columns.gram)))
    np.testing.assert_allclose(split.gram, calm_columns.gram, rtol=1e-9, atol=1e-12 * scale, err_msg="gram")
    assert split.per_channel.keys() == calm_columns.per_channel.keys()
    for c, parts in calm_columns.per_channel.items():
        for a, b in zip(split.per_channel[c], parts, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * max(float(np.max(np.abs(b))), 1e-300),
                                       err_msg=c)


def _first(blocks: T.GustBlocks, h: int) -> T.GustBlocks:
    """The blocks of the first ``h`` horizons (a smaller likelihood, for a quick fit)."""
    return T.GustBlocks(blocks.t_frames_s[:h], blocks.gram[:h], blocks.n[:h], blocks.basis, blocks.heading_rad,
                        blocks.lengths_m, blocks.V_m_s, blocks.channels)


def test_the_fit_over_the_executor_is_the_fit_in_one_thread(calm_columns):
    """The likelihoods that do not depend on each other (the starts, the gradient's and the Hessian's differences,
    the half-widths) evaluated on the executor's workers: the same fit. Without its uncertainty: the same value and
    likelihood, the std left NaN. On 8 horizons of a synthetic residual of the issue's intensities."""
    blocks = _synthetic_blocks(_first(calm_columns, 8), SIGMA, 9265)
    serial = T.fit_turbulence(blocks)
    with ThreadPoolExecutor(2) as ex:
        split = T.fit_turbulence(blocks, executor=ex)
        bare = T.fit_turbulence(blocks, executor=ex, uncertainty=False)
    # the same to the rounding of the matrix products (BLAS from two threads at once may sum in another order)
    for fit in (split, bare):
        np.testing.assert_allclose(fit.theta, serial.theta, rtol=1e-7, atol=1e-9)
        assert (fit.loglik, fit.noise_scale, fit.lr) == pytest.approx((serial.loglik, serial.noise_scale, serial.lr),
                                                                      rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(split.std, serial.std, rtol=1e-6)
    assert np.all(np.isfinite(serial.std)) and np.all(np.isnan(bare.std)) and not bare.significant


def test_the_compiled_elimination_is_lapacks_determinant_and_solve():
    """The likelihood's elimination (two rows at a time, skipping a zero multiplier) against LAPACK's slogdet and
    solve: odd and even sizes, a matrix with many zero entries (zero multipliers) and one that needs pivoting."""
    rng = np.random.default_rng(2026)
    for n in (1, 2, 7, 40, 97):
        for sparse in (False, True):
            B = rng.normal(size=(n, n))
            if sparse:
                B[rng.random((n, n)) < 0.6] = 0.0
                B += 3.0 * np.eye(n)
            c = rng.normal(size=n)
            logdet, x = T._logdet_solve(B.copy(), c.copy())
            assert logdet == pytest.approx(np.linalg.slogdet(B)[1], rel=1e-12, abs=1e-12)
            np.testing.assert_allclose(x, np.linalg.solve(B, c), rtol=1e-9, atol=1e-12)


def test_the_hessian_of_a_quadratic_is_its_matrix():
    """Central differences are exact on a quadratic 0.5 x'Mx + b'x: the Hessian is M, with its points evaluated in
    one thread or on the executor, to rounding (about 4 eps |f| / h^2 = 1.4e-10 here: |f| = 16, steps h of 0.01 |x|
    >= 0.01)."""
    M = np.array([[4.0, 1.0, 0.5, 0.0], [1.0, 3.0, 0.2, 0.1], [0.5, 0.2, 2.0, 0.3], [0.0, 0.1, 0.3, 1.0]])
    b = np.array([0.3, -0.2, 0.1, 0.05])

    def f(x):
        return 0.5 * x @ M @ x + b @ x

    x = np.array([2.0, 1.0, -1.5, 3.0])
    with ThreadPoolExecutor(2) as ex:
        for H in (T._hessian(f, x), T._hessian(f, x, executor=ex)):
            np.testing.assert_allclose(H, M, rtol=0.0, atol=1e-8)


def _flight(seed, truth_values, effects=("wind",)):
    return make_case(CaseSpec(effects, seed=seed, truth_values=truth_values))


def test_turbulence_alone_is_named_turbulence_not_a_steady_wind():
    """The issue's case: Dryden gusts of 1.2/1.2/0.6 m/s, no mean wind, 30 s hover tour (seed 9261), the given model
    without wind. No steady wind is named; turbulence is, each intensity within 2 sigma of the truth (measured 1.09
    +- 0.28, 1.06 +- 0.22, 0.77 +- 0.12), and the parameter file written has the wind on at a steady zero with the
    fitted intensities."""
    data, model, _ = _flight(9261, GUSTS_ONLY)
    res = D.run(data, model, max_effects=1)
    assert "wind" not in [ev.candidate.name for ev in res.named], D.verdict(res)
    turb = res.turbulence
    assert turb is not None and turb.named, D.verdict(res)
    assert D.verdict(res).startswith("turbulence: sigma_u_m_s = "), D.verdict(res)
    for v, s, truth in zip(turb.theta, turb.std, SIGMA, strict=True):
        assert abs(v - truth) <= 2 * s, turb.description()
    out = res.params_out
    assert out.effect_enabled("wind") and out["effects.wind.north_m_s"] == 0.0 == out["effects.wind.east_m_s"]
    assert [out[k] for k in T.INTENSITIES] == pytest.approx(list(turb.theta))
    doc = res.to_json()["turbulence"]
    assert doc["named"] and doc["effect"] == "wind" and set(doc["parameters"]) == set(T.INTENSITIES)


def test_a_steady_wind_fitted_to_gusts_is_explained_by_them():
    """On the same flight the wind candidate's own fit is (-1.59, -1.79) +- (0.31, 0.45) m/s: 5 sigma from calm by its
    own std, which ignores that the gusts of one flight have an average of their own. Tested against the gusts
    (wind_against_gusts) it is null: wind + gusts beat gusts alone by a likelihood ratio of 3.9 (20.7 needed), and
    with the gusts' spread (0.76 m/s on each component) it is within 3 sigma of calm."""
    from sysid.discrepancy.scoring import evaluate_candidate

    data, model, _ = _flight(9261, GUSTS_ONLY)
    prep = D.prepare(data, model)
    base = D.replay(prep, model)
    cand = next(c for c in D.candidates(model) if c.name == "wind")
    ev = evaluate_candidate((prep, base, cand))
    assert not D.parameters_null(ev.theta, ev.std, D.Options().null_sigma), (ev.theta, ev.std)
    test = T.wind_against_gusts(prep, base, model, ev, None, D.Options())
    assert test["explained_by_turbulence"] and test["null"], test
    assert all(g > s for g, s in zip(test["std_gusts_m_s"], ev.std, strict=True)), test


def test_the_calm_control_names_no_turbulence():
    """Nothing hidden (seed 9263, 30 s hover tour): no effect, no turbulence, no unexplained channel."""
    data, model, _ = _flight(9263, (), effects=())
    res = D.run(data, model, max_effects=1)
    assert D.verdict(res) == "no significant discrepancy"
    assert res.turbulence is None or not res.turbulence.named
    assert res.to_json()["turbulence"] is None or not res.to_json()["turbulence"]["named"]


@pytest.mark.extended
def test_a_gusty_wind_is_named_wind_and_turbulence_with_nothing_unexplained():
    """A steady 3 m/s wind from the south under the file's gusts (0.6/0.6/0.3 m/s), 30 s hover tour (seed 9262):
    before, the wind was named and heave, x and y were left unexplained (5 of 5 runs). Now the wind is named (2.60 +-
    0.18 m/s north: its std holds the gusts' spread, 0.15), turbulence beside it (0 +- 0.23, 0.92 +- 0.17, 0.30 +-
    0.047), and no channel is unexplained: the gusts' predicted residual accounts for every channel's (28 s)."""
    data, model, _ = _flight(9262, (("effects.wind.north_m_s", 3.0),))
    res = D.run(data, model, max_effects=2)
    assert [ev.candidate.name for ev in res.named][:1] == ["wind"], D.verdict(res)
    assert res.turbulence is not None and res.turbulence.named, D.verdict(res)
    assert not {"heave", "x", "y"} & {u.channel for u in res.unexplained}, D.verdict(res)
    tests = res.turbulence.steady_wind
    assert tests and not tests[0]["null"] and tests[0]["std_gusts_m_s"][0] > 0, tests
