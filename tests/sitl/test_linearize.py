"""Linearisation of the nonlinear model against the paper's analytic SISO forms."""

import numpy as np
import pytest

from sitl import analytic
from sitl.linearize import siso_transfer_functions, transfer_function
from sitl.params import load_params


def quasi(p):
    return p.with_values({"effects.flybar.model": "quasi_steady"})


PERTURBED = [
    {},
    {"body.I_xx_kg_m2": 0.137 * 1.3, "body.I_yy_kg_m2": 0.221 * 0.7, "body.I_zz_kg_m2": 0.0323 * 1.3,
     "effects.tail_gyro.K_g_Nms_per_rad": 0.28, "hub.alpha3": 0.39, "flybar.alpha2": 2.1,
     "effects.collective_compliance.K5_per_s": 36.0, "effects.collective_compliance.K6_per_s2": 4032.0,
     "inflow.descent_correction_kappa": 0.9},
    {"flybar.alpha1": 0.5, "stands.heave_hub_height_m": 0.5},
]


@pytest.mark.parametrize("updates", PERTURBED)
def test_roll_pitch_match_eq30(updates):
    p = quasi(load_params().with_values(updates))
    for axis in ("roll", "pitch"):
        tf = transfer_function(p, axis)
        ref = analytic.roll_pitch_eq30(p, axis)
        # K / (s (s + a)) = K / (s^2 + a s + 0)
        assert len(tf["den"]) == 3 and len(tf["num"]) == 1
        np.testing.assert_allclose(tf["den"][:2], [1.0, ref["a"]], rtol=0.02)
        assert abs(tf["den"][2]) < 1e-6
        np.testing.assert_allclose(tf["num"][0], ref["K"], rtol=0.02)


@pytest.mark.parametrize("updates", PERTURBED)
def test_yaw_matches_section_4_2(updates):
    p = load_params().with_values(updates)
    tf = transfer_function(p, "yaw")
    ref = analytic.yaw(p)
    np.testing.assert_allclose(tf["num"], [ref["K"]], rtol=0.02)
    np.testing.assert_allclose(tf["den"][:2], [1.0, ref["a"]], rtol=0.02)


@pytest.mark.parametrize("updates", PERTURBED)
def test_heave_matches_section_4_3(updates):
    p = load_params().with_values(updates)
    tf = transfer_function(p, "heave")
    ref = analytic.heave(p)
    den = np.polymul([1, ref["K1"], ref["K2"]], [1, ref["K5"], ref["K6"]])
    np.testing.assert_allclose(tf["den"], den, rtol=0.02)
    np.testing.assert_allclose(tf["num"], [ref["K3K4"]], rtol=0.02)


def test_heave_K3_reduces_to_paper_formula_without_inflow_feedback():
    # With the induced velocity frozen (v_i -> infinitely stiff: c -> inf), dT/dtheta is
    # the paper's K3 = n a c rho pi R^3 Omega^2 B^3 / (6 m); at hover the momentum
    # feedback reduces it by 2c / (2c + k2).
    p = load_params().with_values({"effects.ground_effect.enabled": False})
    ref = analytic.heave(p)
    from sitl.params import derived
    d = derived(p)
    c = 2 * 1.2 * d["disc_area_m2"] * ref["v_h_m_s"]
    k2 = d["k_T_N"] * 0.97**2 / 2 / d["tip_speed_m_s"]
    assert ref["K3_per_deg"] == pytest.approx(d["K3_m_s2_per_deg"] * 2 * c / (2 * c + k2), rel=1e-9)


def test_default_parameters_reproduce_paper_identified_values():
    p = load_params()
    r = siso_transfer_functions(p)
    yaw = r["yaw"]
    assert yaw["simplified"]["a"] == pytest.approx(12.3, rel=0.05)
    assert yaw["gain"] == pytest.approx(30.1, rel=0.05)
    (b1, c1), (b2, c2) = [f[1:] for f in r["heave"]["factors"]]
    assert b1 == pytest.approx(0.886, rel=0.05)   # K1, Table 2
    assert c1 == pytest.approx(1.12, rel=0.05)    # K2
    assert b2 == pytest.approx(27.7, rel=0.05)    # K5
    assert c2 == pytest.approx(5760, rel=0.05)    # K6
    # roll and pitch: the model's own poles (docs/model.md); Table 2's 9.65 and 3.80 came from averaging two
    # inertia estimates that the model cannot reproduce together (the paper's identified inertias violate the
    # triangle inequality), so the roll pole misses it by 29 % and the pitch pole by 12 %, as documented
    assert r["roll"]["simplified"]["a"] == pytest.approx(6.84, rel=0.005)
    assert r["pitch"]["simplified"]["a"] == pytest.approx(4.24, rel=0.005)
    assert r["roll"]["input"] == "delta_phi" and r["yaw"]["input"] == "M_dpsi"
    assert r["heave"]["output_unit"] == "m"


def test_heave_gain_finding_is_what_the_docs_say():
    # docs/model.md: with delta_o the blade pitch at rest (K4 = K6) the model's K3K4 is
    # ~1.9e4, not Table 2's 4.42e5; the paper's own K3 (eq. 31) gives 4.6e4.
    r = transfer_function(load_params(), "heave")
    assert 1.5e4 < r["gain"] < 2.5e4


def test_first_harmonic_flybar_adds_the_lag_poles():
    p = load_params().with_values({"effects.flybar.model": "first_harmonic"})
    tf = transfer_function(p, "roll")
    assert len(tf["den"]) == 5
    D = 24.28  # flybar damping P1 alpha2 / Omega
    reals = sorted(-pr for pr, pi in tf["poles"] if abs(pr) > 1e-6)
    # the lag pole pair sits near -D/2 (the 82 ms lag); the body pole moves from 6.84
    assert any(abs(r_ - D / 2) < 0.3 * D / 2 for r_ in reals)
