"""The paper's SISO identification pipeline on a tlog (section 4), step by step.

``identify_log(path_or_log, axis=...)`` reads the stick input and the tracker
output of a tlog onto one 50 Hz time base (:func:`extract_axis`), splits it
into sessions, and for each session runs

1. the Butterworth pre-filter (:mod:`sysid.prefilter`, consistent on input and output),
2. the direct least-squares ARX fit of order (na, nb) (:mod:`sysid.arx`),
3. the least-squares initial condition and simulation of ``H(z)`` (Table 1's RMS error),
4. the matrix-log ZOH conversion to ``H(s)`` (:mod:`sysid.d2c`),
5. the paper's simplification to the physical structure (:func:`sysid.structure.simplify_tf`),
6. the constrained output-error fit of that structure (:class:`sysid.structure.StructuredOE`),
7. the physical parameters (:mod:`sysid.physical`),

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
is the vehicle's mapping from the parameter file (:func:`default_converter`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

import flightlog
from flightlog import FlightRecord, LogFormatError, capability
from sitl.sensors import FRAME_S
from sitl.sticks import sticks_arrays_to_commands
from sysid import diagnose, freqresp, physical
from sysid.arx import ARX, IdentificationError, fit_percent, rms
from sysid.d2c import D2CError, d2c_tf
from sysid.prefilter import Prefilter, PrefilterSpec
from sysid.structure import HeaveJointOE, StructuredOE, choose_accel_delay, delta_method, nested_mode_test, simplify_tf

AXES = ("roll", "pitch", "yaw", "heave")
DT_S = FRAME_S
#: Samples (from the start of the record) whose input must vary for the accelerometer's delay to be
#: chosen (on their first :data:`sysid.structure.GRID_SAMPLES`).
ACCEL_DELAY_SAMPLES = 3000
#: What the heave identification fits: ``auto`` uses the IMU's vertical acceleration when the log has it.
HEAVE_SENSORS = ("auto", "height", "height+accel")


class LogError(IdentificationError):
    """The log lacks what the identification needs (message names it)."""


@dataclass(frozen=True)
class AxisConfig:
    """What the identification of one axis reads and fits."""

    axis: str
    channel_key: str  # parameter naming the RC channel
    output: tuple[str, str]  # (message, field)
    kind: str
    order: tuple[int, int]
    nk: int
    output_unit: str
    output_scale: float  # report RMS in output_unit: y_report = y * output_scale
    input_unit: str


CONFIGS = {
    "roll": AxisConfig("roll", "sticks.ch_roll", ("ATTITUDE", "roll"), "integrator_pole", (2, 2), 1, "deg",
                       180 / math.pi, "m"),
    "pitch": AxisConfig("pitch", "sticks.ch_pitch", ("ATTITUDE", "pitch"), "integrator_pole", (2, 2), 1, "deg",
                        180 / math.pi, "m"),
    "yaw": AxisConfig("yaw", "sticks.ch_yaw", ("ATTITUDE", "yaw"), "integrator_pole", (2, 2), 1, "deg",
                      180 / math.pi, "N m"),
    "heave": AxisConfig("heave", "sticks.ch_collective", ("LOCAL_POSITION_NED", "z"), "two_second_order", (4, 4), 1,
                        "m", 1.0, "deg"),
}

# ----------------------------------------------------------------------
# Stick mapping (pluggable)
# ----------------------------------------------------------------------
#: The record's stick signal per axis, and the command the model takes from it.
STICK_OF_AXIS = {"roll": "stick_roll", "pitch": "stick_pitch", "yaw": "stick_yaw", "heave": "stick_collective"}
_COMMAND_OF_AXIS = {"roll": "delta_phi_m", "pitch": "delta_theta_m", "heave": "delta_o_deg", "yaw": "M_dpsi_stick_Nm"}
#: The record's output signal per axis.
OUTPUT_OF_AXIS = {"roll": "roll_rad", "pitch": "pitch_rad", "yaw": "yaw_rad", "heave": "z_I_m"}


def default_converter(params=None) -> Callable[[str, np.ndarray], np.ndarray]:
    """Normalised stick to the model's pilot command units, per axis (see the module table).

    The vehicle's own mapping, :func:`sitl.sticks.sticks_arrays_to_commands`, with the
    parameter file's ``[sticks]`` throws; for yaw the tail moment commanded by the yaw
    stick alone (net of the revo mix that cancels the motor torque).
    """
    p = params if params is not None else _default_params()

    def convert(axis, stick):
        if axis not in _COMMAND_OF_AXIS:
            raise IdentificationError(f"unknown axis {axis!r}; one of {AXES}")
        s = np.asarray(stick, float)
        z = np.zeros_like(s)
        args = {"roll": (s, z, z, z), "pitch": (z, s, z, z), "heave": (z, z, s, z), "yaw": (z, z, z, s)}[axis]
        return np.asarray(sticks_arrays_to_commands(*args, p)[_COMMAND_OF_AXIS[axis]], float)

    return convert


# ----------------------------------------------------------------------
# Reading the log onto one time base (through the log layer)
# ----------------------------------------------------------------------
def read_log(path_or_log, params=None, **options) -> FlightRecord:
    """Any log the log layer reads (:func:`flightlog.read_log`: tlog, DataFlash, ULog, CSV, a tlog dict, a record).

    ``options``: ``sysid``, ``input``, ``channels`` of :func:`flightlog.read_log`.
    """
    try:
        return flightlog.read_log(path_or_log, params=params, **options)
    except LogFormatError as exc:
        raise LogError(str(exc)) from None


@dataclass
class AxisRecord:
    """One axis on the 50 Hz grid: time (s), input (command units), output (rad or m)."""

    axis: str
    t_s: np.ndarray
    u: np.ndarray
    y: np.ndarray
    report: dict = field(default_factory=dict)
    y_accel: np.ndarray | None = None  # heave: vertical acceleration (up), m/s^2, when the log has an IMU


def _check_heave_sensors(heave_sensors: str) -> None:
    if heave_sensors not in HEAVE_SENSORS:
        raise IdentificationError(f"heave sensors must be one of {HEAVE_SENSORS}, got {heave_sensors!r}")


#: Below this fit of the vertical acceleration (%) the joint heave fit is flagged (stand records: 92-94 %).
ACCEL_FIT_WARN_PERCENT = 50.0
#: The IMU's samples must lie within this of the tracker's grid points (s): the fit does not model a
#: fractional delay, and at the 12 Hz compliance mode 5 ms of offset already biases K6 by ~12 %.
ACCEL_STAMP_TOL_S = 0.001
#: Isolated missing IMU samples (runs of at most this many grid points) are bridged by interpolation;
#: longer holes end a stretch, and the joint fit uses the longest stretch without them.
ACCEL_BRIDGE_SAMPLES = 2
#: The joint fit needs a stretch of complete IMU data at least this long (s).
ACCEL_MIN_STRETCH_S = 20.0


def _stream_report(grid_rep: dict) -> dict:
    """The grid's report of one signal in the form identify's output has (``stream``, ``samples``, ...)."""
    out = {"stream": grid_rep["source"], "samples": grid_rep["samples"], "rate_hz": grid_rep["rate_hz"],
           "stamps": grid_rep["stamps"]}
    for k in ("non_finite", "out_of_order", "duplicates", "gaps", "longest_gap_s", "antialias_hz", "splits_s",
              "missing", "stamp_offset_ms"):
        if k in grid_rep:
            out[k] = grid_rep[k]
    out["median_period_s"] = 1.0 / grid_rep["rate_hz"] if grid_rep["rate_hz"] > 0 else float("inf")
    return out


def _accel_stretch(a_g, grid_t, dt_s):
    """Bridge isolated holes of the IMU on the grid and pick the longest complete stretch.

    Returns ``(a, (i0, i1), why)``: the acceleration with short holes interpolated, the index range
    of the longest stretch without longer holes, and ``why`` (None, or why the IMU cannot be used).
    """
    miss = ~np.isfinite(a_g)
    if miss.all():
        return None, (0, 0), "no IMU sample lies on the tracker's grid"
    a = a_g.copy()
    runs = []
    m = np.concatenate([[False], miss, [False]]).astype(int)
    d = np.diff(m)
    for s0, s1 in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
        runs.append((s0, s1))
    long_holes = np.zeros(a.size, bool)
    ok = ~miss
    for s0, s1 in runs:
        if s1 - s0 <= ACCEL_BRIDGE_SAMPLES and s0 > 0 and s1 < a.size:
            a[s0:s1] = np.interp(grid_t[s0:s1], grid_t[ok], a_g[ok])
        else:
            long_holes[s0:s1] = True
    stretches = flightlog.grid._runs(~long_holes)
    i0, i1 = stretches[0]
    if (i1 - i0) * dt_s < ACCEL_MIN_STRETCH_S:
        return None, (int(i0), int(i1)), (f"the longest stretch with the IMU complete is {(i1 - i0) * dt_s:.1f} s "
                                          f"(holes of more than {ACCEL_BRIDGE_SAMPLES} samples cut it); the joint fit "
                                          f"needs {ACCEL_MIN_STRETCH_S:g} s")
    return a, (int(i0), int(i1)), None


def _accel_checks(rep, a_g):
    """Why the IMU's vertical acceleration on the grid cannot be used (None if it can)."""
    name = rep["stream"]
    if rep["samples"] < 2:
        return f"{name}: {rep['samples']} sample(s)"
    fin = a_g[np.isfinite(a_g)]
    if fin.size and np.ptp(fin) == 0:
        return f"{name} is constant ({fin[0]:.4g} m/s^2): a dead sensor, not used"
    if rep["median_period_s"] > 1.5 * DT_S:
        return f"{name} is at {rep['rate_hz']:.3g} Hz; the fit needs it at the tracker's {1 / DT_S:.3g} Hz"
    if rep.get("stamp_offset_ms", 0.0) > 1e3 * ACCEL_STAMP_TOL_S:
        return (f"{name} stamps lie {rep['stamp_offset_ms']:.3g} ms (median) off the tracker's grid; the compliance "
                f"fit needs them within {1e3 * ACCEL_STAMP_TOL_S:g} ms (a fractional delay is not modelled)")
    return None


