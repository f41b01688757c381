"""From identified transfer-function coefficients to physical parameters.

All the analytic coefficient formulas the identification needs are kept in
this one module:

* roll and pitch, eqs. (29)-(30): ``Phi/delta_phi = (M_delta/I_xx) / (s (s + M_rate/I_xx))``
  with the control moment ``M_delta`` (N m per m of swashplate) and the rate
  damping ``M_rate`` (N m s/rad) given by the geometry and the alphas;
* yaw, section 4.2: ``Psi/M_dpsi = (1/I_zz) / (s (s + K_g/I_zz))`` with the input
  the tail moment ``M_dpsi = 0.0474 N m/deg * delta_psi``;
* heave, section 4.3: ``Z/delta_o = K3K4 / ((s^2 + K1 s + K2)(s^2 + K5 s + K6))``.

The roll/pitch coefficients come from :func:`sitl.analytic.roll_pitch_eq30`
when the flight model provides it, so the identification and the flight
model share one formula; otherwise the paper's eq. (29) is evaluated here
from :func:`sitl.params.derived` (:func:`_paper_moment_coefficients`, kept
as the fallback and tested equal to sitl's).

:func:`from_fit` turns a constrained fit of :mod:`sysid.identify` into the parameter file's names with their
std; for a heave fit on the height alone, :func:`heave_height_params` applies the compliance test and
gives the static gain :data:`STATIC_GAIN` that the height determines even without the compliance.
"""

from __future__ import annotations

import math

import numpy as np

from sysid.arx import IdentificationError
from sysid.structure import StructuredOE, delta_method

#: Parameter names (the parameter file's dotted names where the file has one).
NAMES = {
    "I_xx": "body.I_xx_kg_m2",
    "I_yy": "body.I_yy_kg_m2",
    "I_zz": "body.I_zz_kg_m2",
    "K_g": "effects.tail_gyro.K_g_Nms_per_rad",
    "K5": "effects.collective_compliance.K5_per_s",
    "K6": "effects.collective_compliance.K6_per_s2",
    # Not parameters of the file (derived from inflow, ground effect, eq. 20): the paper's names.
    "K1": "heave.K1_per_s",
    "K2": "heave.K2_per_s2",
    "K3K4": "heave.K3K4_m_per_s4_deg",
}


def _paper_moment_coefficients(params, axis: str) -> dict:
    """Eq. (29): ``M = M_delta * delta - M_rate * rate`` for roll (pitch: same form)."""
    from sitl.params import derived

    d = derived(params)
    P1, P2, P3 = d["P1_per_s2"], d["P2_per_m"], d["P3_N"]
    Om = d["Omega_rad_s"]
    a1, a2 = params["flybar.alpha1"], params["flybar.alpha2"]
    a3, a4 = params["hub.alpha3"], params["hub.alpha4"]
    L = {i: params[f"hub.L{i}_m"] for i in range(1, 10)}
    flybar_on = params.effect_enabled("flybar") if hasattr(params, "effect_enabled") else True
    m_delta = a3 * P3 * L[3] * L[8] / L[9]
    m_rate = a4 * P3 * L[1] * (L[2] + L[3]) / Om
    if flybar_on:
        m_delta += a1 * a3 / a2 * P2 * P3 * L[2] * L[4]
        m_rate += 2 * a3 * P3 * L[2] * L[4] * Om / (a2 * P1)
    return {"M_delta_Nm_per_m": m_delta, "M_rate_Nms_per_rad": m_rate, "source": "paper eq. (29)"}


def moment_coefficients(params, axis: str) -> dict:
    """``M_delta`` (N m/m) and ``M_rate`` (N m s/rad) of eq. (29) for ``axis`` in roll|pitch.

    Taken from :func:`sitl.analytic.roll_pitch_eq30` (the flight model's own
    oracle) when available, so the identification and the model share one
    formula; else evaluated here.
    """
    if axis not in ("roll", "pitch"):
        raise IdentificationError(f"moment coefficients exist for roll and pitch, not {axis!r}")
    try:
        from sitl.analytic import roll_pitch_eq30  # noqa: PLC0415
    except ImportError:
        return _paper_moment_coefficients(params, axis)
    c = roll_pitch_eq30(params, axis)
    return {"M_delta_Nm_per_m": c["M_delta_Nm_per_m"], "M_rate_Nms_per_rad": c["M_rate_Nms"],
            "source": "sitl.analytic.roll_pitch_eq30 (eq. 29-30)"}


