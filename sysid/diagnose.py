"""Is an identification result to be believed? Checks on the data and on the fit, in plain words.

:mod:`sysid.identify` fits the paper's structures to whatever log it is given.
On data it did not make (another airframe, an onboard controller, a slow
telemetry link) a fit can converge to numbers that mean nothing: a negative
inertia, an unstable pole, a 1e6 deg error. The checks here recognise such data
and name the problem; each returns *findings*::

    {"code": str, "message": str, "blocks_physical": bool, ...details}

A finding that ``blocks_physical`` withholds every physical parameter (its
value is replaced by the reason, :func:`apply_verdicts`); the best black-box
model is still reported.

Checks
------
``closed_loop_response`` (:func:`structure_check`)
    The output answers the input as a second-order system without the
    integrator the paper's ``K/(s(s+a))`` needs (complex poles: an attitude
    controller closes the loop behind the sticks).
``unstable_fit`` / ``fit_at_bound`` (:func:`fit_check`)
    A constrained fit with a pole in the right half plane, or stopped on a
    bound of its search.
``closed_loop_feedback`` (:func:`feedback_test`)
    The input is correlated with the past output noise (the pilot or an
    autopilot reacts to the measured output): the input-to-output frequency
    response estimate is biased there, so the frequency check does not apply.
``output_rate_low`` (:func:`rate_check`)
    The output stream's native rate is below :data:`SAMPLES_PER_POLE_PERIOD`
    samples per period of the identified pole.
``input_clipped`` (:func:`clipping_check`)
    The input sits at a stick end stop.
``little_excitation`` (:func:`excitation_check`)
    No frequency band where the output is coherent with the input.

Held-out validation (:func:`held_out`): every model is fitted on the first
``1 - HOLDOUT_FRACTION`` of the record and simulated open loop on the rest
(MATLAB ``compare``'s fit %), beside a plain ARX baseline fitted on the same
split.
"""

from __future__ import annotations

import math

import numpy as np

from sysid.arx import ARX, IdentificationError, fit_percent

#: The held-out stretch: this last fraction of the record is not used for fitting.
HOLDOUT_FRACTION = 0.3
#: Samples at the start of the held-out stretch used for the initial state (Table 1's 50), not scored.
N_INIT = 50
#: Plain ARX baseline orders (no pre-filter, nk = 1), per structure kind.
BASELINE_ORDER = {"integrator_pole": (2, 2), "two_second_order": (4, 4)}
#: The output stream needs at least this many native samples per period of the identified pole.
SAMPLES_PER_POLE_PERIOD = 10.0
#: Fraction of the record at a stick end stop above which the input is called clipped.
CLIP_FRACTION = 0.02
#: Significance of the feedback (input vs past output noise) test, and its least effect: the share of
#: the input's unpredicted variance that past output noise explains.
FEEDBACK_ALPHA = 1e-3
FEEDBACK_MIN_SHARE = 0.02
#: Lags of the feedback test: past residuals 0..FEEDBACK_LAGS, the input's own past 1..FEEDBACK_OWN_LAGS.
FEEDBACK_LAGS = 10
FEEDBACK_OWN_LAGS = 25
#: Significance of the second-order (no integrator) structure against K/(s(s+a)).
STRUCTURE_ALPHA = 1e-3
#: Below this slowest real pole (rad/s) a second-order fit still counts as integrating.
INTEGRATOR_POLE_MAX = 0.3


def finding(code: str, message: str, blocks_physical: bool, **details) -> dict:
    """One named problem of the data or the fit (see the module docstring)."""
    return {"code": code, "message": message, "blocks_physical": bool(blocks_physical), **details}


# ----------------------------------------------------------------------
# Physical parameters: a value only when it means something
# ----------------------------------------------------------------------
def schema_range(name: str):
    """``(lo, hi)`` of a parameter file key (``sitl.params.SCHEMA``), also for ``KEY.from_gain``-style
    derived names; ``None`` when the name is not a file parameter."""
    from sitl.params import SPECS  # noqa: PLC0415

    base = name
    while base and base not in SPECS:
        if "." not in base:
            return None
        base = base.rsplit(".", 1)[0]
    spec = SPECS.get(base)
    if spec is None or spec.kind != "float":
        return None
    return spec.lo, spec.hi


#: Names of result entries that are statistics of the fit, not parameters (withheld only with the fit).
STATISTICS = (".eq30_chi2",)


#: A parameter whose std exceeds this share of its magnitude is not pinned down by the log.
STD_SHARE_MAX = 0.5


