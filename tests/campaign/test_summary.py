"""Summary statistics against independent oracles."""

import math

import numpy as np
import pytest
from scipy import stats

from campaign.summary import spearman, wilson_interval


def test_wilson_interval_matches_the_closed_form_and_statsmodels_values():
    # reference values of the Wilson score interval (z = 1.96)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(20, 20)
    assert hi == 1.0 and lo == pytest.approx(0.8389, abs=1e-4)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_spearman_agrees_with_scipy_including_ties_and_nans():
    rng = np.random.default_rng(3)
    x = rng.normal(size=60)
    y = np.round(x ** 3 + rng.normal(scale=0.5, size=60))      # monotone, noisy, with ties
    y[[4, 9]] = np.nan
    ok = np.isfinite(y)
    assert spearman(x, y) == pytest.approx(stats.spearmanr(x[ok], y[ok]).statistic, abs=1e-12)
    fail = (x > 0.5).astype(float)
    assert spearman(x, fail) == pytest.approx(stats.spearmanr(x, fail).statistic, abs=1e-12)
    assert math.isnan(spearman(x, np.ones_like(x)))
