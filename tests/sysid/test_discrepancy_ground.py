"""The flight's ground height: its estimate, its standard error, and its share of a named effect's sigma.

The shipped model has the ground effect on, so the ground height the readings are shifted by is the hub height
of every horizon; docs/discrepancy.md, "The ground height"."""

import math

import numpy as np
import pytest

from experiments.discrepancy_cases import make_case, power_spec
from sysid import discrepancy as D
from sysid.discrepancy.candidates import candidates
from sysid.discrepancy.data import FlightData
from sysid.discrepancy.options import Options
from sysid.discrepancy.replay import GROUND_WINDOW_FRAMES, ground_height
from sysid.discrepancy.results import Evaluation
from sysid.discrepancy.workflow import refine_on_long_horizons, refit_candidate


def _flight(n_rest: int, z_m: np.ndarray, rest_by: str = "armed") -> FlightData:
    n = z_m.size
    sticks = np.zeros((n, 4))
    sticks[:, 2] = 0.6
    armed = np.ones(n, bool)
    if rest_by == "armed":
        armed[:n_rest] = False
    else:
        sticks[:n_rest, 2] = 0.1
    pos = np.zeros((n, 3))
    pos[:, 2] = z_m
    return FlightData(np.arange(n) * 0.02, sticks, pos, np.zeros((n, 3)), armed)


@pytest.mark.parametrize("rest_by", ["armed", "collective"])
def test_the_ground_is_the_median_of_the_resting_run_with_its_standard_error(rest_by):
    """Hand calculation: 80 resting frames at z = -0.12 m with 10 mm of noise, then a climb. The ground is their
    median (not the first 20 frames', as before) and its standard error 1.2533 x 10 mm / sqrt(80)."""
    rng = np.random.default_rng(3)
    z = np.concatenate([-0.12 + 0.01 * rng.standard_normal(80), np.linspace(-0.12, -1.0, 120)])
    g, s = ground_height(_flight(80, z, rest_by), z, 0.01)
    assert g == pytest.approx(float(np.median(z[:80])), abs=1e-12)
    assert s == pytest.approx(1.2533 * 0.01 / math.sqrt(80), rel=1e-9)


def test_the_resting_run_ends_at_a_lift_off_below_the_collective_threshold():
    """A gusty 12 m/s wind: the helicopter lifts off at frame 14 with its collective stick still at 0.16, and by
    frame 28, where the stick passes 0.2, it is 20 mm up (the detection-power grid's gusty wind at 2x). The run
    stops where the 13-frame smoothed height has risen by 3 x 10 mm / sqrt(13) over the first 13 frames' median,
    so the ground is the skids' level, not 20 frames of the climb."""
    rng = np.random.default_rng(5)
    truth = np.concatenate([np.full(14, -0.12), np.linspace(-0.12, -0.14, 14), np.linspace(-0.14, -0.6, 172)])
    z = truth + 0.01 * rng.standard_normal(truth.size)
    g, s = ground_height(_flight(28, z, "collective"), z, 0.01)
    k = np.ones(GROUND_WINDOW_FRAMES) / GROUND_WINDOW_FRAMES
    pad = np.pad(z[:28], (GROUND_WINDOW_FRAMES // 2, GROUND_WINDOW_FRAMES // 2), mode="edge")
    risen = np.median(z[:13]) - np.convolve(pad, k, mode="valid") > 3 * 0.01 / math.sqrt(13)
    n = int(np.argmax(risen))
    assert 14 <= n < 28
    assert g == pytest.approx(float(np.median(z[:n])), abs=1e-12)
    assert s == pytest.approx(1.2533 * 0.01 / math.sqrt(n), rel=1e-9)
    assert abs(g - (-0.12)) < abs(float(np.median(z[:28])) - (-0.12))


def test_a_log_that_starts_in_the_air_takes_the_lowest_smoothed_point():
    """No resting run (4 frames at rest, fewer than 5): the lowest point (largest z, down) of the height smoothed
    over 13 frames, and the standard error of one 13-frame mean."""
    z = -0.5 - 0.3 * np.sin(np.linspace(0.0, 3.0, 300))
    z[:4] = -0.5
    g, s = ground_height(_flight(4, z), z, 0.0127)
    k = np.ones(GROUND_WINDOW_FRAMES) / GROUND_WINDOW_FRAMES
    pad = np.pad(z, (GROUND_WINDOW_FRAMES // 2, GROUND_WINDOW_FRAMES // 2), mode="edge")
    assert g == pytest.approx(float(np.max(np.convolve(pad, k, mode="valid"))), abs=1e-12)
    assert s == pytest.approx(0.0127 / math.sqrt(13), rel=1e-9)


def test_the_ground_term_is_the_named_effect_s_response_to_the_ground_height():
    """A servo delay of 40 ms on the designed tour (detection-power grid, 1x, seed 5002). The flight starts in the
    air, so its ground comes from the lowest smoothed point, 6.5 mm off the simulator's. Oracles: the truth (with the
    simulator's ground, the 4 s refit is closer to the 40 ms and within 2 of its own sigma) and linearity (the
    change for the true ground error is the change for one standard error, scaled)."""
    data, model, truth = make_case(power_spec("servo_delay", 1.0, 5002, "designed"))
    cand = next(c for c in candidates(model) if c.label == "servo_delay (axes=all)")
    key = "effects.servo_delay.tau_s"
    named = model.with_values({"effects.servo_delay.enabled": True, key: truth[key]})
    ev = Evaluation(cand, significant=True, theta=np.array([truth[key]]), std=np.array([1e-3]), params=named,
                    horizon_s=1.0)
    opt = Options()
    fit = refine_on_long_horizons(data, model, ev, opt)
    assert fit is not None and fit.horizon_s == 4.0
    prep = D.prepare(data, model, opt)
    err_m = float(np.median(prep.Ymeas[:, 2] - data.meta["truth_state"][:, 2]))   # the estimate's own error
    assert fit.ground_std_m == pytest.approx(prep.ground_std_m)
    assert fit.ground_std_m == pytest.approx(0.0127 / 13 ** 0.5)   # no resting run: one 13-frame mean
    assert 1e-3 < abs(err_m) < 3 * fit.ground_std_m

    moved = refit_candidate(data, model, fit.params, cand, fit.horizon_s, opt, None, fit.ground_std_m)
    assert fit.std_ground[0] == pytest.approx(abs(moved.theta[0] - fit.theta[0]), rel=1e-6)
    assert fit.std[0] == pytest.approx(math.hypot(fit.std_fit[0], fit.std_ground[0]), rel=1e-9)
    assert fit.std_ground[0] > fit.std_fit[0]   # on this flight the ground outweighs the residuals' sigma

    true_ground = refit_candidate(data, model, fit.params, cand, fit.horizon_s, opt, None, err_m)
    assert abs(true_ground.theta[0] - truth[key]) < 0.5 * abs(fit.theta[0] - truth[key])
    assert abs(true_ground.theta[0] - truth[key]) < 2 * fit.std_fit[0]
    predicted = fit.theta[0] + err_m / fit.ground_std_m * (moved.theta[0] - fit.theta[0])
    assert abs(true_ground.theta[0] - predicted) < 0.3 * abs(true_ground.theta[0] - fit.theta[0])
    assert abs(fit.theta[0] - truth[key]) < 2 * fit.std[0]   # covered once the ground is in the sigma