def verdict(name: str, value, std, blocking: list[str]) -> str | None:
    """Why ``value +- std`` of ``name`` must not be reported as a result, or None when it may be.

    A value is reported only when nothing blocks the physical parameters (the axis's
    evidence gates, :func:`evidence_gates`, and the log's, :func:`flightlog.capability.assess`),
    it is finite, inside the schema range of the parameter file (:func:`schema_range`;
    the structure's own coefficients must be positive), and its std is at most
    :data:`STD_SHARE_MAX` of its magnitude.
    """
    if blocking:
        return "not identifiable from this log: " + "; ".join(blocking)
    if name.endswith(STATISTICS):
        return None
    if value is None or not math.isfinite(value):
        return "no value: the fit did not determine it"
    rng = schema_range(name)
    lo, hi = rng if rng is not None else (0.0, math.inf)
    if not lo <= value <= hi:
        where = f"the parameter file's range {lo:g}..{hi:g}" if rng is not None else "the positive values"
        return f"the fit's value lies outside {where}: not physical, the model does not describe this log"
    if std is None:
        return None
    if not math.isfinite(std):
        return "undetermined: the data do not determine it (infinite std)"
    if std > STD_SHARE_MAX * abs(value):
        return (f"not pinned down: its std is {100 * std / abs(value):.0f} % of its value (at most "
                f"{100 * STD_SHARE_MAX:.0f} % is reported)")
    return None


def apply_verdicts(params: dict, blocking: list[str]) -> dict:
    """``{name: {"mean", "std", "std_source"}}`` with every entry judged by :func:`verdict`.

    Reported entries gain ``"value"`` (= ``"mean"``); withheld ones have ``"value"``, ``"mean"``
    and ``"std"`` None, ``"withheld"`` True and ``"reason"``, and keep the fitted numbers only
    privately (``"_mean"``, ``"_std"``, dropped from JSON and text).
    """
    out = {}
    for name, e in params.items():
        why = verdict(name, e.get("mean"), e.get("std"), blocking)
        if why is None:
            out[name] = dict(e, value=e.get("mean"))
        else:
            out[name] = dict(e, value=None, mean=None, std=None, withheld=True, reason=why, _mean=e.get("mean"),
                             _std=e.get("std"))
    return out


# ----------------------------------------------------------------------
# The fit itself
# ----------------------------------------------------------------------
def fit_check(kind: str, coefficients: dict, std: dict) -> list[dict]:
    """An unstable constrained fit or one stopped on a bound of its search."""
    out = []
    if kind == "integrator_pole":
        a = coefficients["a"]
        if a < 0:
            out.append(finding("unstable_fit", f"the constrained fit K/(s(s+a)) has a = {a:.3g} +- "
                               f"{std.get('a', float('nan')):.2g} 1/s < 0, a pole in the right half plane: it is "
                               "unstable, its simulation diverges, and no physical parameter follows from it",
                               True, pole_per_s=-a))
        return out
    at_bound = [k for k in ("K1", "K2", "K5", "K6") if coefficients.get(k, 1.0) <= 1e-6]
    if at_bound:
        out.append(finding("fit_at_bound", f"the constrained heave fit stopped with {', '.join(at_bound)} at 0, "
                           "the bound of its search: the structure does not describe this log", True,
                           parameters=at_bound))
    return out


def continuous_poles(den) -> np.ndarray:
    """Roots of a continuous denominator."""
    den = np.trim_zeros(np.asarray(den, float), "f")
    return np.roots(den) if den.size > 1 else np.zeros(0, complex)


def discrete_growth_per_s(den, dt_s: float) -> float:
    """Largest real part (1/s) of the continuous poles ``log(z) / dt`` of a discrete denominator."""
    den = np.trim_zeros(np.asarray(den, float), "f")
    if den.size < 2:
        return -math.inf
    z = np.roots(den)
    with np.errstate(divide="ignore"):
        return float(np.max(np.log(np.abs(z))) / dt_s)


def unstable_reason(growth_per_s: float, duration_s: float) -> str | None:
    """Why a model whose fastest-growing mode grows at ``growth_per_s`` cannot be simulated over
    ``duration_s``, or None (an integrator, or slow drift of less than e-fold over the record, is fine)."""
    if growth_per_s * duration_s <= 1.0:
        return None
    return (f"the model is unstable (a pole at s = +{growth_per_s:.3g} 1/s; its output grows e-fold every "
            f"{1 / growth_per_s:.3g} s): its simulated error is not a result")


# ----------------------------------------------------------------------
# Structure: an integrator, or a closed-loop attitude response?
# ----------------------------------------------------------------------
#: The structure check fits the record's first this many samples (60 s at 50 Hz).
STRUCTURE_MAX_SAMPLES = 3000


