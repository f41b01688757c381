"""The workflow's own-thread computations split over its executor by horizons (sysid.discrepancy.replay.split_parts):
the oracle is the same computation in one piece, which every split must reproduce (every horizon is replayed,
linearised and fitted on its own): the replays bit for bit, the finite-difference linearisations to 1e-9."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from experiments.discrepancy_cases import make_case, power_spec
from sitl.params import kernel_vector
from sysid import discrepancy as D
from sysid.discrepancy.fit import fit_candidate
from sysid.discrepancy.replay import SPLIT_MIN_HORIZONS, fit_initial_states, linearize_all, simulate


@pytest.fixture(scope="module")
def first_pass():
    data, model, truth = make_case(power_spec("tail_gyro", 1.0, 5000, "designed"))
    prep = D.prepare(data, model)
    return data, model, prep, D.replay(prep, model)


def test_replays_and_linearisations_split_over_the_executor_are_those_in_one_piece(first_pass):
    _, model, prep, base = first_pass
    kp = kernel_vector(model)
    idx = np.flatnonzero(base.ok)[:23]
    assert idx.size >= SPLIT_MIN_HORIZONS
    with ThreadPoolExecutor(2) as ex:
        for a, b in zip(simulate(prep, kp, base.X0[idx], idx), simulate(prep, kp, base.X0[idx], idx, ex), strict=True):
            np.testing.assert_array_equal(a, b)
        # the linearisations are one-sided differences with steps of 1e-5 to 1e-6: they amplify a last-bit
        # difference of the state (the kernels' small matrix products go through BLAS, which two threads calling
        # at once need not round alike: seen once in a loaded CI run, 12 of 162,288 entries off by 1.1e-11) by
        # up to 1e6, so they and the fits built on them agree to 1e-9 relative, not to the bit
        for a, b in zip(linearize_all(prep, kp, base.X0[idx], idx), linearize_all(prep, kp, base.X0[idx], idx,
                                                                                   executor=ex), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
        X0 = base.X0[idx] + 1e-3
        for a, b in zip(fit_initial_states(prep, kp, X0.copy(), base.Sx[idx], 3, idx),
                        fit_initial_states(prep, kp, X0.copy(), base.Sx[idx], 3, idx, ex), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


def test_a_candidate_fit_the_comparison_and_the_report_split_over_the_executor_are_those_in_one_piece(first_pass):
    """The named effect's refit (fit_candidate from the workflow's thread), its before/after comparison and the
    excitation report: the same values with the executor as without it."""
    _, model, prep, base = first_pass
    cand = next(c for c in D.candidates(model) if c.name == "tail_gyro")
    serial = fit_candidate(prep, base, cand)
    with ThreadPoolExecutor(2) as ex:
        split = fit_candidate(prep, base, cand, executor=ex)
        np.testing.assert_array_equal(serial.theta, split.theta)
        np.testing.assert_array_equal(serial.std, split.std)
        named = D.params_for(model, cand, serial.theta)
        a, b = D.compare_models(prep, base, named), D.compare_models(prep, base, named, ex)
        assert a.channels == b.channels
        ra, rb = D.excitation_report(prep, base, model), D.excitation_report(prep, base, model, ex)
    assert [e.to_dict() for e in ra.effects] == [e.to_dict() for e in rb.effects]
    assert abs(serial.theta[0] - 0.4) < 3 * serial.std[0]   # the hidden K_g, found (the fit is a fit)