#: Relative uncertainty of eq. (30)'s coefficients M_delta and M_rate as the parameter file gives them (the
#: quasi-steady flybar and averaged rotor behind eq. 29-30): on clean data flown over this very physics
#: (ArduPilot SYSTEMID chirps through the JSON interface, docs/identification.md) the gain-to-pole ratio
#: differs from eq. (30)'s by 0.6-0.8 %, while its statistical std is about 0.1 %.
EQ30_MODEL_REL = 0.02


def inertia_from_integrator_pole(K: float, a: float, cov, m_delta: float, m_rate: float,
                                 model_rel: float = EQ30_MODEL_REL) -> dict:
    """``I`` from ``K = M_delta/I`` and ``a = M_rate/I`` (eq. 30).

    Returns the estimate from the gain alone, from the pole alone, and the
    joint generalised-least-squares estimate ``x = 1/I`` minimising
    ``r^T C^-1 r`` with ``r = [K - M_delta x, a - M_rate x]`` and ``C`` the
    covariance of ``(K, a)``: the physical structure fitted to both
    coefficients at once (the paper averaged the two, section 4.1). The
    ``chi2`` of that fit (1 degree of freedom) tells whether eq. (30) with
    the given alphas is consistent with the data. ``C`` includes the coefficients' own relative
    uncertainty ``model_rel`` (:data:`EQ30_MODEL_REL`): without it, a log clean enough to pin the
    ratio K/a to 0.1 % fails the test on eq. (30)'s approximation alone.
    """
    v = np.array([K, a])
    cov = np.asarray(cov, float) + np.diag((model_rel * v) ** 2)
    m = np.array([m_delta, m_rate])
    out = {"from_gain": m_delta / K if K else math.nan, "from_pole": m_rate / a if a else math.nan}
    try:
        Ci = np.linalg.inv(cov)
    except np.linalg.LinAlgError:
        Ci = np.diag(1 / np.maximum(np.diag(cov), 1e-300))
    info = float(m @ Ci @ m)
    x = float(m @ Ci @ v) / info
    r = v - m * x
    out["joint"] = 1 / x
    out["joint_std"] = math.sqrt(1 / info) / x**2
    out["chi2"] = float(r @ Ci @ r)
    # first-order std of the single-coefficient estimates
    out["from_gain_std"] = m_delta / K**2 * math.sqrt(max(cov[0, 0], 0))
    out["from_pole_std"] = m_rate / a**2 * math.sqrt(max(cov[1, 1], 0))
    return out


def yaw_parameters(K: float, a: float, cov=None) -> dict:
    """``I_zz = 1/K`` and ``K_g = a/K`` (section 4.2; the input is the tail moment in N m)."""
    out = {"I_zz": 1.0 / K, "K_g": a / K}
    if cov is not None:
        cov = np.asarray(cov, float)
        J = np.array([[-1 / K**2, 0.0], [-a / K**2, 1 / K]])
        c = J @ cov @ J.T
        out["I_zz_std"] = math.sqrt(max(c[0, 0], 0))
        out["K_g_std"] = math.sqrt(max(c[1, 1], 0))
    return out


def m_dpsi_nm_per_deg(params) -> float:
    """Tail moment per degree of tail pitch (section 4.2: 0.0474 N m/deg)."""
    if params is None:
        return 0.0474
    return float(params["tail.M_dpsi_Nm_per_deg"])


def truth(params, axis: str) -> dict:
    """Structure coefficients and physical parameters a parameter set implies (the tests' oracle).

    Roll/pitch: ``K``, ``a`` of eq. (30); yaw: ``K = 1/I_zz``, ``a = K_g/I_zz``;
    heave: ``K`` (= K3K4), ``K1``, ``K2``, ``K5``, ``K6`` from
    :func:`sitl.analytic.heave`.
    """
    if axis in ("roll", "pitch"):
        c = moment_coefficients(params, axis)
        inertia = params["body.I_xx_kg_m2" if axis == "roll" else "body.I_yy_kg_m2"]
        return {"K": c["M_delta_Nm_per_m"] / inertia, "a": c["M_rate_Nms_per_rad"] / inertia}
    if axis == "yaw":
        Izz = params["body.I_zz_kg_m2"]
        Kg = params["effects.tail_gyro.K_g_Nms_per_rad"] if params.effect_enabled("tail_gyro") else 0.0
        return {"K": 1 / Izz, "a": Kg / Izz}
    if axis == "heave":
        from sitl.analytic import heave  # noqa: PLC0415

        h = heave(params)
        return {"K": h["K3K4"], "K1": h["K1"], "K2": h["K2"], "K5": h["K5"], "K6": h["K6"]}
    raise IdentificationError(f"unknown axis {axis!r}")