def extract_axis(log, axis: str, params=None, converter=None, dt_s: float = DT_S, window_s=None,
                 heave_sensors: str = "auto") -> AxisRecord:
    """Input and output of ``axis`` on one time base of period ``dt_s``, through :func:`flightlog.to_grid`.

    ``log`` is anything :func:`read_log` takes. The grid starts on an output
    stamp; the stick is held (as the vehicle applies it), the output
    interpolated (anti-alias filtered first when it is much faster than the
    grid), short gaps bridged and reported; when a long gap splits the
    record, the longest segment is used and the split reported
    (``record.report["grid"]``). ``window_s = (t0, t1)``: only that part of
    the record (record clock, s).
    """
    if axis not in CONFIGS:
        raise IdentificationError(f"unknown axis {axis!r}; one of {AXES}")
    rec = read_log(log, params=params)
    converter = converter or default_converter(params)
    stick, out = STICK_OF_AXIS[axis], OUTPUT_OF_AXIS[axis]
    if out not in rec:
        msg, fld = CONFIGS[axis].output
        raise LogError(f"the log has no {msg}.{fld} (or equivalent) output: the {axis} output is missing")
    if stick not in rec:
        tried = "; ".join(rec.meta.get("input_tried", [])) or "no stick input in the log"
        raise LogError(f"the {axis} input is missing ({tried})")
    accel = axis == "heave" and heave_sensors != "height" and "accel_z_B_m_s2" in rec
    try:
        g = flightlog.to_grid(rec, [stick, out], dt_s=dt_s, window_s=window_s, anchor=out,
                              nearest=("accel_z_B_m_s2",) if accel else (), nearest_tol_s=ACCEL_STAMP_TOL_S,
                              optional=("accel_z_B_m_s2",) if accel else ())
    except LogFormatError as exc:
        raise LogError(str(exc)) from None
    full_n = g.n
    grid_rep = {"dt_s": dt_s, "samples": int(g.n), "duration_s": float(g.n * dt_s), "t0_s": float(g.t_s[0])}
    if len(g.segments) > 1:
        grid_rep["segments_s"] = [[float(g.t_s[i0]), float(g.t_s[i1 - 1])] for i0, i1 in sorted(g.segments)]
        grid_rep["note"] = g.gap_summary() + "; the longest is used"
    seg = g.longest_segment() if g.segments and len(g.segments) > 1 else g
    if seg.n < 2:
        raise LogError("input and output do not overlap in time")
    grid_rep.update(samples=int(seg.n), duration_s=float(seg.n * dt_s), t0_s=float(seg.t_s[0]))
    y = seg[out]
    if axis == "heave":
        y = -y  # height up, m
    u = converter(axis, seg[stick])
    report = {"input": _stream_report(g.report[stick]), "output": _stream_report(g.report[out]), "grid": grid_rep,
              "record": {"format": rec.meta.get("format"), "input": rec.meta.get("input"),
                         "channels": rec.meta.get("channels"), "vehicle_sysid": rec.meta.get("vehicle_sysid")}}
    if full_n != seg.n:
        report["grid"]["samples_in_record"] = int(full_n)
    t, a_g = seg.t_s, None
    if axis == "heave":
        _check_heave_sensors(heave_sensors)
        why = None
        if heave_sensors != "height":
            if "accel_z_B_m_s2" not in rec:
                why = "the log has no HIGHRES_IMU or SCALED_IMU (or equivalent) vertical acceleration"
            else:
                rep_a = _stream_report(g.report["accel_z_B_m_s2"])
                raw = seg["accel_z_B_m_s2"]
                why = _accel_checks(rep_a, raw)
                if why is None:
                    a_g, (i0, i1), why = _accel_stretch(-raw, t, dt_s)  # up, m/s^2
                if why is None:
                    rep_a["used"] = "IMU over the whole record"
                    if (i0, i1) != (0, seg.n):
                        # the joint fit needs the IMU at every point: cut the record to where it is complete
                        t, u, y, a_g = t[i0:i1], u[i0:i1], y[i0:i1], a_g[i0:i1]
                        report["grid"].update(samples=int(i1 - i0), duration_s=float((i1 - i0) * dt_s),
                                              t0_s=float(t[0]))
                        rep_a["used"] = (f"IMU over {t[0]:.2f}-{t[-1]:.2f} s, the longest stretch where it is "
                                         "complete (the record is cut to it)")
                    bridged = int(np.sum(~np.isfinite(raw[i0:i1])))
                    if bridged:
                        rep_a["used"] += f"; {bridged} isolated missing sample(s) interpolated"
                    report["accel"] = rep_a
                else:
                    a_g = None
                    report["accel"] = dict(rep_a, unused=why)
        if why is not None:
            if heave_sensors == "height+accel":
                raise LogError(f"heave: --heave-sensors height+accel, but {why}")
            report["accel_missing"] = why
    return AxisRecord(axis, t, np.asarray(u, float), np.asarray(y, float), report, y_accel=a_g)