def structure_check(u, y, nk: int, integrator_fit, dt_s: float) -> tuple[list[dict], dict]:
    """Does ``K/(s^2 + K1 s + K2)`` (no integrator) explain the output much better than ``K/(s(s+a))``?

    The two structures differ in one number (``K2 = 0`` is the integrator), so the
    likelihood ratio ``(SSE_int - SSE_2) / sigma^2`` is compared with the chi-square
    tail of 1 degree of freedom at :data:`STRUCTURE_ALPHA`. Significant, with ``K2``
    determined (> 3 std) and the slowest pole faster than :data:`INTEGRATOR_POLE_MAX`:
    the output settles where the sticks point it, an attitude controller's response.
    Returns (findings, details).
    """
    from scipy.stats import chi2  # noqa: PLC0415

    from sysid.structure import StructuredOE  # noqa: PLC0415

    m = min(y.size, STRUCTURE_MAX_SAMPLES)  # a minute shows the structure; a 10-minute log need not pay for it
    u, y = np.asarray(u, float)[:m], np.asarray(y, float)[:m]
    sec = StructuredOE(kind="second_order", dt_s=dt_s, nk=nk).fit(u, y)
    sse_i = float(np.sum((y - integrator_fit.y_fit_[:m]) ** 2))
    sse_2 = float(np.sum((y - sec.y_fit_) ** 2))
    dof = max(y.size - len(sec.linear_) - sec.theta_.size, 1)
    stat = (sse_i - sse_2) / (sse_2 / dof) if sse_2 > 0 else math.inf
    k1, k2 = sec.params_["K1"], sec.params_["K2"]
    poles = continuous_poles([1.0, k1, k2])
    wn = math.sqrt(k2) if k2 > 0 else 0.0
    zeta = k1 / (2 * wn) if wn > 0 else math.inf
    det = {"second_order": {"K": sec.params_["K"], "K1": k1, "K2": k2, "K2_std": sec.std_["K2"],
                            "wn_rad_s": wn, "zeta": zeta, "poles": [str(complex(p)) for p in poles]},
           "likelihood_ratio": float(stat), "threshold": float(chi2.isf(STRUCTURE_ALPHA, df=1))}
    determined = math.isfinite(sec.std_["K2"]) and k2 > 3 * sec.std_["K2"]
    slowest = float(np.min(np.abs(poles))) if poles.size else 0.0
    if not (stat > det["threshold"] and determined and slowest > INTEGRATOR_POLE_MAX):
        return [], det
    shape = "complex poles" if np.all(np.abs(poles.imag) > 1e-9) else \
        f"real poles at {', '.join(f'{p.real:.3g}' for p in poles)} 1/s"
    msg = (f"the response is a closed-loop attitude response (2nd order, wn {wn:.2g} rad/s, zeta {zeta:.2g}; "
           f"{shape}, no integrator): the sticks command an attitude controller, not the swashplate; physical "
           "parameters cannot be identified from this log (a stand with a restoring spring looks the same)")
    return [finding("closed_loop_response", msg, True, wn_rad_s=wn, zeta=zeta)], det


# ----------------------------------------------------------------------
# Closed loop: the input reacts to the output noise
# ----------------------------------------------------------------------
def feedback_test(u, residual, lags: int = FEEDBACK_LAGS, own_lags: int = FEEDBACK_OWN_LAGS,
                  alpha: float = FEEDBACK_ALPHA) -> dict:
    """Is the input predicted by the past output-error residuals beyond its own past? (Granger's test.)

    In open loop the input is made outside the loop: the residual (output noise,
    and model error, a function of the past input) adds nothing to the input's own
    past. Under feedback on the *measured* output the input answers the noise of
    the samples before it. ``u[k]`` is regressed on ``u[k-1..k-own_lags]`` with and
    without ``residual[k..k-lags]`` (lag 0: the stick of sample k is set after
    reading the output of sample k); an F test at ``alpha`` and a share of the
    input's unpredicted variance of at least :data:`FEEDBACK_MIN_SHARE` call it
    closed loop.
    """
    from scipy.stats import f as f_dist  # noqa: PLC0415

    from sysid.structure import lstsq  # noqa: PLC0415

    u = np.asarray(u, float) - np.mean(u)
    e = np.asarray(residual, float) - np.mean(residual)
    p = max(lags, own_lags)
    rows = np.arange(p, u.size)
    own = np.column_stack([np.ones(rows.size)] + [u[rows - i] for i in range(1, own_lags + 1)])
    full = np.column_stack([own] + [e[rows - j] for j in range(0, lags + 1)])
    target = u[rows]

    def sse(X):
        r = target - X @ lstsq(X, target)
        return float(r @ r)

    s_own, s_full = sse(own), sse(full)
    q = lags + 1
    dof = max(rows.size - full.shape[1], 1)
    F = ((s_own - s_full) / q) / (s_full / dof) if s_full > 0 else math.inf
    p_value = float(f_dist.sf(F, q, dof)) if math.isfinite(F) else 0.0
    share = (s_own - s_full) / s_own if s_own > 0 else 0.0
    return {"statistic": float(F), "p_value": p_value, "share": float(share), "alpha": alpha,
            "closed_loop": bool(p_value < alpha and share >= FEEDBACK_MIN_SHARE)}


