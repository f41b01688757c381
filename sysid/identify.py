"""The paper's SISO identification pipeline on a tlog (section 4), step by step.

``identify_log(path_or_log, axis=...)`` reads the stick input and the tracker
output of a tlog onto one 50 Hz time base (:func:`sysid.extract.extract_axis`), splits it
into sessions, and for each session runs

1. the Butterworth pre-filter (:mod:`sysid.prefilter`, consistent on input and output),
2. the direct least-squares ARX fit of order (na, nb) (:mod:`sysid.arx`),
3. the least-squares initial condition and simulation of ``H(z)`` (Table 1's RMS error),
4. the matrix-log ZOH conversion to ``H(s)`` (:mod:`sysid.d2c`),
5. the paper's simplification to the physical structure (:func:`sysid.structure.simplify_tf`),
6. the constrained output-error fit of that structure (:class:`sysid.structure.StructuredOE`),
7. the physical parameters (:func:`sysid.physical.from_fit`),

and reports per axis the discrete and continuous transfer functions, both
simplified forms, the physical parameters as mean +- std over the sessions
(Table 2's form), and the RMS error and fit percentage per session (Table 1's form).

Signals and units
-----------------
=====  =====================================  ===============================
axis   input (pilot command)                  output
=====  =====================================  ===============================
roll   delta_phi, m of swashplate             ATTITUDE.roll, rad (reported deg)
pitch  delta_theta, m of swashplate           ATTITUDE.pitch, rad (reported deg)
yaw    M_dpsi = 0.0474 N m/deg * delta_psi    ATTITUDE.yaw unwrapped, rad
heave  delta_o, deg of collective             height -LOCAL_POSITION_NED.z, m
                                              (and -HIGHRES_IMU.zacc, m/s^2, if logged)
=====  =====================================  ===============================

Beyond the paper, a heave log that also holds the vehicle's IMU
(HIGHRES_IMU, or SCALED_IMU) is fitted on height and vertical acceleration at
once (:class:`sysid.structure.HeaveJointOE`; ``heave_sensors``): the collective
compliance (eq. 19) barely moves the height but dominates the acceleration.

The stick-to-command conversion is pluggable (``converter=``); by default it
is the vehicle's mapping from the parameter file (:func:`sysid.extract.default_converter`).

The stages live in their own modules: reading and extracting an axis in :mod:`sysid.extract`, the
physical parameters in :mod:`sysid.physical`, the judging (evidence gates, held-out validation, best
model, warnings) in :mod:`sysid.judge`; this module runs one session, the sessions of a record and the
whole log, and applies identified models to another run. It re-exports the stages' public names.
"""

from __future__ import annotations

import numpy as np

from flightlog import capability
from sysid import diagnose, freqresp, physical
from sysid.arx import ARX, IdentificationError, fit_percent, rms
from sysid.d2c import D2CError, d2c_tf
from sysid.extract import (
    ACCEL_BRIDGE_SAMPLES,
    ACCEL_MIN_STRETCH_S,
    ACCEL_STAMP_TOL_S,
    AXES,
    CONFIGS,
    DT_S,
    HEAVE_SENSORS,
    MOVED_BAND_HZ,
    MOVED_RATIO_MIN,
    OUTPUT_OF_AXIS,
    STICK_OF_AXIS,
    SYSTEMID_MAX_HZ,
    AxisConfig,
    AxisRecord,
    LogError,
    check_heave_sensors,
    default_converter,
    default_params,
    detect_axes,
    extract_axis,
    output_excitation,
    read_log,
    systemid_window,
)
from sysid.judge import ACCEL_FIT_WARN_PERCENT, FREQ_ERROR_WARN_DB, growth_per_s, judge, warnings_of
from sysid.physical import STATIC_GAIN
from sysid.prefilter import Prefilter, PrefilterSpec
from sysid.result import AxisResult, Identification, public
from sysid.structure import HeaveJointOE, StructuredOE, choose_accel_delay, nested_mode_test, simplify_tf

