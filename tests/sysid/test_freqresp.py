"""sysid.freqresp: the empirical response recovers a known system where the coherence is high."""

import numpy as np
import pytest
from scipy import signal

from sysid.d2c import c2d_tf
from sysid.freqresp import check, empirical_response, model_response


def _data(num, den, n=6000, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    u = signal.lfilter([1.0], [1, -0.5], rng.standard_normal(n))
    numd, dend = c2d_tf(num, den, 0.02)
    y = signal.lfilter(numd, dend, u)
    return u, y + noise * rng.standard_normal(n)


def test_noise_free_estimate_equals_the_system():
    num, den = [5760.0], [1, 27.7, 5760]  # the compliance mode of eq. (19), 12 Hz
    u, y = _data(num, den)
    f, H, coh = empirical_response(u, y, nperseg=256)
    G = model_response(num, den, f)
    band = (f > 0.5) & (f < 20)
    assert np.all(coh[band] > 0.98)
    np.testing.assert_allclose(np.abs(H[band]), np.abs(G[band]), rtol=0.05)


def test_check_reports_a_band_and_small_errors_for_the_right_model_only():
    num, den = [1241.5], [1, 6.84, 0]
    u, y = _data(num, den, noise=np.radians(2.0))
    u = u * 1e-3
    y = signal.lfilter(*c2d_tf(num, den, 0.02), u) + np.radians(2.0) * np.random.default_rng(1).standard_normal(u.size)
    good = check(u, y, num, den, integrating=True)
    assert good["band_hz"] is not None and good["bins_in_band"] >= 3
    assert good["rms_magnitude_error_db"] < 1.0
    wrong = check(u, y, [1241.5 * 1.5], [1, 6.84, 0], integrating=True)  # gain 1.5x: 3.5 dB
    assert wrong["rms_magnitude_error_db"] == pytest.approx(20 * np.log10(1.5), abs=1.0)


def test_no_coherence_no_band():
    rng = np.random.default_rng(3)
    out = check(rng.standard_normal(3000), rng.standard_normal(3000), [1.0], [1, 1.0, 0])
    assert out["band_hz"] is None or out["bins_in_band"] < 3
