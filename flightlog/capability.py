"""What a log can show: the one answer ``heli-sitl log info`` prints and the analyses act on.

:func:`assess` reads a :class:`~flightlog.record.FlightRecord` and says, before any fit:

- the vehicle (:func:`flightlog.vehicle.vehicle_type`) and whether the flybar model describes it;
- the input: the message the sticks came from, sticks or servo outputs (``meta["input_kind"]``), and
  whether servo outputs are in the log (``meta["servo_outputs"]``);
- each stick's native rate against the :data:`MIN_INPUT_RATE_HZ` identification needs;
- the record's length (:data:`MIN_RECORD_S`), and its time in the air and on the ground;
- the flight modes over the record, and whether a closed loop is suspected (sticks into a controller);
- per analysis, what it will do: ``identify`` (runs? on which axes? physical parameters possible, or
  withheld and why) and ``discrepancy`` (runs? with or without position).

:func:`sysid.identify.identify_log` and :func:`sysid.discrepancy.data.from_log` call it and refuse,
or withhold, with the same words; ``log info`` prints it. The evidence gates that need a fit
(coherent band, held-out prediction, std, range; :mod:`sysid.diagnose`) come on top of it.
"""

from __future__ import annotations

import numpy as np

from flightlog.record import EULER, POSITION, SIGNALS, STICKS, FlightRecord
from flightlog.vehicle import modes_over, vehicle_type

#: A record shorter than this (s, over the sticks and attitude) is not used by any analysis.
MIN_RECORD_S = 5.0
#: Identification holds each stick sample until the next: slower sticks miss the dynamics.
MIN_INPUT_RATE_HZ = 10.0
#: Above the lowest height of the record by more than this (m), armed: in the air.
GROUND_MARGIN_M = 0.3
#: A closed-loop mode over at least this share of the record makes the record closed loop.
CLOSED_LOOP_SHARE = 0.1
#: The setting that makes each format log the sticks faster.
INPUT_RATE_SETTING = {"tlog": "SR0_RC_CHAN (ArduPilot) or MAV_CMD_SET_MESSAGE_INTERVAL for RC_CHANNELS",
                      "dataflash": "LOG_BITMASK (RCIN, RCOUT)", "ulog": "SDLOG_PROFILE"}
#: identify's axes: (stick, output).
AXES = {"roll": ("stick_roll", "roll_rad"), "pitch": ("stick_pitch", "pitch_rad"), "yaw": ("stick_yaw", "yaw_rad"),
        "heave": ("stick_collective", "z_I_m")}


def _span(rec: FlightRecord, names, window_s=None):
    spans = [(float(rec[n].t_s[0]), float(rec[n].t_s[-1])) for n in names if n in rec and rec[n].n]
    if not spans:
        return None
    t0, t1 = max(s[0] for s in spans), min(s[1] for s in spans)
    if window_s is not None:
        t0, t1 = max(t0, float(window_s[0])), min(t1, float(window_s[1]))
    return t0, t1


def air_ground(rec: FlightRecord, t0: float, t1: float) -> dict:
    """Seconds of ``[t0, t1]`` in the air (armed, more than :data:`GROUND_MARGIN_M` above the record's
    lowest height) and on the ground; without a height only armed / disarmed."""
    n = max(2, int(round((t1 - t0) / 0.02)) + 1)
    t = np.linspace(t0, t1, n)
    dt = (t1 - t0) / (n - 1) if n > 1 else 0.0
    armed = np.ones(n, bool)
    if "armed" in rec and rec["armed"].n:
        a = rec["armed"]
        idx = np.searchsorted(a.t_s, t, side="right") - 1
        armed = np.where(idx >= 0, a.values[np.clip(idx, 0, a.n - 1)] > 0.5, a.values[0] > 0.5)
    out = {"armed_s": float(armed.sum() * dt)}
    if "z_I_m" in rec and rec["z_I_m"].n > 1:
        z = rec["z_I_m"]
        h = -np.interp(t, z.t_s, z.values)
        ok = np.isfinite(h)
        if ok.any():
            ground = float(np.min(h[ok]))
            air = armed & ok & (h > ground + GROUND_MARGIN_M)
            out.update(air_s=float(air.sum() * dt), ground_s=float((~air).sum() * dt),
                       basis=f"armed and more than {GROUND_MARGIN_M:g} m above the record's lowest height")
            return out
    out.update(air_s=None, ground_s=None, basis="no height in the log: armed time only")
    return out


def inputs(rec: FlightRecord) -> dict:
    """Each stick's source and native rate against :data:`MIN_INPUT_RATE_HZ`."""
    out = {}
    for s in STICKS:
        if s in rec:
            r = rec[s].rate_hz() if rec[s].n > 1 else 0.0
            out[s] = {"source": rec[s].source, "rate_hz": float(r), "needed_hz": MIN_INPUT_RATE_HZ,
                      "too_slow": bool(r < MIN_INPUT_RATE_HZ)}
    return out


