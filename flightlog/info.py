"""What a log holds: ``heli-sitl log info LOG [--json]``."""

from __future__ import annotations

import numpy as np

from flightlog.capability import assess
from flightlog.grid import FRAME_S, SPLIT_GAP_S
from flightlog.record import EULER, SIGNALS, STICKS, FlightRecord

#: What each analysis takes from a record: identify per axis (input, output), and the discrepancy workflow
#: (position optional: without it, attitude only).
ANALYSES = {
    "identify roll": ("stick_roll", "roll_rad"),
    "identify pitch": ("stick_pitch", "pitch_rad"),
    "identify yaw": ("stick_yaw", "yaw_rad"),
    "identify heave": ("stick_collective", "z_I_m"),
    "discrepancy": (*STICKS, *EULER),
}


def _gaps(sig):
    if sig.n < 2:
        return []
    d = np.diff(sig.t_s)
    thr = 2.5 * max(float(np.median(d)), FRAME_S)
    idx = np.flatnonzero(d > thr)
    return [(float(sig.t_s[i]), float(d[i])) for i in idx]


def describe(rec: FlightRecord, window_s=None) -> dict:
    """A JSON-ready summary: provenance, messages, signals (source, rate, gaps), what the analyses take, and
    what they will do with the log (``assessment``: :func:`flightlog.capability.assess`, the answer the
    analyses act on)."""
    t0, t1 = rec.span_s()
    out = {k: rec.meta.get(k) for k in ("format", "path", "vehicle_sysid", "clock", "input", "channels",
                                        "calibration") if rec.meta.get(k) is not None}
    out["duration_s"] = t1 - t0
    out["span_s"] = [t0, t1]
    if rec.meta.get("messages"):
        out["messages"] = rec.meta["messages"]
    sigs = {}
    for name in rec.names():
        s = rec[name]
        d = s.describe()
        g = _gaps(s)
        d["gaps"] = len(g)
        if g:
            d["longest_gap_s"] = max(L for _, L in g)
            d["gaps_splitting"] = [[a, L] for a, L in g if L > SPLIT_GAP_S]
        sigs[name] = d
    out["signals"] = sigs
    take = {}
    for what, names in ANALYSES.items():
        missing = [n for n in names if n not in rec]
        take[what] = ({"uses": {n: rec[n].source for n in names}} if not missing else
                      {"missing": {n: SIGNALS[n][2] for n in missing}})
    out["analyses"] = take
    out["assessment"] = assess(rec, window_s)
    if rec.meta.get("input_tried"):
        out["input_tried"] = rec.meta["input_tried"]
    if rec.meta.get("notes"):
        out["notes"] = rec.meta["notes"]
    return out


def format_info(d: dict) -> str:
    """The text form of :func:`describe`."""
    lines = [f"{d.get('path') or '<log>'}: {d.get('format')}, {d['duration_s']:.2f} s "
             f"({d['span_s'][0]:.2f}-{d['span_s'][1]:.2f} s, {d.get('clock', '')})"]
    if d.get("vehicle_sysid") is not None:
        lines.append(f"  vehicle: system {d['vehicle_sysid']}")
    if d.get("messages"):
        lines.append("  messages:")
        for name, m in d["messages"].items():
            lines.append(f"    {name:28s} {m['count']:8d}  {m['rate_hz']:8.3g} Hz")
    lines.append("  signals:")
    for name, s in d["signals"].items():
        gap = f", {s['gaps']} gap(s), longest {s['longest_gap_s']:.3g} s" if s.get("gaps") else ""
        lines.append(f"    {name:16s} {s['unit']:6s} {s['samples']:8d} at {s.get('rate_hz', 0):7.3g} Hz from "
                     f"{s['source']}{gap}")
    ch = d.get("channels")
    if ch:
        lines.append(f"  sticks from {d.get('input')}: channels roll {ch['roll']}, pitch {ch['pitch']}, "
                     f"collective {ch['collective']}, yaw {ch['yaw']} ({ch.get('origin')})")
    for t in d.get("input_tried", []):
        lines.append(f"  no sticks: {t}")
    a = d.get("assessment")
    if a:
        lines += format_assessment(a)
    lines.append("  analyses:")
    for what, an in d["analyses"].items():
        if "uses" in an:
            srcs = sorted(set(an["uses"].values()))
            lines.append(f"    {what:16s} uses {', '.join(srcs) if len(srcs) <= 4 else f'{len(srcs)} streams'}")
        else:
            lines.append(f"    {what:16s} cannot run: no {', '.join(an['missing'])}")
    if a:
        lines += format_plans(a)
    for n in d.get("notes", []):
        lines.append(f"  note: {n}")
    return "\n".join(lines)


def format_assessment(a: dict) -> list[str]:
    """The text lines of an assessment's facts (vehicle, record, air time, inputs, modes, servo outputs)."""
    lines = [f"  vehicle: {a['vehicle']['text']}"]
    rec = f"  record: {a['record_s']:.2f} s of sticks and attitude"
    lines.append(rec + ("" if a["usable"] else " (UNUSABLE: shorter than 5 s)"))
    ag = a.get("air_ground")
    if ag:
        if ag.get("air_s") is not None:
            lines.append(f"  in the air {ag['air_s']:.1f} s, on the ground {ag['ground_s']:.1f} s ({ag['basis']})")
        else:
            lines.append(f"  armed {ag['armed_s']:.1f} s ({ag['basis']})")
    inp = a["input"]
    lines.append(f"  input: {inp.get('message') or 'none'} ({inp.get('kind') or 'no sticks'})"
                 + (f": {inp['reason']}" if inp.get("reason") else ""))
    for name, v in a["inputs"].items():
        flag = f"  TOO SLOW (identification needs >= {v['needed_hz']:g} Hz)" if v["too_slow"] else ""
        lines.append(f"    {name:16s} {v['rate_hz']:7.3g} Hz from {v['source']}{flag}")
    lines.append(f"  servo outputs in the log: {'yes' if inp.get('servo_outputs_in_log') else 'no'}")
    m = a.get("modes")
    if m:
        lines.append("  flight modes: " + ", ".join(f"{n} {t:.1f} s" for n, t in m["seconds"].items()))
    cl = a["closed_loop"]
    lines.append("  closed loop suspected: " + (cl["reason"] if cl["suspected"] else "no (by the flight modes; the fit "
                                                                                     "checks the response too)"))
    return lines


def format_plans(a: dict) -> list[str]:
    """What identify and discrepancy will do with the log (the assessment's own words)."""
    lines = ["  what the analyses will do:"]
    i = a["identify"]
    lines.append("    identify: " + (f"runs on {', '.join(i['axes_possible'])}" if i["runs"] else
                                     f"refuses: {i['reason']}"))
    if i["runs"]:
        lines.append(f"      physical parameters: {i['physical']}")
    dsc = a["discrepancy"]
    lines.append("    discrepancy: " + ("runs" + (f" ({dsc['reason']})" if dsc.get("reason") else " (attitude and "
                                                                                           "position)")
                                       if dsc["runs"] else f"refuses: {dsc['reason']}"))
    return lines
