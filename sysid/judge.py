"""Judging one axis's identification (the pipeline's last stage): the evidence gates, the held-out
validation, the best model and the warnings.

:func:`judge` applies :mod:`sysid.diagnose`'s checks and the held-out validation to an axis result of
:func:`sysid.identify.identify_record` in place, and withholds every physical number the evidence does not
support; :func:`warnings_of` lists the loud notes on a result not to be trusted.
"""

from __future__ import annotations

import math

import numpy as np

from sysid import diagnose
from sysid.arx import ARX
from sysid.extract import CONFIGS, DT_S, AxisRecord, LogError
from sysid.physical import STATIC_GAIN
from sysid.prefilter import Prefilter, PrefilterSpec
from sysid.structure import HeaveJointOE, StructuredOE

#: Below this fit of the vertical acceleration (%) the joint heave fit is flagged (stand records: 92-94 %).
ACCEL_FIT_WARN_PERCENT = 50.0
# the frequency check's model-vs-data magnitude error (RMS over the coherent band) above which we warn
FREQ_ERROR_WARN_DB = 6.0


def judge(result: dict, rec: AxisRecord, whole, delay: int, params, order, nk, prefilter_mode,
           prefilter) -> None:
    """The checks of :mod:`sysid.diagnose` and the held-out validation, applied to ``result`` in place.

    Adds ``findings``, ``feedback_test``, ``structure_test`` (roll, pitch, yaw), ``input_power``,
    ``band_check``, ``validation`` and ``best_model``; then every physical number is judged in one place,
    :func:`sysid.diagnose.withhold`, against the evidence gates: the log's (the vehicle, the input, its
    rate: :func:`flightlog.capability.assess`, kept in ``rec.report["_assessment"]``) and the fit's (not
    excited, the governing band, the held-out prediction, a structure that holds, eq. 30's consistency;
    per parameter: std and range). Marks the frequency check as not applying on closed-loop data.
    """
    cfg = CONFIGS[rec.axis]
    if whole is None or whole.nk_ != delay:
        whole = StructuredOE(kind=cfg.kind, dt_s=DT_S, nk=delay).fit(rec.u, rec.y)
    con = result["constrained"]
    assessment = (rec.report or {}).get("_assessment") or {}
    findings = [diagnose.finding(b["code"], b["reason"], True, short=b["reason"])
                for b in assessment.get("physical_blocks", [])]
    findings += diagnose.fit_check(cfg.kind, con["coefficients"], con["std"])
    stops = diagnose.end_stops(rec.axis, params)
    result["input_power"] = diagnose.input_power(rec.u, stops, DT_S)
    idle = diagnose.excitation_gate(result["input_power"], cfg.input_unit, rec.axis)
    findings += idle
    if cfg.kind == "integrator_pole":
        if idle:
            found, result["structure_test"] = [], {"skipped": "not excited: the structure is not judged"}
        else:
            found, result["structure_test"] = diagnose.structure_check(rec.u, rec.y, delay, whole, DT_S)
        findings += found
        # the pole the output must resolve: the rate-damping pole, or the closed-loop pair's fastest
        if found:
            second = result["structure_test"]["second_order"]
            pole = float(np.max(np.abs(diagnose.continuous_poles([1.0, second["K1"], second["K2"]]))))
        else:
            a, sa = con["coefficients"]["a"], con["std"]["a"]
            pole = abs(a) if math.isfinite(sa) and sa < abs(a) else 0.0
            chi2 = (result["parameters"].get(f"{rec.axis}.eq30_chi2") or {}).get("mean")
            if not idle:
                findings += diagnose.consistency_gate(rec.axis, chi2, (assessment.get("input") or {}).get("kind"))
    else:
        k1, k2 = con["coefficients"]["K1"], con["coefficients"]["K2"]
        pole = float(np.max(np.abs(diagnose.continuous_poles([1.0, k1, k2])))) if k1 > 0 or k2 > 0 else 0.0
    result["feedback_test"] = diagnose.feedback_test(rec.u, rec.y - whole.y_fit_)
    findings += diagnose.feedback_finding(result["feedback_test"])
    out_rep = (rec.report or {}).get("output") or {}
    findings += diagnose.rate_check(diagnose.output_rate_hz(rec.report), pole, out_rep.get("stream", "the output"),
                                    ((rec.report or {}).get("record") or {}).get("format"))
    findings += diagnose.clipping_check(rec.u, stops)
    fc = result.get("frequency_check")
    structural = [f for f in findings if f["code"] in diagnose.STRUCTURAL]
    if fc is not None and result["feedback_test"]["closed_loop"]:
        fc.update(applies=False, reason="closed-loop data: the input-to-output estimate H = P_uy / P_uu is biased by "
                  "the feedback (it tends to minus the inverse of the controller where the noise drives the loop), "
                  "so model and data cannot be compared this way")
    elif fc is not None and structural:
        fc.update(applies=False, reason="the physical structure does not hold for this log (see the findings)")
    elif fc is not None:
        fc["applies"] = True
    findings += diagnose.excitation_check(fc)
    if not idle and not structural:
        band, result["band_check"] = diagnose.band_gate(rec.u, rec.y, cfg.kind, con["coefficients"], DT_S)
        findings += band
    duration = rec.u.size * DT_S
    growth = growth_per_s(cfg.kind, con["coefficients"])
    why = diagnose.unstable_reason(growth, duration)
    if why:
        result["rms_error"] = result["fit_percent"] = None
        result["rms_error_reason"] = why
        for s in result["sessions"]:
            s["rms_error"] = s["fit_percent"] = None
    d = result["discrete"]
    why_arx = diagnose.unstable_reason(diagnose.discrete_growth_per_s(d["den"], DT_S), duration)
    if why_arx:
        result["rms_error_arx"] = result["fit_percent_arx"] = None
        result["rms_error_arx_reason"] = why_arx
        for s in result["sessions"]:
            s["rms_error_arx"] = None
    val = _validate(result, rec, delay, order, nk, prefilter_mode, prefilter)
    result["validation"] = val
    fits = val["fit_percent"]
    if not structural and fits.get("constrained") is not None and fits.get("arx_baseline") is not None \
            and fits["constrained"] < fits["arx_baseline"] - diagnose.WORSE_MARGIN:
        findings.append(diagnose.finding(
            "physical_worse_than_arx", f"the physical structure predicts the held-out stretch worse than a plain "
            f"{val['baseline']['form']} ({fits['constrained']:.1f} % against {fits['arx_baseline']:.1f} %): it "
            "misses part of the dynamics in this log", False))
    if not structural:
        findings += diagnose.prediction_gate(fits, val.get("reasons", {}))
    result["findings"] = findings
    blocking = sorted({f.get("short") or diagnose.SHORT[f["code"]] for f in findings if f["blocks_physical"]})
    partial = {name: "not identifiable from this log: " + diagnose.SHORT[f["code"]] for f in findings
               if f.get("parameters") for name in f["parameters"]}
    diagnose.withhold(result, cfg.kind, rec.axis, blocking, partial)
    result["best_model"] = _best_model(result, val)
    val["best_model"] = result["best_model"]["name"]