def assess(rec: FlightRecord, window_s=None) -> dict:
    """What the analyses can do with ``rec`` (module docs); JSON-ready.

    ``window_s = (t0, t1)``: only that part of the record (record clock, s), as the analyses' ``--window``.
    """
    meta = rec.meta
    veh = vehicle_type(meta)
    kind = meta.get("input_kind") or ("sticks" if any(s in rec for s in STICKS) else None)
    out = {"vehicle": veh,
           "input": {"message": meta.get("input"), "kind": kind, "reason": meta.get("input_reason"),
                     "servo_outputs_in_log": bool(meta.get("servo_outputs", False))},
           "inputs": inputs(rec)}
    span = _span(rec, [*EULER, *[s for s in STICKS if s in rec]], window_s)
    dur = 0.0 if span is None else max(0.0, span[1] - span[0])
    out["record_s"] = dur
    out["usable"] = span is not None and dur >= MIN_RECORD_S
    out["span_s"] = None if span is None else [span[0], span[1]]
    if span is not None and dur > 0:
        out["air_ground"] = air_ground(rec, *span)
    modes = modes_over(meta, *span) if span is not None and dur > 0 else None
    out["modes"] = modes
    closed = bool(kind == "sticks" and modes and modes["closed_loop_s"] >= CLOSED_LOOP_SHARE * dur and dur > 0)
    out["closed_loop"] = {"suspected": closed,
                          "reason": (f"closed loop: the sticks fly a controller ({', '.join(modes['closed'])} for "
                                     f"{modes['closed_loop_s']:.1f} of {dur:.1f} s; {modes['why']})")
                          if closed else None}
    # --- the physical parameters: what the log alone rules out
    blocks = []
    if not veh["described"]:
        blocks.append({"code": "vehicle_not_described",
                       "reason": f"the vehicle is {veh['text'].split(': the flybar')[0]}: the flybar model does "
                                 "not describe it"})
    if closed:
        blocks.append({"code": "closed_loop_mode", "reason": out["closed_loop"]["reason"]
                       + "; the inertias need the swashplate's input (servo outputs), not the sticks"})
    slow = [f"{s} {v['rate_hz']:.3g} Hz" for s, v in out["inputs"].items() if v["too_slow"]]
    if slow:
        how = INPUT_RATE_SETTING.get(meta.get("format"))
        blocks.append({"code": "input_rate_low",
                       "reason": f"the input is logged too slowly: {', '.join(slow)} (identification needs >= "
                                 f"{MIN_INPUT_RATE_HZ:g} Hz; each sample is held until the next)"
                                 + (f"; log it faster with {how}" if how else "")})
    out["physical_blocks"] = blocks
    # --- identify
    axes = {}
    for ax, (st, y) in AXES.items():
        miss = [n for n in (st, y) if n not in rec]
        axes[ax] = {"uses": {n: rec[n].source for n in (st, y)}} if not miss else \
            {"missing": {n: SIGNALS[n][2] for n in miss}}
    runnable = [ax for ax, a in axes.items() if "uses" in a]
    if not out["usable"]:
        ident = {"runs": False, "reason": short_reason(dur, span)}
    elif not runnable:
        ident = {"runs": False, "reason": "no axis has both its stick and its output in the log"}
    else:
        ident = {"runs": True, "axes_possible": runnable}
    ident["axes"] = axes
    if blocks:
        ident["physical"] = "withheld: " + "; ".join(b["reason"] for b in blocks) + " (black-box models only)"
    else:
        ident["physical"] = ("reported where the fit's evidence holds (coherent band, held-out prediction, std <= "
                             "50 %, inside the parameter file's range)")
        if veh.get("assumed"):
            ident["physical"] += "; " + veh["text"]
    out["identify"] = ident
    # --- discrepancy: sticks and attitude; position optional
    need = [*STICKS, *EULER]
    miss = [n for n in need if n not in rec]
    if miss:
        disc = {"runs": False, "reason": "no " + ", ".join(SIGNALS[n][2] for n in miss), "missing": miss}
    elif not out["usable"]:
        disc = {"runs": False, "reason": short_reason(dur, span)}
    else:
        has_pos = all(n in rec for n in POSITION)
        disc = {"runs": True, "position": has_pos,
                "reason": None if has_pos else "no position in the log: attitude only"}
        if blocks:
            disc["note"] = "; ".join(b["reason"] for b in blocks)
    out["discrepancy"] = disc
    return out


def short_reason(dur: float, span) -> str:
    if span is None:
        return "the log has no attitude and stick samples to analyse"
    return (f"the record is too short: {dur:.2f} s of sticks and attitude overlapping; the analyses need >= "
            f"{MIN_RECORD_S:g} s (unusable)")


__all__ = ["CLOSED_LOOP_SHARE", "GROUND_MARGIN_M", "MIN_INPUT_RATE_HZ", "MIN_RECORD_S", "air_ground", "assess",
           "inputs"]