#: The names importable from here: this module's and, re-exported, the stages' (as before the split).
__all__ = [
    "ACCEL_BRIDGE_SAMPLES", "ACCEL_DELAY_SAMPLES", "ACCEL_FIT_WARN_PERCENT", "ACCEL_MIN_STRETCH_S",
    "ACCEL_STAMP_TOL_S", "AXES", "CONFIGS", "DT_S", "FREQ_ERROR_WARN_DB", "HEAVE_SENSORS", "MOVED_BAND_HZ",
    "MOVED_RATIO_MIN", "OUTPUT_OF_AXIS", "STATIC_GAIN", "STICK_OF_AXIS", "SYSTEMID_MAX_HZ", "AxisConfig",
    "AxisRecord", "AxisResult", "Identification", "LogError", "apply_models", "default_converter", "detect_axes",
    "extract_axis",
    "identify_log", "identify_record", "identify_session", "output_excitation", "public", "read_log",
    "systemid_window",
]

#: Samples (from the start of the record) whose input must vary for the accelerometer's delay to be
#: chosen (on their first :data:`sysid.structure.GRID_SAMPLES`).
ACCEL_DELAY_SAMPLES = 3000


# ----------------------------------------------------------------------
# One session
# ----------------------------------------------------------------------
def identify_session(u, y, axis: str, params=None, order=None, nk=None, prefilter="paper-defaults",
                     prefilter_mode: str = "consistent", dt_s: float = DT_S, n_init: int = 50,
                     delay=None, y_accel=None, accel_delay=None, prefit: StructuredOE | None = None) -> dict:
    """All steps of the method on one record; returns a JSON-ready dict.

    ``y_accel`` (heave only): the vertical acceleration on the same grid; then the
    constrained fit is the joint fit of height and acceleration and the
    height-only fit is reported as ``parameters_height_only``. ``prefit``: the
    constrained fit of exactly this record, if the caller has it (one session).
    """
    cfg = CONFIGS[axis]
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    if u.size < 100:
        raise LogError(f"{axis}: record too short ({u.size} samples = {u.size * dt_s:.1f} s; need >= 2 s)")
    if np.ptp(u) <= 1e-12 * max(1.0, np.max(np.abs(u))):
        raise LogError(f"{axis}: the input is constant over the record: nothing excites the dynamics")
    na, nb = order or cfg.order
    nk = cfg.nk if nk is None else nk
    spec = axis if prefilter == "paper-defaults" else prefilter
    pf = Prefilter(spec if isinstance(spec, (str, PrefilterSpec)) else axis, fs_hz=1 / dt_s, mode=prefilter_mode)
    uf, yf = pf.apply(u, y)
    out: dict = {}
    arx = ARX(na=na, nb=nb, nk=nk, fit_offset=True, dt_s=dt_s).fit(uf, yf)
    y_arx = arx.simulate(u, y_measured=y, n_init=n_init)
    # the H(z) simulation runs on the raw input; its offset c is the filtered-data one (DC gain of F is 1)
    out["discrete"] = {"num": arx.num_.tolist(), "den": arx.den_.tolist(), "dt_s": dt_s, "na": na, "nb": nb,
                       "nk": nk, "offset": arx.offset_}
    out["rms_error_arx"] = rms(y, y_arx) * cfg.output_scale
    out["fit_percent_arx"] = fit_percent(y, y_arx)
    theta0 = None
    try:
        num_s, den_s = d2c_tf(arx.num_, arx.den_, dt_s)
        out["continuous"] = {"num": num_s.tolist(), "den": den_s.tolist()}
        try:
            simp = simplify_tf(num_s, den_s, cfg.kind)
            out["simplified"] = _jsonable(simp)
            if cfg.kind == "two_second_order":
                theta0 = [simp["K1"], simp["K2"], simp["K5"], simp["K6"]]
        except IdentificationError as exc:
            out["simplified"] = {"error": str(exc)}
    except D2CError as exc:
        out["continuous"] = {"error": str(exc)}
        out["simplified"] = {"error": "no continuous model to simplify"}
    if prefit is not None:
        oe = prefit
    else:
        oe = StructuredOE(kind=cfg.kind, dt_s=dt_s, nk="auto" if delay is None else delay, theta0=theta0).fit(u, y)
    height_only = None
    method = "output error, variable projection"
    if axis == "heave" and y_accel is not None:
        height_only = oe
        oe, out["accel"] = _heave_joint(oe, u, y, np.asarray(y_accel, float), dt_s, accel_delay, n_init)
        method = "output error on height and vertical acceleration jointly, variable projection"
    num_c, den_c = oe.tf()
    out["constrained"] = {"form": "K/(s*(s+a))" if cfg.kind == "integrator_pole"
                          else "K3K4/((s^2+K1*s+K2)*(s^2+K5*s+K6))",
                          "num": num_c.tolist(), "den": den_c.tolist(), "coefficients": oe.params_,
                          "std": oe.std_, "delay_samples": oe.nk_,
                          "trim_offset": {k: oe.linear_[k] for k in ("input_offset", "output_offset")
                                          if k in oe.linear_},
                          "method": method}
    # Table 1's RMS error: simulation from the input with the initial state fitted to the first 50 points
    y_sim = oe.simulate(u, y_measured=y, n_init=n_init)
    out["rms_error"] = rms(y, y_sim) * cfg.output_scale
    out["fit_percent"] = fit_percent(y, y_sim)
    out["rms_error_fit"] = oe.residual_std_ * cfg.output_scale
    out["rms_error_unit"] = cfg.output_unit
    out["parameters"], out["parameters_paper_method"] = physical.from_fit(axis, oe, out.get("simplified"), params)
    if axis == "heave":
        if height_only is not None:
            test = nested_mode_test(u, y, height_only.nk_, full=height_only, dt_s=dt_s)
            out["parameters_height_only"] = physical.heave_height_params(
                physical.from_fit(axis, height_only, None, params)[0], height_only, test)
            out["compliance_test_height_only"] = test
            out["parameters"][STATIC_GAIN] = physical.static_gain(oe)
        else:
            out["compliance_test"] = nested_mode_test(u, y, oe.nk_, full=oe, dt_s=dt_s)
            out["parameters"] = physical.heave_height_params(out["parameters"], oe, out["compliance_test"])
            if not out["compliance_test"]["resolved"]:
                out["constrained"]["std"] = dict(out["constrained"]["std"], K=float("inf"), K5=float("inf"),
                                                 K6=float("inf"))
    # over which band does the fit hold: empirical response and coherence against the constrained model
    out["frequency_check"] = freqresp.check(u, y, num_c, den_c, dt_s=dt_s, delay_samples=oe.nk_,
                                            integrating=cfg.kind == "integrator_pole")
    out["_y_arx"] = y_arx
    out["_y_fit"] = y_sim
    out["_model"] = oe
    return out


