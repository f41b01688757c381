"""sysid.graybox: multiple-shooting fit of the nonlinear model to free-flight tlogs made by the vehicle."""

import pytest

from experiments.stands import fly_coupled
from sitl.params import load_params
from sysid.arx import IdentificationError
from sysid.graybox import GrayBoxFit

I_XX, I_YY = "body.I_xx_kg_m2", "body.I_yy_kg_m2"


def _base():
    return load_params().with_values({"effects.flybar.model": "quasi_steady"})


@pytest.fixture(scope="module")
def free_flight(tmp_path_factory):
    """A free flight (virtual pilot, both cyclics excited) of a helicopter whose inertias are
    moved away from the defaults; the fit starts from the defaults."""
    truth = _base().with_values({I_XX: 0.137 * 1.2, I_YY: 0.221 * 0.8})
    path = tmp_path_factory.mktemp("graybox") / "free.tlog"
    _, t0, t1 = fly_coupled(path, truth, duration_s=40.0, seed=1)
    return path, truth, (t0, t1)


def test_fit_covers_the_truth_with_95_percent_intervals(free_flight):
    path, truth, window = free_flight
    g = GrayBoxFit(names=(I_XX, I_YY), params=_base(), window_s=window).fit(path)
    for n in (I_XX, I_YY):
        lo, hi = g.ci95_[n]
        assert lo < truth[n] < hi, (n, g.values_[n], g.ci95_[n], truth[n])
        assert (hi - lo) / 2 < 0.25 * truth[n]  # informative: half-width under 25 %
    assert g.residual_rms_deg_ <= 1.2 * 2.0
    assert g.n_segments_ >= 30


def test_noise_free_flight_is_recovered(tmp_path):
    quiet = {"sensors.attitude_noise_deg": 1e-9, "sensors.position_noise_m": 1e-9}
    truth = _base().with_values({I_XX: 0.137 * 0.8, **quiet})
    path = tmp_path / "quiet.tlog"
    _, t0, t1 = fly_coupled(path, truth, duration_s=8.0, seed=2)
    g = GrayBoxFit(names=(I_XX,), params=_base().with_values(quiet), window_s=(t0, t1), max_segments=6,
                   attitude_noise_deg=0.01).fit(path)
    assert g.values_[I_XX] == pytest.approx(truth[I_XX], rel=0.01)


def test_too_short_and_missing_params(free_flight):
    path, truth, (t0, t1) = free_flight
    with pytest.raises(IdentificationError, match="too short"):
        GrayBoxFit(params=_base(), window_s=(t0, t0 + 1.0)).fit(path)
    with pytest.raises(IdentificationError, match="params"):
        GrayBoxFit().fit(path)


@pytest.mark.extended  # a blade-fidelity stand flight and a multiple-shooting fit (~17 s)
def test_blade_roll_stand_lagged_flybar_model_recovers_the_inertia(stand_log):
    """The finding of docs/identification.md: on `blade` data the paper's structure is 43 % off in
    I_xx; the gray-box fit with the first-harmonic (lagged) flybar model, started 30 % low,
    recovers it, while the same fit with the quasi-steady flybar cannot."""
    path, truth = stand_log("roll_blade", "roll", {}, duration_s=120.0, fidelity="blade", flybar="first_harmonic")
    start = {I_XX: truth[I_XX] * 0.7}
    g = GrayBoxFit(names=(I_XX,), params=truth.with_values(start), stand="roll", window_s=(0.6, 121)).fit(path)
    lo, hi = g.ci95_[I_XX]
    assert lo < truth[I_XX] < hi
    assert g.values_[I_XX] == pytest.approx(truth[I_XX], rel=0.05)
    qs = truth.with_values({"effects.flybar.model": "quasi_steady", **start})
    g2 = GrayBoxFit(names=(I_XX,), params=qs, stand="roll", window_s=(0.6, 121)).fit(path)
    assert abs(g2.values_[I_XX] / truth[I_XX] - 1) > 0.15