def detect_axes(log, params=None) -> list[str]:
    """Axes whose stick moved (more than 2 % of its throw) and whose output is logged."""
    rec = read_log(log, params=params)
    found = [ax for ax in AXES if STICK_OF_AXIS[ax] in rec and OUTPUT_OF_AXIS[ax] in rec
             and np.ptp(rec[STICK_OF_AXIS[ax]].values) > (0.02 if ax == "heave" else 0.04)]
    if not found:
        raise LogError("no stick channel varies in this log (constant input): nothing to identify")
    return found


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
    out["parameters"], out["parameters_paper_method"] = _physical(axis, oe, out.get("simplified"), params)
    if axis == "heave":
        if height_only is not None:
            test = nested_mode_test(u, y, height_only.nk_, full=height_only, dt_s=dt_s)
            out["parameters_height_only"] = _heave_height_params(_physical(axis, height_only, None, params)[0],
                                                                 height_only, test)
            out["compliance_test_height_only"] = test
            out["parameters"][STATIC_GAIN] = _static_gain(oe)
        else:
            out["compliance_test"] = nested_mode_test(u, y, oe.nk_, full=oe, dt_s=dt_s)
            out["parameters"] = _heave_height_params(out["parameters"], oe, out["compliance_test"])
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


#: The heave static gain K3K4 / K6 (m/s^2 per deg): what the height determines even without the compliance.
STATIC_GAIN = "heave.K3K4_over_K6_m_per_s2_deg"
_UNRESOLVED = ("heave.K3K4_m_per_s4_deg", "effects.collective_compliance.K5_per_s",
               "effects.collective_compliance.K6_per_s2")