def growth_per_s(kind: str, coefficients: dict) -> float:
    """Largest real part of the constrained structure's poles (1/s; 0 for the integrator)."""
    if kind == "integrator_pole":
        return max(-coefficients["a"], 0.0)
    poles = diagnose.continuous_poles(np.convolve([1.0, coefficients["K1"], coefficients["K2"]],
                                                  [1.0, coefficients["K5"], coefficients["K6"]]))
    return float(np.max(poles.real))


def _validate(result: dict, rec: AxisRecord, delay: int, order, nk, prefilter_mode, prefilter) -> dict:
    """Every model fitted again on the first part of the record and scored on the rest
    (:func:`sysid.diagnose.held_out`): the constrained structure (fitted as the record is, with
    the acceleration when the record has it) and the paper's pre-filtered ARX H(z)."""
    cfg = CONFIGS[rec.axis]
    k = diagnose.split_index(rec.u.size)
    u, y = rec.u[:k], rec.y[:k]
    if k < 100:
        raise LogError(f"{rec.axis}: {rec.u.size} samples are too few to hold {100 * diagnose.HOLDOUT_FRACTION:.0f} "
                       "% out for validation (the fitted part needs >= 2 s)")
    # started from the whole record's optimum (a local re-fit: the valley, not the point, comes from it)
    theta = _theta(cfg.kind, result["constrained"]["coefficients"])
    if rec.y_accel is not None:
        acc = result["accel"]
        w = acc["noise_weights"]
        oe = HeaveJointOE(dt_s=DT_S, nk_h=delay, nk_a=acc["delay_samples"], sigma_h_m=w["height_m"],
                          sigma_a_m_s2=w["accel_m_s2"], theta0=theta).fit(u, y, rec.y_accel[:k]).height_model()
    else:
        oe = StructuredOE(kind=cfg.kind, dt_s=DT_S, nk=delay, theta0=theta, local=True).fit(u, y)
    na, nb = order or cfg.order
    spec = rec.axis if prefilter == "paper-defaults" else prefilter
    pf = Prefilter(spec if isinstance(spec, (str, PrefilterSpec)) else rec.axis, fs_hz=1 / DT_S, mode=prefilter_mode)
    arx = ARX(na=na, nb=nb, nk=cfg.nk if nk is None else nk, fit_offset=True, dt_s=DT_S).fit(*pf.apply(u, y))
    models = {
        "constrained": (lambda uu, yy, n: oe.simulate(uu, y_measured=yy, n_init=n),
                        growth_per_s(cfg.kind, oe.params_)),
        "arx_paper": (lambda uu, yy, n: arx.simulate(uu, y_measured=yy, n_init=n),
                      diagnose.discrete_growth_per_s(arx.den_, DT_S)),
    }
    return diagnose.held_out(rec.u, rec.y, cfg.kind, DT_S, models, t_s=rec.t_s)