def _heave_joint(oe_h: StructuredOE, u, y, a, dt_s, accel_delay, n_init):
    """The heave structure fitted to height and acceleration; returns (height model, accel report).

    The noise level of each channel (its weight) is the residual RMS of that
    channel's own output-error fit; the acceleration-only fit also gives the
    start and, unless ``accel_delay`` fixes it, the accelerometer's delay.
    """
    oe_a = StructuredOE(kind="two_second_order_accel", dt_s=dt_s, nk="auto" if accel_delay is None else accel_delay,
                        theta0=oe_h.theta_).fit(u, a)
    sig_h = max(oe_h.residual_std_, 1e-9)
    sig_a = max(oe_a.residual_std_, 1e-9)
    joint = HeaveJointOE(dt_s=dt_s, nk_h=oe_h.nk_, nk_a=oe_a.nk_, sigma_h_m=sig_h, sigma_a_m_s2=sig_a,
                         theta0=oe_a.theta_).fit(u, y, a)
    acc_model = joint.accel_model()
    a_sim = acc_model.simulate(u, y_measured=a, n_init=n_init)
    rep = {"stream": "vertical acceleration (up), m/s^2", "delay_samples": oe_a.nk_,
           "rms_error": rms(a, a_sim), "rms_error_fit": joint.residual_std_a_, "rms_error_unit": "m/s^2",
           "fit_percent": fit_percent(a, a_sim), "noise_weights": {"height_m": sig_h, "accel_m_s2": sig_a},
           "chi2_per_dof": joint.chi2_per_dof_,
           "accel_only": {"coefficients": oe_a.params_, "std": oe_a.std_}}
    return joint.height_model(), rep


