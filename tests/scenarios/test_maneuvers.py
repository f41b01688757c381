"""Excitation manoeuvres against hand calculations."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from scenarios import maneuvers as mv
from sitl.errors import HeliSitlError

FS = 1000.0  # Hz, fine sampling for the integrals


def _grid(duration_s, fs=FS):
    return np.arange(int(round(duration_s * fs))) / fs


def test_doublet_values_and_zero_integral():
    t = _grid(2.0)
    u = mv.doublet(t, 0.3, 2.0)
    assert_allclose(u[t < 1.0], 0.3)
    assert_allclose(u[t >= 1.0], -0.3)
    assert abs(u.sum() / FS) < 1e-12
    assert mv.doublet(-0.01, 0.3, 2.0) == 0.0
    assert mv.doublet(2.0, 0.3, 2.0) == 0.0


def test_3211_pulses_integral_and_energy():
    A, T = 0.2, 7.0  # unit = 1 s
    t = _grid(T)
    u = mv.signal_3211(t, A, T)
    # +A on [0,3), -A on [3,5), +A on [5,6), -A on [6,7)
    assert_allclose(u[(t >= 0) & (t < 3)], A)
    assert_allclose(u[(t >= 3) & (t < 5)], -A)
    assert_allclose(u[(t >= 5) & (t < 6)], A)
    assert_allclose(u[(t >= 6) & (t < 7)], -A)
    # integral = A*(3-2+1-1)*T/7 = A*T/7 ; integral of u^2 = A^2 T
    assert_allclose(u.sum() / FS, A * T / 7.0, rtol=1e-9)
    assert_allclose((u**2).sum() / FS, A**2 * T, rtol=1e-9)
    # a 3211 of a different length scales its unit
    assert mv.signal_3211(3 * 3.5 / 7 - 0.01, A, 3.5) == pytest.approx(A)  # unit 0.5 s
    assert mv.signal_3211(3 * 3.5 / 7 + 0.01, A, 3.5) == pytest.approx(-A)


def test_scalar_in_scalar_out_and_shape_kept():
    assert isinstance(mv.chirp(0.3, 0.1, 10.0), float)
    t = np.zeros((3, 4))
    assert mv.signal_3211(t, 0.1, 7.0).shape == (3, 4)


def test_linear_chirp_instantaneous_frequency():
    T, f0, f1 = 20.0, 0.2, 4.0
    for tq in (1.0, 7.5, 13.0, 19.0):
        # phase derivative by central difference / 2 pi equals f0 + (f1 - f0) t / T
        h = 1e-5
        dphi = (mv.chirp_phase_rad(tq + h, T, f0, f1) - mv.chirp_phase_rad(tq - h, T, f0, f1)) / (2 * h)
        assert_allclose(dphi / (2 * np.pi), f0 + (f1 - f0) * tq / T, rtol=1e-6)
        assert_allclose(mv.chirp_frequency_hz(tq, T, f0, f1), f0 + (f1 - f0) * tq / T)
    # total phase = 2 pi (f0 T + (f1 - f0) T / 2): number of cycles = mean frequency * T
    assert_allclose(mv.chirp_phase_rad(T, T, f0, f1) / (2 * np.pi), 0.5 * (f0 + f1) * T)


def test_log_chirp_frequency_and_zero_crossings():
    T, f0, f1 = 30.0, 0.1, 5.0
    t = _grid(T, fs=5000.0)
    u = mv.chirp(t, 1.0, T, f0, f1, sweep="log")
    # Zero crossings: half a period apart, period from the instantaneous frequency
    # f(t) = f0 (f1/f0)^(t/T).
    s = np.signbit(u)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    tz = t[idx]
    mid = 0.5 * (tz[1:] + tz[:-1])
    half_period = np.diff(tz)
    expected = 0.5 / (f0 * (f1 / f0) ** (mid / T))
    sel = mid > 2.0  # skip the first slow half-cycles where the frequency changes a lot within one
    assert_allclose(half_period[sel], expected[sel], rtol=0.02)


def test_chirp_amplitude_and_taper():
    T = 10.0
    t = _grid(T)
    u = mv.chirp(t, 0.25, T, 0.5, 3.0, taper_s=1.0)
    assert np.max(np.abs(u)) <= 0.25 + 1e-12
    assert np.max(np.abs(u)) > 0.24
    assert abs(u[0]) < 1e-12 and abs(u[-1]) < 1e-3  # faded to zero at both ends
    assert mv.chirp(T + 0.1, 0.25, T) == 0.0


def test_multisine_spectrum_lines_and_crest_factor():
    T, fs = 20.0, 50.0
    rng = np.random.default_rng(7)
    d = mv.design_multisine(T, rng, f_min_hz=0.2, f_max_hz=4.0, n_trials=1)
    k = np.round(d.frequencies_hz * T).astype(int)
    assert k[0] == 4 and k[-1] == 80 and np.all(np.diff(k) == 1)
    t = np.arange(int(T * fs)) / fs
    u = mv.multisine(t, 0.1, d)
    # One period sampled: the DFT is non-zero exactly at the lines, all of equal
    # magnitude amplitude/peak * N/2.
    U = np.abs(np.fft.rfft(u))
    n = len(u)
    line = 0.1 / d.peak * n / 2
    assert_allclose(U[k], line, rtol=1e-9)
    off = np.setdiff1d(np.arange(len(U)), k)
    assert np.max(U[off]) < 1e-9 * line
    # crest factor = peak / rms, rms = sqrt(n_lines / 2) for unit lines
    rms = np.sqrt(np.mean(u**2))
    assert_allclose(rms, 0.1 / d.peak * np.sqrt(len(k) / 2), rtol=1e-9)
    assert_allclose(d.crest_factor, d.peak / np.sqrt(len(k) / 2))
    # the amplitude is the peak: the 50 Hz samples stay within it, and reach near it
    assert np.max(np.abs(u)) <= 0.1 * (1 + 1e-6)
    assert np.max(np.abs(u)) > 0.09


def test_multisine_crest_factor_selection_and_determinism():
    T = 30.0
    d1 = mv.design_multisine(T, np.random.default_rng(3), n_trials=1)
    d16 = mv.design_multisine(T, np.random.default_rng(3), n_trials=16)
    # the first draw of the 16 is the single draw; the best of 16 is no worse
    assert d16.crest_factor <= d1.crest_factor
    # random phases give crest factors well above a sine's sqrt(2) and below ~4.5
    assert np.sqrt(2) < d16.crest_factor < 4.5
    again = mv.design_multisine(T, np.random.default_rng(3), n_trials=16)
    assert_allclose(again.phases_rad, d16.phases_rad)
    other = mv.design_multisine(T, np.random.default_rng(4), n_trials=16)
    assert not np.allclose(other.phases_rad, d16.phases_rad)


def test_multisine_needs_generator():
    with pytest.raises(HeliSitlError):
        mv.design_multisine(10.0, 42)
    with pytest.raises(HeliSitlError):
        mv.make("multisine:roll")


def test_make_and_parse_spec():
    assert mv.parse_spec("3211:yaw") == ("3211", "yaw")
    assert mv.parse_spec("multisine:collective") == ("multisine", "heave")
    assert mv.parse_spec("doublet") == ("doublet", "roll")
    with pytest.raises(HeliSitlError, match="unknown manoeuvre"):
        mv.parse_spec("sawtooth:roll")
    with pytest.raises(HeliSitlError, match="unknown axis"):
        mv.parse_spec("3211:sideways")
    ex = mv.make("3211:pitch", amplitude=0.1, duration_s=7.0, start_s=5.0)
    assert ex.end_s == 12.0
    assert ex(4.9) == {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, "heave": 0.0}
    assert ex(5.5)["pitch"] == pytest.approx(0.1)
    assert ex(8.5)["pitch"] == pytest.approx(-0.1)
    assert ex(12.0)["pitch"] == 0.0
    ms = mv.make("multisine:heave", duration_s=20.0, start_s=1.0, rng=np.random.default_rng(0))
    t = 1.0 + np.arange(1000) / 50.0
    assert np.max(np.abs(ms.value(t))) <= mv.DEFAULT_AMPLITUDE["heave"] * (1 + 1e-6)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_bad_amplitude_rejected(bad):
    with pytest.raises(HeliSitlError):
        mv.doublet(0.0, bad, 1.0)


def test_bad_duration_rejected():
    with pytest.raises(HeliSitlError):
        mv.signal_3211(0.0, 0.1, 0.0)