def feedback_finding(test: dict) -> list[dict]:
    """The finding of :func:`feedback_test`, if it calls the data closed loop."""
    if not test["closed_loop"]:
        return []
    return [finding("closed_loop_feedback",
                    f"closed-loop data: the input answers the past output noise (it explains "
                    f"{100 * test['share']:.0f} % of the input's unpredicted variance; F test p = "
                    f"{test['p_value']:.1e}): a pilot or an autopilot flew on the measured output. The output-error "
                    "fit stays consistent for white sensor noise, but the input-to-output frequency response is "
                    "biased by the feedback, so the frequency check does not apply; excite with a larger external "
                    "input (or loosen the loop) for tighter parameters", False)]


# ----------------------------------------------------------------------
# Rate, clipping, excitation
# ----------------------------------------------------------------------
def output_rate_hz(report: dict) -> float | None:
    """Native rate of the output stream (Hz): the log layer's ``report["output"]["rate_hz"]``, else from
    its median sample period."""
    out = (report or {}).get("output") or {}
    if out.get("rate_hz"):
        return float(out["rate_hz"])
    per = out.get("median_period_s")
    return 1.0 / per if per else None


#: The setting that makes each log format record the attitude faster (named in the advice).
RATE_SETTING = {
    "tlog": "the telemetry stream rate: SR0_EXTRA1 (ArduPilot) or MAV_CMD_SET_MESSAGE_INTERVAL for ATTITUDE",
    "dataflash": "LOG_BITMASK (ATTITUDE_FAST, and FAST_HARMONIC / IMU_FAST for the IMU), or the SYSID mode's own "
                 "logging while it runs",
    "ulog": "SDLOG_PROFILE (the 'system identification' or 'high rate' profile)",
    "csv": "the exporter's sample rate",
}


def rate_check(rate_hz: float | None, pole_rad_s: float, stream: str = "the output",
               fmt: str | None = None) -> list[dict]:
    """The output must be sampled at >= :data:`SAMPLES_PER_POLE_PERIOD` per period of the fastest
    identified pole: between slower samples the grid interpolates, a low-pass and a lag the structure
    does not model, and the pole comes out biased. The advice names the setting of the log's format
    (:data:`RATE_SETTING`)."""
    if rate_hz is None or not pole_rad_s or not math.isfinite(pole_rad_s) or pole_rad_s <= 0:
        return []
    need = SAMPLES_PER_POLE_PERIOD * pole_rad_s / (2 * math.pi)
    if rate_hz >= need:
        return []
    setting = RATE_SETTING.get(fmt, "e.g. SR0_EXTRA1 / MAV_CMD_SET_MESSAGE_INTERVAL for ATTITUDE (tlog), "
                                    "LOG_BITMASK (DataFlash), SDLOG_PROFILE (ULog)")
    return [finding("output_rate_low", f"the output rate is too low for the dynamics: {stream} at {rate_hz:.3g} Hz "
                    f"against a {pole_rad_s:.3g} rad/s pole ({pole_rad_s / (2 * math.pi):.2g} Hz), which needs >= "
                    f"{need:.3g} Hz ({SAMPLES_PER_POLE_PERIOD:g} samples per period); log the output faster "
                    f"({setting})", True, rate_hz=rate_hz, needed_hz=need)]


def end_stops(axis: str, params) -> tuple[float, float] | None:
    """The input (command units) at the stick's two end stops, from the vehicle's stick mapping."""
    if params is None:
        return None
    from sitl.sticks import sticks_arrays_to_commands  # noqa: PLC0415

    key = {"roll": "delta_phi_m", "pitch": "delta_theta_m", "heave": "delta_o_deg", "yaw": "M_dpsi_stick_Nm"}[axis]
    lo_hi = np.array([-1.0, 1.0]) if axis != "heave" else np.array([0.0, 1.0])
    z = np.zeros(2)
    args = {"roll": (lo_hi, z, z, z), "pitch": (z, lo_hi, z, z), "heave": (z, z, lo_hi, z),
            "yaw": (z, z, z, lo_hi)}[axis]
    c = sticks_arrays_to_commands(*args, params)[key]
    return float(np.min(c)), float(np.max(c))