def _jsonable(d: dict) -> dict:
    res = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        res[k] = v
    return res


# ----------------------------------------------------------------------
# Sessions and the whole log
# ----------------------------------------------------------------------
def identify_record(rec: AxisRecord, sessions: int = 1, params=None, order=None, nk=None,
                    prefilter_mode: str = "consistent", keep_signals: bool = False, delay=None,
                    prefilter="paper-defaults") -> dict:
    """Identify one axis, optionally split into ``sessions`` equal sections (Table 2)."""
    if sessions < 1:
        raise IdentificationError(f"--sessions must be >= 1, got {sessions}")
    n = rec.u.size
    if rec.u.size < 100:
        raise LogError(f"{rec.axis}: record too short ({n} samples = {n * DT_S:.1f} s; need >= 2 s)")
    prefit = None
    if delay is None:
        # The input-to-output delay is a property of the data path, not of a session:
        # choose it once on the whole record (output error at 0..3 samples).
        cfg = CONFIGS[rec.axis]
        if np.ptp(rec.u) <= 0:
            raise LogError(f"{rec.axis}: the input is constant over the record: nothing excites the dynamics")
        # (on the whole record: a one-minute window picked a wrong delay on a 120 s pitch log, and one
        # sample of delay biases K and a by ~13 %)
        whole = StructuredOE(kind=cfg.kind, dt_s=DT_S, nk="auto").fit(rec.u, rec.y)
        delay = whole.nk_
        if sessions == 1:
            prefit = whole  # the one session is the record: its fit is this one
    else:
        whole = None
    delay_a = None
    if rec.y_accel is not None and sessions > 1:
        # the accelerometer's delay, once per record too (its latency need not be the tracker's; one
        # session chooses it itself); the compliance mode turns ~90 deg per sample, so the start of
        # the record decides it clearly
        m = min(n, ACCEL_DELAY_SAMPLES)
        delay_a = choose_accel_delay(rec.u[:m], rec.y_accel[:m], DT_S)
    edges = np.linspace(0, n, sessions + 1).astype(int)
    if np.min(np.diff(edges)) < 100:
        raise LogError(f"{rec.axis}: {n} samples ({n * DT_S:.1f} s) are too few for {sessions} sessions "
                       "(each needs >= 2 s)")
    sess, skipped = [], []
    stops = diagnose.end_stops(rec.axis, params)
    for i in range(sessions):
        sl = slice(edges[i], edges[i + 1])
        if sessions > 1:
            idle = diagnose.excitation_gate(diagnose.input_power(rec.u[sl], stops, DT_S), CONFIGS[rec.axis].input_unit,
                                            rec.axis)
            if np.ptp(rec.u[sl]) <= 1e-12 * max(1.0, float(np.max(np.abs(rec.u[sl])))) or idle:
                skipped.append({"session": i + 1, "t_s": [float(rec.t_s[sl][0]), float(rec.t_s[sl][-1])],
                                "reason": "idle: " + (idle[0]["message"] if idle else "the input is constant")})
                continue
        r = identify_session(rec.u[sl], rec.y[sl], rec.axis, params=params, order=order, nk=nk,
                             prefilter_mode=prefilter_mode, delay=delay, prefilter=prefilter,
                             y_accel=None if rec.y_accel is None else rec.y_accel[sl], accel_delay=delay_a,
                             prefit=prefit)
        r["t_s"] = [float(rec.t_s[sl][0]), float(rec.t_s[sl][-1])]
        if keep_signals:
            r["_t"], r["_u"], r["_y"] = rec.t_s[sl], rec.u[sl], rec.y[sl]
        sess.append(r)
    if not sess:
        raise LogError(f"{rec.axis}: every one of the {sessions} sessions is idle (" + skipped[0]["reason"] + ")")
    sessions = len(sess)
    first = sess[0]
    # transfer functions, forms and the frequency check: of the first session (parameters: all sessions)
    result = {k: first[k] for k in ("discrete", "continuous", "simplified", "constrained", "frequency_check")}
    result["parameters"] = _aggregate(sess, "parameters")
    if "parameters_height_only" in first:
        result["parameters_height_only"] = _aggregate(sess, "parameters_height_only")
    if "accel" in first:
        acc = {k: v for k, v in first["accel"].items() if k not in ("rms_error", "fit_percent")}
        acc["rms_error"] = float(np.sqrt(np.mean(np.array([s["accel"]["rms_error"] for s in sess]) ** 2)))
        acc["fit_percent"] = float(np.mean([s["accel"]["fit_percent"] for s in sess]))
        result["accel"] = acc
    if rec.axis == "heave":
        result["heave_sensors"] = "height+accel" if rec.y_accel is not None else "height"
        for key in ("compliance_test", "compliance_test_height_only"):
            if key in first:
                tests = [s[key] for s in sess]
                n_res = int(sum(t["resolved"] for t in tests))
                # resolved only where every session resolves it (the statistic shown is the first session's)
                result[key] = dict(first[key], sessions_resolved=n_res, resolved=n_res == len(sess))
    paper_names = list(first["parameters_paper_method"].keys())
    pm = {}
    for name in paper_names:
        vals = np.array([s["parameters_paper_method"].get(name, np.nan) for s in sess], float)
        pm[name] = {"mean": float(np.nanmean(vals)), "std": float(np.nanstd(vals, ddof=1)) if sessions > 1 else None}
    result["parameters_paper_method"] = pm
    rmss = np.array([s["rms_error"] for s in sess])
    result["rms_error"] = float(np.sqrt(np.mean(rmss**2)))
    result["rms_error_unit"] = first["rms_error_unit"]
    result["fit_percent"] = float(np.mean([s["fit_percent"] for s in sess]))
    result["rms_error_arx"] = float(np.sqrt(np.mean(np.array([s["rms_error_arx"] for s in sess]) ** 2)))
    result["fit_percent_arx"] = float(np.mean([s["fit_percent_arx"] for s in sess]))
    result["sessions"] = [
        {"t_s": s["t_s"], "rms_error": s["rms_error"], "rms_error_arx": s["rms_error_arx"],
         "fit_percent": s["fit_percent"], "parameters": {k: v[0] for k, v in s["parameters"].items()},
         **({"rms_error_accel": s["accel"]["rms_error"]} if "accel" in s else {}),
         "parameters_std": {k: v[1] for k, v in s["parameters"].items()}}
        for s in sess
    ]
    if skipped:
        result["sessions_skipped"] = skipped
    result["delay_samples"] = int(delay)
    result["data"] = rec.report
    judge(result, rec, whole, delay, params, order, nk, prefilter_mode, prefilter)
    result["warnings"] = warnings_of(result)
    result["_sessions"] = sess
    return result


