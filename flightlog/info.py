"""What a log holds: ``heli-sitl log info LOG [--json]``."""

from __future__ import annotations

import numpy as np

from flightlog.grid import FRAME_S, SPLIT_GAP_S
from flightlog.record import EULER, POSITION, SIGNALS, STICKS, FlightRecord

#: What each analysis takes from a record: identify per axis (input, output), and the discrepancy workflow.
ANALYSES = {
    "identify roll": ("stick_roll", "roll_rad"),
    "identify pitch": ("stick_pitch", "pitch_rad"),
    "identify yaw": ("stick_yaw", "yaw_rad"),
    "identify heave": ("stick_collective", "z_I_m"),
    "discrepancy": (*STICKS, *EULER, *POSITION),
}


def _gaps(sig):
    if sig.n < 2:
        return []
    d = np.diff(sig.t_s)
    thr = 2.5 * max(float(np.median(d)), FRAME_S)
    idx = np.flatnonzero(d > thr)
    return [(float(sig.t_s[i]), float(d[i])) for i in idx]


def describe(rec: FlightRecord) -> dict:
    """A JSON-ready summary: provenance, messages, signals (source, rate, gaps), and what the analyses take."""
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
    lines.append("  analyses:")
    for what, a in d["analyses"].items():
        if "uses" in a:
            srcs = sorted(set(a["uses"].values()))
            lines.append(f"    {what:16s} uses {', '.join(srcs) if len(srcs) <= 4 else f'{len(srcs)} streams'}")
        else:
            lines.append(f"    {what:16s} cannot run: no {', '.join(a['missing'])}")
    for n in d.get("notes", []):
        lines.append(f"  note: {n}")
    return "\n".join(lines)