def clipping_check(u, stops) -> list[dict]:
    """The input at one of its end stops for more than :data:`CLIP_FRACTION` of the record."""
    if stops is None:
        return []
    u = np.asarray(u, float)
    lo, hi = stops
    tol = 1e-3 * (hi - lo)
    at = {"low": float(np.mean(u <= lo + tol)), "high": float(np.mean(u >= hi - tol))}
    worst = max(at, key=at.get)
    if at[worst] <= CLIP_FRACTION:
        return []
    blocks = at[worst] > 0.5
    return [finding("input_clipped", f"clipped stick: the input sits at its {worst} end stop for "
                    f"{100 * at[worst]:.0f} % of the record; the response there is not the linear one the "
                    "structure models (use --window to keep the unclipped part, or fly a smaller amplitude)"
                    + ("; most of the record is pinned, nothing is identified from it" if blocks else ""),
                    blocks, fraction=at[worst], end=worst)]


def excitation_check(freq: dict) -> list[dict]:
    """Too little excitation: no band (or under 3 bins) where the output is coherent with the input."""
    if not freq or freq.get("applies") is False:
        return []
    if not freq.get("band_hz"):
        return [finding("little_excitation", f"too little excitation: the output is coherent with the input "
                        f"(coherence >= {freq['coherence_min']}) in no frequency band; excite longer or harder", False)]
    if freq.get("bins_in_band", 0) < 3:
        return [finding("little_excitation", f"too little excitation: the output is coherent with the input in "
                        f"only {freq['bins_in_band']} frequency bin(s); excite longer or harder", False)]
    return []


# ----------------------------------------------------------------------
# Held-out validation
# ----------------------------------------------------------------------
def split_index(n: int, fraction: float = HOLDOUT_FRACTION) -> int:
    """First sample of the held-out stretch of an ``n``-sample record."""
    return int(round(n * (1.0 - fraction)))


def baseline_arx(kind: str, u, y, dt_s: float) -> ARX:
    """The plain ARX baseline (no pre-filter, nk = 1, an offset) of :data:`BASELINE_ORDER`."""
    na, nb = BASELINE_ORDER.get(kind, (2, 2))
    return ARX(na=na, nb=nb, nk=1, fit_offset=True, dt_s=dt_s).fit(u, y)


def score(model_simulate, u, y, dt_s: float, growth_per_s: float | None = None, n_init: int = N_INIT) -> dict:
    """Held-out fit % of one model: simulated open loop from ``u`` with its initial state fitted on
    the first ``n_init`` samples of ``y`` (not scored), ``100 (1 - NRMSE)`` over the rest."""
    why = unstable_reason(growth_per_s, u.size * dt_s) if growth_per_s is not None else None
    with np.errstate(over="ignore", invalid="ignore"):
        ys = model_simulate(u, y, n_init)
    if not np.all(np.isfinite(ys)):
        return {"fit_percent": None, "reason": why or "its simulation overflows (unstable)"}
    out = {"fit_percent": fit_percent(y[n_init:], ys[n_init:])}
    if why:
        out["reason"] = why  # scored, but not to be reported as the best model
    return out


def held_out(u, y, kind: str, dt_s: float, models: dict, fraction: float = HOLDOUT_FRACTION,
             t_s=None) -> dict:
    """Fit % on the held-out stretch of every model, a plain ARX baseline beside them, and the best.

    ``models``: ``{name: (simulate(u, y, n_init) -> y_sim, growth_per_s)}``, each already fitted on
    the first part (``u[:split]``). The baseline (:func:`baseline_arx`) is fitted here on the same
    part. The best model is the one of highest held-out fit; the baseline wins ties, so a
    reported model never does worse than it.
    """
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    k = split_index(u.size, fraction)
    uh, yh = u[k:], y[k:]
    if uh.size < N_INIT + 20:
        raise IdentificationError(f"the held-out stretch ({uh.size} samples) is too short for a validation")
    base = baseline_arx(kind, u[:k], y[:k], dt_s)
    scores = {name: score(sim, uh, yh, dt_s, growth) for name, (sim, growth) in models.items()}
    scores["arx_baseline"] = score(lambda uu, yy, n: base.simulate(uu, y_measured=yy, n_init=n), uh, yh, dt_s,
                                   discrete_growth_per_s(base.den_, dt_s))
    t = np.asarray(t_s, float) if t_s is not None else np.arange(u.size) * dt_s
    na, nb = BASELINE_ORDER.get(kind, (2, 2))
    ranked = sorted(((s["fit_percent"], name != "arx_baseline", name) for name, s in scores.items()
                     if s["fit_percent"] is not None and "reason" not in s), reverse=True)
    best = ranked[0][2] if ranked else "arx_baseline"
    if best != "arx_baseline" and scores["arx_baseline"]["fit_percent"] is not None and \
            ranked[0][0] <= scores["arx_baseline"]["fit_percent"]:
        best = "arx_baseline"
    if scores[best]["fit_percent"] is None or scores[best]["fit_percent"] <= 0 or "reason" in scores[best]:
        best = None  # no model predicts this axis: none is presented as the best
    return {
        "split": (f"fitted on the first {100 * (1 - fraction):.0f} % ({t[0]:.2f}-{t[k - 1]:.2f} s), validated on "
                  f"the last {100 * fraction:.0f} % ({t[k]:.2f}-{t[-1]:.2f} s); initial state from the first "
                  f"{N_INIT} held-out samples, which are not scored"),
        "fit_s": [float(t[0]), float(t[k - 1])], "held_out_s": [float(t[k]), float(t[-1])],
        "fit_percent": {name: s["fit_percent"] for name, s in scores.items()},
        "reasons": {name: s["reason"] for name, s in scores.items() if "reason" in s},
        "baseline": {"form": f"ARX({na},{nb}), nk=1, no pre-filter", "num": base.num_.tolist(),
                     "den": base.den_.tolist(), "offset": base.offset_, "dt_s": dt_s},
        "best_model": best,
    }


