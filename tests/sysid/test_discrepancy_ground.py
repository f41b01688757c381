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
from sysid.discrepancy.replay import GROUND_WINDOW_FRAMES, TAKEOFF_STICK_FRACTION, TAKEOFF_STICK_RISE, ground_height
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


def test_a_log_that_starts_on_the_skids_with_the_collective_coming_up_rests_until_lift_off():
    """Hand calculation: the virtual pilot's take-off. Armed from the first frame, the collective stick ramps from
    0.203 by 0.0045 a frame (above 0.2 from the start), the skids stay down for 40 frames, then the helicopter
    climbs and hovers with the stick at 0.45. The log starts at its lowest point, so the resting run goes up to
    the lift-off: the median of those frames, 1.2533 x 12.7 mm / sqrt(n), not the lowest 13-frame mean."""
    rng = np.random.default_rng(11)
    n_lift = 40
    truth = np.concatenate([np.full(n_lift, -0.12), np.linspace(-0.12, -0.6, 60), np.full(400, -0.6)])
    z = truth + 0.0127 * rng.standard_normal(truth.size)
    sticks = np.zeros((truth.size, 4))
    sticks[:, 2] = np.minimum(0.203 + 0.0045 * np.arange(truth.size), 0.45)
    data = FlightData(np.arange(truth.size) * 0.02, sticks, np.c_[np.zeros((truth.size, 2)), z],
                      np.zeros((truth.size, 3)), np.ones(truth.size, bool))
    g, s = ground_height(data, z, 0.0127)
    k = np.ones(GROUND_WINDOW_FRAMES) / GROUND_WINDOW_FRAMES
    pad = np.pad(z[:n_lift + 20], (GROUND_WINDOW_FRAMES // 2, GROUND_WINDOW_FRAMES // 2), mode="edge")
    risen = np.median(z[:13]) - np.convolve(pad, k, mode="valid") > 3 * 0.0127 / math.sqrt(13)
    n = int(np.argmax(risen))        # the first frame the smoothed height has risen (the stick is below 0.45)
    assert n_lift - 3 <= n <= n_lift + 7
    assert g == pytest.approx(float(np.median(z[:n])), abs=1e-12)
    assert s == pytest.approx(1.2533 * 0.0127 / math.sqrt(n), rel=1e-9)


def test_a_log_that_starts_hovering_at_its_lowest_point_is_not_taken_for_a_rest():
    """The guard of the rule above: a log that starts in a hover (stick at the flight's median) at its lowest
    height and then climbs is not at rest; its ground is the lowest 13-frame mean, as for a log that starts in
    the air."""
    rng = np.random.default_rng(12)
    z = np.concatenate([np.full(100, -0.5), np.linspace(-0.5, -1.5, 200)]) + 0.0127 * rng.standard_normal(300)
    sticks = np.zeros((300, 4))
    sticks[:, 2] = 0.45
    sticks[100:, 2] = 0.47
    data = FlightData(np.arange(300) * 0.02, sticks, np.c_[np.zeros((300, 2)), z], np.zeros((300, 3)),
                      np.ones(300, bool))
    g, s = ground_height(data, z, 0.0127)
    k = np.ones(GROUND_WINDOW_FRAMES) / GROUND_WINDOW_FRAMES
    pad = np.pad(z, (GROUND_WINDOW_FRAMES // 2, GROUND_WINDOW_FRAMES // 2), mode="edge")
    assert g == pytest.approx(float(np.max(np.convolve(pad, k, mode="valid"))), abs=1e-12)
    assert s == pytest.approx(0.0127 / math.sqrt(13), rel=1e-9)


def test_the_ground_term_is_the_named_effect_s_response_to_the_ground_height():
    """A servo delay of 40 ms on the designed tour (detection-power grid, 1x, seed 5002). The skids rest while
    the collective comes up, so the ground is the median of the resting run, which ends before the lift-off (the
    simulator's true state says where that is). Oracles: the hand-calculated standard error, the delta method's
    linearity (the ground moved by two standard errors changes the fit twice as much as one), the truth (with
    the simulator's ground the 4 s refit is within 2 of its own sigma of the 40 ms), and coverage once the
    ground term is in the sigma."""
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
    z_true = data.meta["truth_state"][:, 2]
    lift = int(np.argmax(z_true < z_true[0] - 1e-4))                  # the simulator's lift-off frame
    n_rest = round((1.2533 * 0.0127 / prep.ground_std_m) ** 2)
    assert prep.ground_std_m == pytest.approx(1.2533 * 0.0127 / math.sqrt(n_rest), rel=1e-9)
    col = data.sticks[:, 2]
    n_up = int(np.argmax(col >= TAKEOFF_STICK_FRACTION * np.median(col)))   # the stick near the hover's
    assert col[0] >= 0.2 and col[n_up - 1] - col[0] >= TAKEOFF_STICK_RISE     # the take-off rule, not the 0.2 one
    assert n_rest <= n_up and n_rest <= lift + GROUND_WINDOW_FRAMES // 2 + 1   # never past the lift-off
    assert n_rest >= 20
    err_m = float(np.median(prep.Ymeas[:, 2] - z_true))               # the estimate's own error
    assert abs(err_m) < 3 * prep.ground_std_m
    assert fit.ground_std_m == pytest.approx(prep.ground_std_m)

    moved = refit_candidate(data, model, fit.params, cand, fit.horizon_s, opt, None, fit.ground_std_m)
    assert fit.std_ground[0] == pytest.approx(abs(moved.theta[0] - fit.theta[0]), rel=1e-6)
    assert fit.std[0] == pytest.approx(math.hypot(fit.std_fit[0], fit.std_ground[0]), rel=1e-9)
    twice = refit_candidate(data, model, fit.params, cand, fit.horizon_s, opt, None, 2 * fit.ground_std_m)
    assert twice.theta[0] - fit.theta[0] == pytest.approx(2 * (moved.theta[0] - fit.theta[0]), rel=0.3)

    true_ground = refit_candidate(data, model, fit.params, cand, fit.horizon_s, opt, None, err_m)
    assert abs(true_ground.theta[0] - truth[key]) < 2 * fit.std_fit[0]
    assert abs(fit.theta[0] - truth[key]) < 2 * fit.std[0]   # covered once the ground is in the sigma