def _aggregate(sess: list, key: str) -> dict:
    """``{name: (value, std)}`` per session -> ``{name: {"mean", "std", "std_source"}}`` (Table 2's form).

    A parameter undetermined (std inf) in any session stays undetermined: the spread of
    values that are each where a flat fit happened to stop is not an uncertainty.
    """
    out = {}
    for name in sess[0][key]:
        vals = np.array([s[key][name][0] for s in sess], float)
        stds = np.array([s[key][name][1] for s in sess], float)
        if not np.all(np.isfinite(stds)):
            out[name] = {"mean": float(vals.mean()), "std": float("inf"), "std_source": "undetermined"}
        elif len(sess) > 1:
            out[name] = {"mean": float(vals.mean()), "std": float(vals.std(ddof=1)), "std_source": "sessions"}
        else:
            out[name] = {"mean": float(vals[0]), "std": float(stds[0]), "std_source": "covariance"}
    return out


def identify_log(path_or_log, axis: str = "auto", sessions: int = 1, params=None, order=None, nk=None,
                 converter=None, prefilter_mode: str = "consistent", keep_signals: bool = False,
                 delay=None, window_s=None, prefilters=None, heave_sensors: str = "auto", sysid=None,
                 input=None, channels=None) -> Identification:
    """Identify the axes of a log. Returns an :class:`sysid.result.Identification`: its ``axes`` by name, each an
    :class:`sysid.result.AxisResult` (parameters with value, std and status; sessions; the whole record of
    :func:`identify_record`); ``to_dict()`` is the JSON of ``heli-sitl identify --json``.

    ``path_or_log``: any log the log layer reads (:func:`flightlog.read_log`), an already-read tlog
    dict, or a :class:`flightlog.FlightRecord`; ``sysid``, ``input``, ``channels`` choose the vehicle,
    the stick source and the channel map there.

    ``prefilters``: ``{axis: PrefilterSpec}`` replacing the paper's defaults
    (:data:`sysid.prefilter.PAPER_PREFILTERS`) for those axes. ``heave_sensors``
    (:data:`HEAVE_SENSORS`): ``height`` is the paper's experiment (tracker only);
    ``height+accel`` also fits the IMU's vertical acceleration and fails when the
    log has none; ``auto`` (default) uses the acceleration when it is there.
    """
    check_heave_sensors(heave_sensors)
    if params is None:
        params = default_params()
    log = read_log(path_or_log, params=params, sysid=sysid, input=input, channels=channels)
    auto_window = None
    if window_s is None:
        window_s = auto_window = systemid_window(log)
    assessment = capability.assess(log, window_s)  # the one answer log info gives too
    if not assessment["usable"] and assessment["span_s"] is not None:  # (no signals: named below, per axis)
        raise LogError(assessment["identify"]["reason"])
    recs = {}
    if axis == "auto":
        skipped = []
        for ax in detect_axes(log, params):
            rec = extract_axis(log, ax, params=params, converter=converter, window_s=window_s,
                               heave_sensors=heave_sensors)
            ratio = output_excitation(rec)
            if ratio >= MOVED_RATIO_MIN:
                recs[ax] = rec
            else:
                skipped.append(f"{ax} ({ratio:.2g}x)")
        if not recs:
            raise LogError("no axis's output moved with its input: the stick moved on " + ", ".join(skipped)
                           + f" but the output's power below {MOVED_BAND_HZ:g} Hz is not >= {MOVED_RATIO_MIN:g}x "
                           "the tracker-noise floor (axis locked on a stand, or excitation too small)")
    else:
        rec = extract_axis(log, axis, params=params, converter=converter, window_s=window_s,
                           heave_sensors=heave_sensors)
        if np.ptp(rec.u) == 0:
            raise LogError(f"{axis}: the stick ({rec.report['input']['stream']}) is constant over the record: nothing "
                           "excites the dynamics (if the sticks are on other channels, give --channels R,P,C,Y or a "
                           "preset)")
        ratio = output_excitation(rec)
        if ratio < MOVED_RATIO_MIN:
            msg, fld = CONFIGS[axis].output
            raise LogError(f"{axis}: the output {msg}.{fld} did not move with the input: its power below "
                           f"{MOVED_BAND_HZ:g} Hz is {ratio:.2g}x the tracker-noise floor (need >= "
                           f"{MOVED_RATIO_MIN:g}x); is the axis locked on a stand, or the excitation too small? "
                           "A fit would be noise")
        recs[axis] = rec
    window = None
    if auto_window is not None:
        window = {"s": list(auto_window), "reason": (
            f"ArduPilot SYSTEMID's chirp up to {SYSTEMID_MAX_HZ:g} Hz ({log.meta['systemid']['source']}): above it "
            "the attitude response is a few hundredths of a degree, and the held-out stretch, the sweep's end, "
            "would judge the model on noise and drift; give --window T0,T1 to choose another")}
    axes = {}
    for ax, rec in recs.items():
        rec.report["_assessment"] = assessment
        r = identify_record(rec, sessions=sessions, params=params, order=order, nk=nk, prefilter_mode=prefilter_mode,
                            keep_signals=keep_signals, delay=delay,
                            prefilter=(prefilters or {}).get(ax, "paper-defaults"))
        r["output_excitation"] = output_excitation(rec)
        axes[ax] = AxisResult.from_record(ax, r)
    return Identification(axes=axes, assessment=assessment, window=window)