#: Findings that say the physical structure itself does not hold for the log.
STRUCTURAL = ("closed_loop_response", "unstable_fit", "fit_at_bound")
#: Short names of the findings, for the reason of a withheld parameter.
SHORT = {"closed_loop_response": "closed-loop attitude response, not the swashplate's",
         "unstable_fit": "unstable fit (pole in the right half plane)",
         "fit_at_bound": "fit stopped at a search bound",
         "closed_loop_feedback": "closed-loop data", "output_rate_low": "output rate too low for the dynamics",
         "input_clipped": "stick pinned at an end stop", "little_excitation": "too little excitation",
         "physical_worse_than_arx": "physical structure worse than a plain ARX"}
#: A physical structure more than this many fit points below the ARX baseline on the held-out stretch is named.
WORSE_MARGIN = 2.0
SHORT.update({"not_excited": "not excited", "band_not_excited": "the band the parameters govern is not excited",
              "no_prediction": "the model does not predict", "inconsistent_eq30": "closed loop suspected",
              "vehicle_not_described": "the vehicle is not one the model describes",
              "closed_loop_mode": "closed loop", "input_rate_low": "input logged too slowly"})


# ----------------------------------------------------------------------
# Evidence gates: the axis-level conditions every physical parameter needs
# ----------------------------------------------------------------------
#: Below this input RMS (share of the stick's half throw; collective: of its throw) an axis is not excited.
#: The collective moves the height through two integrators and the compliance: a heave stand is identified
#: from 0.2-1 % of the throw, so its threshold is a tenth.
NOT_EXCITED_RMS = 0.02
NOT_EXCITED_RMS_AXIS = {"heave": 0.002}
#: The band a structure's parameters govern: this factor below and above its corner (Hz).
BAND_FACTOR = 3.0
#: ... and the coherence the band needs, over at least this many frequency bins.
BAND_COHERENCE_MIN = 0.6
BAND_BINS_MIN = 3
#: The band's coherence is estimated at a resolution that puts at least this many bins in it (Welch segments
#: up to a quarter of the record).
BAND_RESOLUTION_BINS = 8
#: The physical structure's held-out fit may lie at most this many points below the ARX floor.
PREDICT_MARGIN = 5.0
#: Eq. (30)'s consistency of gain and pole: above this chi-square (1 dof, p = 1e-4) the two inertias disagree.
EQ30_CHI2_MAX = 15.1


