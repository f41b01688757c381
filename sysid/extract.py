"""Reading a log and extracting one axis onto the identification's 50 Hz grid (the pipeline's first stage).

:func:`read_log` reads any log the log layer reads; :func:`extract_axis` puts the stick input (converted to
the model's pilot command by :func:`default_converter`, see :mod:`sysid.identify`'s table) and the tracker
output of one axis on one time base as an :class:`AxisRecord`, with the heave record's IMU vertical
acceleration when the log has it and it can be used. :func:`detect_axes`, :func:`output_excitation` and
:func:`systemid_window` say which axes of a log moved and which part of a SYSTEMID chirp to take.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

import flightlog
from flightlog import FlightRecord, LogFormatError
from sitl.sensors import FRAME_S
from sitl.sticks import sticks_arrays_to_commands
from sysid.arx import IdentificationError

AXES = ("roll", "pitch", "yaw", "heave")
DT_S = FRAME_S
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
    p = params if params is not None else default_params()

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


def check_heave_sensors(heave_sensors: str) -> None:
    if heave_sensors not in HEAVE_SENSORS:
        raise IdentificationError(f"heave sensors must be one of {HEAVE_SENSORS}, got {heave_sensors!r}")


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
    stretches = flightlog.grid.true_runs(~long_holes)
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
        check_heave_sensors(heave_sensors)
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


def default_params():
    try:
        from sitl.params import load_params  # noqa: PLC0415
    except ImportError:
        return None
    return load_params()