#: The heave static gain K3K4 / K6 (m/s^2 per deg): what the height determines even without the compliance.
STATIC_GAIN = "heave.K3K4_over_K6_m_per_s2_deg"
_UNRESOLVED = ("heave.K3K4_m_per_s4_deg", "effects.collective_compliance.K5_per_s",
               "effects.collective_compliance.K6_per_s2")


def static_gain(oe: StructuredOE):
    """K3K4 / K6 of a heave fit whose compliance pair is resolved, with its delta-method std."""
    x = np.array([oe.params_["K"], oe.theta_[3]])
    cov = oe.cov_[np.ix_([0, 4], [0, 4])]
    g, c = delta_method(lambda v: v[0] / v[1], x, cov)
    return float(g[0]), float(np.sqrt(max(c[0, 0], 0.0)))


def heave_height_params(params: dict, oe: StructuredOE, test: dict) -> dict:
    """Apply the compliance test to a height-only heave fit: when the pair is not resolved, K3K4, K5 and
    K6 are undetermined (std inf; their values are where the fit happened to stop) and the static gain
    comes from the reduced structure; else the static gain from the full fit."""
    out = dict(params)
    if test["resolved"]:
        out[STATIC_GAIN] = static_gain(oe)
        return out
    for name in _UNRESOLVED:
        if name in out:
            out[name] = (out[name][0], float("inf"))
    out[STATIC_GAIN] = (test["reduced"]["K"], test["reduced_std"]["K"])
    return out


def from_fit(axis, oe: StructuredOE, simp, params):
    """Physical parameters {file name: (value, std)} from the constrained fit and from the paper's simplification."""
    K, a = oe.params_.get("K"), oe.params_.get("a")
    N = NAMES
    paper: dict = {}
    if axis in ("roll", "pitch"):
        if params is None:
            return ({f"{axis}.K": (K, oe.std_["K"]), f"{axis}.a_per_s": (a, oe.std_["a"])},
                    {} if not simp or "K" not in simp else {f"{axis}.K": simp["K"], f"{axis}.a_per_s": simp["a"]})
        c = moment_coefficients(params, axis)
        est = inertia_from_integrator_pole(K, a, oe.cov_, c["M_delta_Nm_per_m"], c["M_rate_Nms_per_rad"])
        name = N["I_xx"] if axis == "roll" else N["I_yy"]
        res = {name: (est["joint"], est["joint_std"]),
               f"{name}.from_gain": (est["from_gain"], est["from_gain_std"]),
               f"{name}.from_pole": (est["from_pole"], est["from_pole_std"]),
               f"{axis}.K": (K, oe.std_["K"]), f"{axis}.a_per_s": (a, oe.std_["a"]),
               f"{axis}.eq30_chi2": (est["chi2"], 0.0)}
        if simp and "K" in simp:
            paper = {name: 0.5 * (c["M_delta_Nm_per_m"] / simp["K"] + c["M_rate_Nms_per_rad"] / simp["a"]),
                     f"{axis}.K": simp["K"], f"{axis}.a_per_s": simp["a"]}
        return res, paper
    if axis == "yaw":
        y = yaw_parameters(K, a, oe.cov_)
        res = {N["I_zz"]: (y["I_zz"], y["I_zz_std"]), N["K_g"]: (y["K_g"], y["K_g_std"]),
               "yaw.K": (K, oe.std_["K"]), "yaw.a_per_s": (a, oe.std_["a"])}
        if simp and "K" in simp:
            yp = yaw_parameters(simp["K"], simp["a"])
            paper = {N["I_zz"]: yp["I_zz"], N["K_g"]: yp["K_g"]}
        return res, paper
    p = oe.params_
    s = oe.std_
    res = {N["K1"]: (p["K1"], s["K1"]), N["K2"]: (p["K2"], s["K2"]), N["K3K4"]: (p["K"], s["K"]),
           N["K5"]: (p["K5"], s["K5"]), N["K6"]: (p["K6"], s["K6"])}
    if simp and "K1" in simp:
        paper = {N["K1"]: simp["K1"], N["K2"]: simp["K2"], N["K3K4"]: simp["K"], N["K5"]: simp["K5"],
                 N["K6"]: simp["K6"]}
    return res, paper