# ----------------------------------------------------------------------
# Applying identified models to another run (Table 1's coupled experiment)
# ----------------------------------------------------------------------
def apply_models(models, path_or_log, params=None, converter=None, n_init: int = 50,
                 window_s=None, sysid=None, input=None, channels=None) -> dict:
    """Simulate previously identified single-axis models on another log's inputs.

    ``models``: an :class:`sysid.result.Identification` of :func:`identify_log`, its ``axes``, or the ``"axes"``
    of its JSON (``identify --json``).
    Each axis's constrained structure is driven by that axis's input only;
    the initial state is fitted to the first ``n_init`` samples. Returns the
    RMS error per axis (the coupled experiment of Table 1).
    """
    if params is None:
        params = default_params()
    log = read_log(path_or_log, params=params, sysid=sysid, input=input, channels=channels)
    if isinstance(models, Identification):
        models = models.axes
    out = {}
    for ax, res in models.items():
        if isinstance(res, AxisResult):
            res = res.record
        cfg = CONFIGS[ax]
        rec = extract_axis(log, ax, params=params, converter=converter, window_s=window_s)
        con = res["constrained"]
        oe = StructuredOE(kind=cfg.kind, dt_s=DT_S)
        coef = con["coefficients"]
        if any(v is None for v in coef.values()):
            out[ax] = {"rms_error": None, "fit_percent": None, "rms_error_unit": cfg.output_unit,
                       "reason": "not applied: the physical structure's coefficients were withheld where it was "
                                 "identified (" + "; ".join(sorted(set((con.get("withheld") or {}).values()))) + ")",
                       "_t": rec.t_s, "_y": rec.y, "_y_sim": np.full(rec.y.size, np.nan)}
            continue
        oe.theta_ = np.array([coef["a"]] if cfg.kind == "integrator_pole"
                             else [coef["K1"], coef["K2"], coef["K5"], coef["K6"]])
        oe.gain_ = coef["K"]
        oe.nk_ = int(con.get("delay_samples", 0))
        oe.linear_ = {k: float(v) for k, v in con.get("trim_offset", {}).items()}
        why = diagnose.unstable_reason(growth_per_s(cfg.kind, coef), rec.u.size * DT_S)
        if why:
            out[ax] = {"rms_error": None, "fit_percent": None, "rms_error_unit": cfg.output_unit,
                       "reason": f"not applied: {why}; identify a stable model first", "_t": rec.t_s, "_y": rec.y,
                       "_y_sim": np.full(rec.y.size, np.nan)}
            continue
        y_sim = oe.simulate(rec.u, y_measured=rec.y, n_init=n_init)
        out[ax] = {"rms_error": rms(rec.y, y_sim) * cfg.output_scale, "rms_error_unit": cfg.output_unit,
                   "fit_percent": fit_percent(rec.y, y_sim), "_t": rec.t_s, "_y": rec.y, "_y_sim": y_sim}
    return out
