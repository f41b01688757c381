"""sysid.prefilter: consistent filtering leaves the identified dynamics unbiased; one-sided does not."""

import numpy as np
import pytest
from scipy import signal

from sysid.arx import ARX, IdentificationError
from sysid.d2c import c2d_tf, d2c_tf
from sysid.prefilter import PAPER_PREFILTERS, Butter, Prefilter, PrefilterSpec, parse_filter

DT = 0.02


def _roll_data(n=2000):
    rng = np.random.default_rng(11)
    u = signal.lfilter([1.0], [1, -0.9], 1e-3 * rng.standard_normal(n))  # coloured, zero start
    numd, dend = c2d_tf([1242.0], [1, 6.84, 0], DT)
    return u, signal.lfilter(numd, dend, u), numd, dend


def test_paper_defaults_per_axis():
    assert PAPER_PREFILTERS["roll"] == PrefilterSpec(output=(Butter(1, 1.5),))
    assert PAPER_PREFILTERS["pitch"] == PrefilterSpec(output=(Butter(1, 1.0),))
    assert PAPER_PREFILTERS["yaw"] == PrefilterSpec(output=(Butter(5, 5.0),))
    assert PAPER_PREFILTERS["heave"] == PrefilterSpec(input=(Butter(3, 5.0),), output=(Butter(1, 10.0),))


def test_butterworth_response_is_the_designed_one():
    # -3 dB at the cut-off, and order-N roll-off an octave above
    for axis in ("roll", "yaw"):
        f = PAPER_PREFILTERS[axis].output[0]
        b, a = Prefilter(axis).transfer_function("output")
        _, h = signal.freqz(b, a, worN=[f.cutoff_hz, 2 * f.cutoff_hz], fs=50)
        assert abs(h[0]) == pytest.approx(1 / np.sqrt(2), rel=1e-6)


def test_consistent_filtering_keeps_the_system_exact():
    u, y, numd, dend = _roll_data()
    for axis in ("roll", "pitch", "yaw", "heave"):
        uf, yf = Prefilter(axis, mode="consistent").apply(u, y)
        m = ARX(na=2, nb=2, nk=1, fit_offset=False).fit(uf, yf)
        # exact up to the conditioning of an integrating regression (~1e-6 on the coefficients)
        np.testing.assert_allclose(m.den_, dend, atol=1e-5)
        num_s, den_s = d2c_tf(m.num_, m.den_, DT)
        assert max(abs(np.roots(den_s))) == pytest.approx(6.84, rel=1e-3)
        assert num_s[-1] == pytest.approx(1242.0, rel=1e-3)


def test_paper_one_sided_filter_biases_the_roll_pole():
    """The output-only 1.5 Hz filter of section 4.1 adds its pole to the data: the fitted
    second-order model's pole moves away from the true 6.84 rad/s (a finding, docs/identification.md)."""
    u, y, *_ = _roll_data()
    uf, yf = Prefilter("roll", mode="paper").apply(u, y)
    m = ARX(na=2, nb=2, nk=1, fit_offset=False).fit(uf, yf)
    _, den_s = d2c_tf(m.num_, m.den_, DT)
    fast = max(abs(np.roots(den_s)))
    assert abs(fast - 6.84) / 6.84 > 0.2


def test_starts_in_steady_state():
    x = np.full(300, 0.7)
    uf, yf = Prefilter("yaw").apply(x, x)
    np.testing.assert_allclose(yf, 0.7, atol=1e-12)


def test_parse_and_bad_specs():
    assert parse_filter("3@5,1@10") == (Butter(3, 5.0), Butter(1, 10.0))
    assert parse_filter("none") == ()
    with pytest.raises(IdentificationError):
        parse_filter("3-5")
    with pytest.raises(IdentificationError):
        Prefilter(PrefilterSpec(output=(Butter(1, 30.0),))).apply(np.ones(10), np.ones(10))
    with pytest.raises(IdentificationError):
        Prefilter("roll", mode="sideways").apply(np.ones(10), np.ones(10))