def _theta(kind: str, coefficients: dict) -> list[float]:
    """The nonlinear parameters of a structure from its coefficients."""
    return [coefficients["a"]] if kind == "integrator_pole" else [coefficients[k] for k in ("K1", "K2", "K5", "K6")]


def _best_model(result: dict, val: dict) -> dict:
    """The model of highest held-out fit (never worse than the ARX baseline), with its transfer function.

    The physical structure is a candidate only while its coefficients are reported
    (:func:`sysid.diagnose.withhold`); no model whose held-out fit is not above 0 is presented: then
    ``name`` is None and ``reason`` says "no model predicts this axis"."""
    fits, reasons = val["fit_percent"], val.get("reasons", {})
    name = val["best_model"]
    if name == "constrained" and result["constrained"].get("num") is None:
        ok = [(fits[n], n != "arx_baseline", n) for n in ("arx_paper", "arx_baseline")
              if fits.get(n) is not None and n not in reasons]
        name = max(ok)[2] if ok else None
        if name == "arx_paper" and fits.get("arx_baseline") is not None and fits["arx_paper"] <= fits["arx_baseline"]:
            name = "arx_baseline"
    if name is None or fits.get(name) is None or fits[name] <= 0:
        scored = [v for n, v in fits.items() if v is not None]
        best = max(scored) if scored else None
        return {"name": None, "held_out_fit_percent": None,
                "reason": "no model predicts this axis" + (f" (the best held-out fit is {best:.1f} %)"
                                                           if best is not None else " (every simulation diverges)")}
    out = {"name": name, "held_out_fit_percent": fits[name]}
    if name == "constrained":
        con = result["constrained"]
        out.update(form=con["form"], num=con["num"], den=con["den"], domain="continuous",
                   delay_samples=con["delay_samples"])
    elif name == "arx_paper":
        d = result["discrete"]
        out.update(form=f"ARX({d['na']},{d['nb']}) on pre-filtered data (fitted on the whole record)", num=d["num"],
                   den=d["den"], domain="discrete", dt_s=d["dt_s"])
    else:
        b = val["baseline"]
        out.update(form=b["form"] + " (fitted on the validation's first part)", num=b["num"], den=b["den"],
                   offset=b["offset"], domain="discrete", dt_s=b["dt_s"])
    return out