def _static_gain(oe: StructuredOE):
    """K3K4 / K6 of a heave fit whose compliance pair is resolved, with its delta-method std."""
    x = np.array([oe.params_["K"], oe.theta_[3]])
    cov = oe.cov_[np.ix_([0, 4], [0, 4])]
    g, c = delta_method(lambda v: v[0] / v[1], x, cov)
    return float(g[0]), float(np.sqrt(max(c[0, 0], 0.0)))


def _heave_height_params(params: dict, oe: StructuredOE, test: dict) -> dict:
    """Apply the compliance test to a height-only heave fit: when the pair is not resolved, K3K4, K5 and
    K6 are undetermined (std inf; their values are where the fit happened to stop) and the static gain
    comes from the reduced structure; else the static gain from the full fit."""
    out = dict(params)
    if test["resolved"]:
        out[STATIC_GAIN] = _static_gain(oe)
        return out
    for name in _UNRESOLVED:
        if name in out:
            out[name] = (out[name][0], float("inf"))
    out[STATIC_GAIN] = (test["reduced"]["K"], test["reduced_std"]["K"])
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


def _judge(result: dict, rec: AxisRecord, whole, delay: int, params, order, nk, prefilter_mode,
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
    growth = _growth_per_s(cfg.kind, con["coefficients"])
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


def _growth_per_s(kind: str, coefficients: dict) -> float:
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
                        _growth_per_s(cfg.kind, oe.params_)),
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