def input_power(u, stops, dt_s: float) -> dict:
    """The input's RMS about its mean, as a share of the stick's throw (:func:`end_stops`), and the band
    (Hz) holding 5-95 % of its power (Welch)."""
    from scipy import signal  # noqa: PLC0415

    u = np.asarray(u, float)
    rms_u = float(np.std(u))
    out = {"rms": rms_u, "share": None, "band_hz": None}
    if stops is not None:
        lo, hi = stops
        half = (hi - lo) / 2 if lo < 0 < hi else (hi - lo)
        out["share"] = rms_u / half if half > 0 else None
    if u.size >= 64 and rms_u > 0:
        f, p = signal.welch(u - u.mean(), fs=1 / dt_s, nperseg=int(min(512, u.size // 4)))
        c = np.cumsum(p) / np.sum(p)
        out["band_hz"] = [float(f[np.searchsorted(c, 0.05)]), float(f[min(np.searchsorted(c, 0.95), f.size - 1)])]
    return out


def excitation_gate(power: dict, unit: str, axis: str = "roll") -> list[dict]:
    """"Not excited": the input's RMS below :data:`NOT_EXCITED_RMS` of its throw (heave:
    :data:`NOT_EXCITED_RMS_AXIS`), told apart from a closed loop: nothing of the structure is judged on such
    an input."""
    need = NOT_EXCITED_RMS_AXIS.get(axis, NOT_EXCITED_RMS)
    if power.get("share") is None or power["share"] >= need:
        return []
    band = power.get("band_hz")
    where = f" over {band[0]:.2g}-{band[1]:.2g} Hz" if band else ""
    return [finding("not_excited", f"not excited: the input's RMS is {power['rms']:.3g} {unit} "
                    f"({100 * power['share']:.2g} % of the stick's throw){where}, below the "
                    f"{100 * need:g} % identification needs; neither the structure nor a closed loop can "
                    "be judged on it", True, input_rms=power["rms"], share=power["share"], band_hz=band)]


def governing_band(kind: str, coefficients: dict) -> list[float] | None:
    """``[lo, hi]`` (Hz) of the band the structure's parameters govern: :data:`BAND_FACTOR` around the corner
    (roll, pitch, yaw: the pole ``a``; heave: the slow pair's natural frequency, the compliance's having its
    own test)."""
    if kind == "integrator_pole":
        w = coefficients.get("a")
    else:
        k1, k2 = coefficients.get("K1"), coefficients.get("K2")
        w = math.sqrt(k2) if k2 and k2 > 0 else k1
    if w is None or not math.isfinite(w) or w <= 0:
        return None
    fc = w / (2 * math.pi)
    return [fc / BAND_FACTOR, fc * BAND_FACTOR]


def band_gate(u, y, kind: str, coefficients: dict, dt_s: float) -> tuple[list[dict], dict]:
    """The governing band (:func:`governing_band`) excited: coherence >= :data:`BAND_COHERENCE_MIN` in
    >= :data:`BAND_BINS_MIN` frequency bins of it. Returns (findings, details)."""
    from sysid.freqresp import empirical_response  # noqa: PLC0415

    band = governing_band(kind, coefficients)
    # a resolution that puts >= BAND_RESOLUTION_BINS bins in the band, with >= 4 segments' averaging
    nps = 512
    while band is not None and 1 / (dt_s * nps) * BAND_RESOLUTION_BINS > band[1] - band[0] and 2 * nps <= len(u) // 4:
        nps *= 2
    f, _, coh = empirical_response(u, y, dt_s, nperseg=nps, difference=kind == "integrator_pole")
    det = {"band_hz": band, "coherence_min": BAND_COHERENCE_MIN, "bins_min": BAND_BINS_MIN, "bins": 0,
           "resolution_hz": float(f[1])}
    if band is None:
        return [finding("band_not_excited", "the band the parameters govern is unknown (no stable corner "
                        "frequency): no physical parameter follows", True)], det
    sel = (f >= band[0]) & (f <= band[1]) & (f >= 1.5 * f[1])
    n = int(np.sum(coh[sel] >= BAND_COHERENCE_MIN))
    det.update(bins=n, bins_in_band=int(sel.sum()))
    if n >= BAND_BINS_MIN:
        return [], det
    what = "the band the parameters govern" if kind == "integrator_pole" else \
        "the band the slow pair (K1, K2) governs"
    f = finding("band_not_excited", f"{what} ({band[0]:.2g}-{band[1]:.2g} Hz, about the structure's corner) is not "
                f"excited: {n} frequency bin(s) there with coherence >= {BAND_COHERENCE_MIN:g} at "
                f"{f[1]:.2g} Hz resolution, {BAND_BINS_MIN} needed; excite that band (a multisine or chirp over it, "
                "long enough to resolve it)", kind == "integrator_pole", **det)
    if kind != "integrator_pole":  # heave: the compliance pair has its own evidence (the nested-mode test)
        f["parameters"] = list(BAND_PARAMETERS)
    return [f], det


def prediction_gate(fits: dict, reasons: dict) -> list[dict]:
    """The physical structure predicts: held-out fit > 0, not below the ARX floor by more than
    :data:`PREDICT_MARGIN` points, and the model stable."""
    c, b = fits.get("constrained"), fits.get("arx_baseline")
    if "constrained" in reasons:
        why = reasons["constrained"]
    elif c is None:
        why = "its held-out simulation overflows"
    elif c <= 0:
        why = "its held-out fit is not above 0 %"
    elif b is not None and c < b - PREDICT_MARGIN:
        why = f"its held-out fit is more than {PREDICT_MARGIN:g} points below the plain ARX floor"
    else:
        return []
    return [finding("no_prediction", f"the physical structure does not predict the held-out stretch ({why}): none "
                    "of its parameters is a result", True)]


def consistency_gate(axis: str, chi2: float | None, input_kind: str | None = "sticks") -> list[dict]:
    """Eq. (30) ties the roll (pitch) gain and pole to one inertia; a rate loop behind the sticks puts its
    own bandwidth at the pole and its own gain at K, and the two inertias then disagree. With the servo
    outputs as the input no loop stands between them and the swashplate: the disagreement then says that
    the mapping or the rotor is not the file's."""
    if chi2 is None or not math.isfinite(chi2) or chi2 <= EQ30_CHI2_MAX:
        return []
    what = (f"the {axis} gain and pole give different inertias (eq. 30 with the parameter file's rotor: "
            f"chi-square {chi2:.3g} > {EQ30_CHI2_MAX:g})")
    if input_kind == "servo_outputs":
        return [finding("inconsistent_eq30", what + ": the servo outputs' mapping to the swashplate, or the rotor, "
                        "is not the parameter file's", True, chi2=chi2,
                        short="gain and pole inconsistent with the file's rotor (eq. 30)")]
    return [finding("inconsistent_eq30", "closed loop suspected: " + what + ": the pole is not the rotor's rate "
                    "damping (a rate loop's bandwidth behind the sticks, or a rotor other than the file's)", True,
                    chi2=chi2)]


#: Heave's parameters the slow band governs (the compliance pair has the nested-mode test).
BAND_PARAMETERS = ("heave.K1_per_s", "heave.K2_per_s2")
#: Coefficients of the constrained structure and the parameter entries they are (the same number).
COEFFICIENT_PARAMETER = {"integrator_pole": {"K": "{axis}.K", "a": "{axis}.a_per_s"},
                         "two_second_order": {"K1": "heave.K1_per_s", "K2": "heave.K2_per_s2",
                                              "K": "heave.K3K4_m_per_s4_deg",
                                              "K5": "effects.collective_compliance.K5_per_s",
                                              "K6": "effects.collective_compliance.K6_per_s2"}}
WITHHELD = "withheld"


def withhold(result: dict, kind: str, axis: str, blocking: list[str], partial: dict | None = None) -> None:
    """Every physical number of an axis result judged in one place (in place).

    The parameter tables (``parameters``, ``parameters_height_only``, ``parameters_paper_method``) by
    :func:`apply_verdicts`; each session's values and stds where the aggregate or the session's own
    value is withheld; the constrained fit's coefficients and stds, the paper's simplification and the
    heave's acceleration-only fit wherever the parameter they are is withheld (all of them when
    ``blocking``). A withheld number is None, its reason beside it; none stays in the JSON or text.
    """
    for key in ("parameters", "parameters_height_only", "parameters_paper_method"):
        if key in result:
            result[key] = apply_verdicts(result[key], blocking)
            for name, why in (partial or {}).items():  # a gate that holds only some parameters (heave's band)
                e = result[key].get(name)
                if e is not None and not e.get("withheld"):
                    result[key][name] = dict(e, value=None, mean=None, std=None, withheld=True, reason=why,
                                             _mean=e.get("mean"), _std=e.get("std"))
    par = result["parameters"]
    for s in result.get("sessions", []):
        for name in list(s.get("parameters", {})):
            agg = par.get(name, {})
            if agg.get("withheld") or verdict(name, s["parameters"][name], s["parameters_std"].get(name), blocking):
                s["parameters"][name] = None
                s["parameters_std"][name] = None
    cmap = {c: p.format(axis=axis) for c, p in COEFFICIENT_PARAMETER.get(kind, {}).items()}
    # (a list in the coefficients' order: a set's order changes from process to process, and so did the JSON's)
    held = [c for c, p in cmap.items() if blocking or par.get(p, {}).get("withheld") or p not in par]
    con = result.get("constrained")
    if con is not None and held:
        reasons = con.setdefault("withheld", {})
        for c in held:
            if c in con.get("coefficients", {}):
                con["coefficients"][c] = None
                con.get("std", {})[c] = None
                reasons[c] = par.get(cmap[c], {}).get("reason") or verdict("", None, None, blocking) or \
                    "not a result"
        con["num"] = con["den"] = None
    simp = result.get("simplified")
    if isinstance(simp, dict) and "error" not in simp and held:
        for c in held:
            if c in simp:
                simp[c] = None
        if blocking:
            for c in ("num", "den", "a", "K", "K1", "K2", "K5", "K6"):
                if c in simp:
                    simp[c] = None
            simp[WITHHELD] = "not identifiable from this log: " + "; ".join(blocking)
    acc = result.get("accel")
    if acc and blocking and "accel_only" in acc:
        acc["accel_only"] = {WITHHELD: "not identifiable from this log: " + "; ".join(blocking)}