def warnings_of(result: dict) -> list[str]:
    """Loud notes on a result that is not to be trusted (also marks ``frequency_check["warning"]``)."""
    out = []
    fc = result.get("frequency_check") or {}
    if fc.get("applies") is False:
        pass  # named by a finding (closed loop, or a structure that does not hold)
    elif fc.get("band_hz"):
        err = fc.get("rms_magnitude_error_db")
        if err is not None and err > FREQ_ERROR_WARN_DB:
            fc["warning"] = (f"model and data disagree by {err:.3g} dB RMS (max {fc['max_magnitude_error_db']:.3g} dB) "
                             f"over the coherent band (> {FREQ_ERROR_WARN_DB:g} dB): the model does not describe "
                             "the data there")
            out.append("frequency check: " + fc["warning"])
        elif fc.get("bins_in_band", 0) < 3:
            fc["warning"] = f"the coherent band is only {fc['bins_in_band']} frequency bin(s): no real check"
            out.append("frequency check: " + fc["warning"])
    elif fc:
        fc["warning"] = "no band where the output is coherent with the input: the fit is not checked"
        out.append("frequency check: " + fc["warning"])
    ct = result.get("compliance_test")
    if ct and not ct["resolved"]:
        n_s = len(result.get("sessions") or [None])
        where = (f"likelihood ratio {ct['statistic']:.3g} < {ct['threshold']:.3g}" if n_s == 1 else
                 f"resolved in {ct.get('sessions_resolved', 0)} of {n_s} sessions; likelihood ratio "
                 f"threshold {ct['threshold']:.3g}")
        out.append(f"heave: the height does not resolve the collective compliance ({where}): K3K4, K5 and K6 "
                   f"are undetermined (std null); the static gain {STATIC_GAIN} and K1, K2 are determined. "
                   + _imu_hint(result.get("data", {})))
    acc = result.get("accel")
    if acc and acc.get("fit_percent") is not None and acc["fit_percent"] < ACCEL_FIT_WARN_PERCENT:
        out.append(f"heave: the vertical acceleration is fitted to only {acc['fit_percent']:.1f} % (RMS error "
                   f"{acc['rms_error']:.3g} m/s^2): check the IMU (units, mounting, vibration, time stamps) before "
                   "trusting K3K4, K5, K6; --heave-sensors height fits the height alone")
    if result.get("fit_percent") is not None and result["fit_percent"] < 20:
        out.append(f"fit is only {result['fit_percent']:.1f} %: the model explains little of the output")
    for f in result.get("findings", []):
        out.append(f["message"])
    for sk in result.get("sessions_skipped", []):
        out.append(f"session {sk['session']} ({sk['t_s'][0]:.1f}-{sk['t_s'][1]:.1f} s) skipped, {sk['reason']}")
    best = result.get("best_model") or {}
    if "name" in best and best["name"] is None:
        out.append(best["reason"])
    return out


def _imu_hint(data: dict) -> str:
    """What the user can do about an unresolved compliance, given what became of the log's IMU."""
    why = data.get("accel_missing")
    if why and "no HIGHRES_IMU" not in why:
        return f"The log's IMU would resolve it but could not be used: {why}"
    if why:
        return "An IMU's vertical acceleration (HIGHRES_IMU or SCALED_IMU in the log) would resolve it"
    return "The IMU's vertical acceleration resolves it (--heave-sensors auto or height+accel)"