def _warnings(result: dict) -> list[str]:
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


def _jsonable(d: dict) -> dict:
    res = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        res[k] = v
    return res


def _physical(axis, oe: StructuredOE, simp, params):
    """Physical parameters {file name: (value, std)} from the constrained fit and from the paper's simplification."""
    K, a = oe.params_.get("K"), oe.params_.get("a")
    N = physical.NAMES
    paper: dict = {}
    if axis in ("roll", "pitch"):
        if params is None:
            return ({f"{axis}.K": (K, oe.std_["K"]), f"{axis}.a_per_s": (a, oe.std_["a"])},
                    {} if not simp or "K" not in simp else {f"{axis}.K": simp["K"], f"{axis}.a_per_s": simp["a"]})
        c = physical.moment_coefficients(params, axis)
        est = physical.inertia_from_integrator_pole(K, a, oe.cov_, c["M_delta_Nm_per_m"], c["M_rate_Nms_per_rad"])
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
        y = physical.yaw_parameters(K, a, oe.cov_)
        res = {N["I_zz"]: (y["I_zz"], y["I_zz_std"]), N["K_g"]: (y["K_g"], y["K_g_std"]),
               "yaw.K": (K, oe.std_["K"]), "yaw.a_per_s": (a, oe.std_["a"])}
        if simp and "K" in simp:
            yp = physical.yaw_parameters(simp["K"], simp["a"])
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
    _judge(result, rec, whole, delay, params, order, nk, prefilter_mode, prefilter)
    result["warnings"] = _warnings(result)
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
                 input=None, channels=None) -> dict:
    """Identify the axes of a log. Returns ``{"axes": {axis: result}, ...}`` (see :func:`identify_record`).

    ``path_or_log``: any log the log layer reads (:func:`flightlog.read_log`), an already-read tlog
    dict, or a :class:`flightlog.FlightRecord`; ``sysid``, ``input``, ``channels`` choose the vehicle,
    the stick source and the channel map there.

    ``prefilters``: ``{axis: PrefilterSpec}`` replacing the paper's defaults
    (:data:`sysid.prefilter.PAPER_PREFILTERS`) for those axes. ``heave_sensors``
    (:data:`HEAVE_SENSORS`): ``height`` is the paper's experiment (tracker only);
    ``height+accel`` also fits the IMU's vertical acceleration and fails when the
    log has none; ``auto`` (default) uses the acceleration when it is there.
    """
    _check_heave_sensors(heave_sensors)
    if params is None:
        params = _default_params()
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
    out = {"axes": {}, "assessment": assessment}
    if auto_window is not None:
        out["window"] = {"s": list(auto_window), "reason": (
            f"ArduPilot SYSTEMID's chirp up to {SYSTEMID_MAX_HZ:g} Hz ({log.meta['systemid']['source']}): above it "
            "the attitude response is a few hundredths of a degree, and the held-out stretch, the sweep's end, "
            "would judge the model on noise and drift; give --window T0,T1 to choose another")}
    for ax, rec in recs.items():
        rec.report["_assessment"] = assessment
        out["axes"][ax] = identify_record(rec, sessions=sessions, params=params, order=order, nk=nk,
                                          prefilter_mode=prefilter_mode, keep_signals=keep_signals,
                                          delay=delay, prefilter=(prefilters or {}).get(ax, "paper-defaults"))
        out["axes"][ax]["output_excitation"] = output_excitation(rec)
    return out


#: Of an ArduPilot SYSTEMID chirp, identify takes by default the part up to this frequency (Hz): it covers
#: three times the corners of roll (1.1 Hz), pitch (0.7 Hz) and yaw (2 Hz) of the model.
SYSTEMID_MAX_HZ = 3.0


