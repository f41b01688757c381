"""sysid.physical: eq. (29)-(30) coefficients, inertia estimates, yaw mapping."""

import math

import numpy as np
import pytest

from sitl.params import load_params
from sysid import physical


def test_paper_formula_equals_sitls_analytic_and_the_hand_calculation():
    p = load_params()
    a = physical.moment_coefficients(p, "roll")
    b = physical._paper_moment_coefficients(p, "roll")
    assert a["M_delta_Nm_per_m"] == pytest.approx(b["M_delta_Nm_per_m"], rel=1e-12)
    assert a["M_rate_Nms_per_rad"] == pytest.approx(b["M_rate_Nms_per_rad"], rel=1e-12)
    # shared NOTES: eq. (30) gives a roll pole of 6.84 rad/s with I_xx = 0.137, pitch 4.24 with I_yy = 0.221
    assert a["M_rate_Nms_per_rad"] / 0.137 == pytest.approx(6.84, abs=0.01)
    assert a["M_rate_Nms_per_rad"] / 0.221 == pytest.approx(4.24, abs=0.01)
    # no flybar: the roll pole is 2.12 rad/s
    nofb = physical._paper_moment_coefficients(p.with_values({"effects.flybar.enabled": False}), "roll")
    assert nofb["M_rate_Nms_per_rad"] / 0.137 == pytest.approx(2.12, abs=0.01)


def test_inertia_estimators_agree_on_consistent_coefficients():
    md, mr, I = 170.0, 0.937, 0.15  # noqa: E741 - the inertia, named as in the equations
    cov = np.diag([25.0, 0.01])
    est = physical.inertia_from_integrator_pole(md / I, mr / I, cov, md, mr)
    for key in ("from_gain", "from_pole", "joint"):
        assert est[key] == pytest.approx(I, rel=1e-12)
    assert est["chi2"] == pytest.approx(0.0, abs=1e-20)
    # the joint estimate's variance is below either single one
    assert est["joint_std"] < min(est["from_gain_std"], est["from_pole_std"])


def test_yaw_parameters_and_their_std():
    out = physical.yaw_parameters(30.96, 12.38, np.diag([1.0, 0.25]))
    assert out["I_zz"] == pytest.approx(1 / 30.96)
    assert out["K_g"] == pytest.approx(12.38 / 30.96)
    assert out["I_zz_std"] == pytest.approx(1 / 30.96**2, rel=1e-9)
    assert out["K_g_std"] == pytest.approx(math.hypot(12.38 / 30.96**2, 0.5 / 30.96), rel=1e-9)


def test_truth_oracle_matches_the_papers_arithmetic():
    p = load_params()
    y = physical.truth(p, "yaw")
    assert y["K"] == pytest.approx(30.96, abs=0.01) and y["a"] == pytest.approx(12.38, abs=0.01)
    assert physical.m_dpsi_nm_per_deg(p) == 0.0474