def systemid_window(log) -> tuple[float, float] | None:
    """The window of a log's ArduPilot SYSTEMID chirp up to :data:`SYSTEMID_MAX_HZ` (``meta["systemid"]``,
    read from SIDD), or None when the log has none."""
    info = log.meta.get("systemid") if hasattr(log, "meta") else None
    if not info:
        return None
    t, f = np.asarray(info["t_s"], float), np.asarray(info["f_hz"], float)
    sel = t[f <= SYSTEMID_MAX_HZ]
    if sel.size < 2 or sel[-1] - sel[0] < 5.0:
        return None
    return float(sel[0]), float(sel[-1])


# An axis "moved" when the output's power below MOVED_BAND_HZ is at least MOVED_RATIO_MIN times what
# white tracker noise at the log's high-frequency floor would put there. On logs where the axis is
# locked (heave on the yaw stand) the ratio is 0.7-1.3; a useful excitation gives 3-30 and more.
MOVED_BAND_HZ = 1.0
MOVED_RATIO_MIN = 2.0
# the frequency check's model-vs-data magnitude error (RMS over the coherent band) above which we warn
FREQ_ERROR_WARN_DB = 6.0


def output_excitation(rec: "AxisRecord", dt_s: float = DT_S) -> float:
    """Output power below :data:`MOVED_BAND_HZ` over the tracker-noise floor (Welch PSD; floor: median
    PSD at >= 15 Hz, where the rigid body does not respond). ~1: the output did not move."""
    from scipy import signal  # noqa: PLC0415

    y = np.asarray(rec.y, float)
    if y.size < 100 or np.ptp(rec.u) <= 0 or not np.all(np.isfinite(y)):
        return float("inf")  # not judged here: identify_record names the real problem (too short, constant)
    y = signal.detrend(y)
    f, pyy = signal.welch(y, fs=1 / dt_s, nperseg=int(min(512, max(32, y.size // 4))))
    hi = f >= min(15.0, 0.3 / dt_s)  # 0.6 x Nyquist
    lo = (f > 0) & (f <= MOVED_BAND_HZ)
    if not lo.any() or not hi.any():
        return float("inf")
    floor = float(np.median(pyy[hi]))
    if floor <= 0:
        return float("inf") if np.sum(pyy[lo]) > 0 else 0.0
    return float(np.sum(pyy[lo]) / (floor * lo.sum()))


def _default_params():
    try:
        from sitl.params import load_params  # noqa: PLC0415
    except ImportError:
        return None
    return load_params()


def public(result: dict) -> dict:
    """Drop the private (``_``-prefixed) entries so the result is JSON-serialisable."""
    if isinstance(result, dict):
        return {k: public(v) for k, v in result.items() if not str(k).startswith("_")}
    if isinstance(result, list):
        return [public(v) for v in result]
    if isinstance(result, tuple):
        return [public(v) for v in result]
    if isinstance(result, (np.floating, np.integer)):
        return result.item()
    if isinstance(result, np.ndarray):
        return result.tolist()
    if isinstance(result, float) and not math.isfinite(result):
        return None
    return result


# ----------------------------------------------------------------------
# Applying identified models to another run (Table 1's coupled experiment)
# ----------------------------------------------------------------------
def apply_models(models: dict, path_or_log, params=None, converter=None, n_init: int = 50,
                 window_s=None, sysid=None, input=None, channels=None) -> dict:
    """Simulate previously identified single-axis models on another log's inputs.

    ``models`` is the ``"axes"`` dict of :func:`identify_log` (or its JSON).
    Each axis's constrained structure is driven by that axis's input only;
    the initial state is fitted to the first ``n_init`` samples. Returns the
    RMS error per axis (the coupled experiment of Table 1).
    """
    if params is None:
        params = _default_params()
    log = read_log(path_or_log, params=params, sysid=sysid, input=input, channels=channels)
    out = {}
    for ax, res in models.items():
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
        why = diagnose.unstable_reason(_growth_per_s(cfg.kind, coef), rec.u.size * DT_S)
        if why:
            out[ax] = {"rms_error": None, "fit_percent": None, "rms_error_unit": cfg.output_unit,
                       "reason": f"not applied: {why}; identify a stable model first", "_t": rec.t_s, "_y": rec.y,
                       "_y_sim": np.full(rec.y.size, np.nan)}
            continue
        y_sim = oe.simulate(rec.u, y_measured=rec.y, n_init=n_init)
        out[ax] = {"rms_error": rms(rec.y, y_sim) * cfg.output_scale, "rms_error_unit": cfg.output_unit,
                   "fit_percent": fit_percent(rec.y, y_sim), "_t": rec.t_s, "_y": rec.y, "_y_sim": y_sim}
    return out
