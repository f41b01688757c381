"""Outputs of the discrepancy workflow: updated parameter file, JSON, table, PNG plots, HTML.

Nothing here reads or writes the input files: everything goes into ``out_dir``, and
:func:`write_outputs` refuses an output path that is one of the inputs.
"""

from __future__ import annotations

import html
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from sysid.discrepancy.data import FRAME_S, DiscrepancyError
from sysid.discrepancy.lookalike import summary
from sysid.discrepancy.options import CHANNELS
from sysid.discrepancy.results import Result, describe, verdict

_UNIT_SCALE = {"roll": (np.degrees(1.0), "deg"), "pitch": (np.degrees(1.0), "deg"), "yaw": (np.degrees(1.0), "deg"),
               "heave": (100.0, "cm"), "x": (100.0, "cm"), "y": (100.0, "cm")}


def _or(value, default):
    return default if value is None else value


def table(res: Result) -> str:
    """Plain-text before/after table per named effect and channel (held-out horizons)."""
    lines = [f"verdict: {verdict(res)}"]
    loc = res.localisation
    lines.append(f"replay: {loc.horizons} horizons of {loc.horizon_s:g} s; flagged channels of the given model: "
                 + (", ".join(loc.flagged) or "none"))
    lines.extend(data_notes(res))
    bm = res.base_model
    if bm:
        lines.append(f"base model: attitude gap {bm.statistic:.2f} x the noise floor on {bm.horizon_s:g} s horizons "
                     f"(threshold {bm.threshold:g}): " + ("MIS-SPECIFIED, no effect named" if bm.misspecified
                                                            else "not mis-specified"))
    for i, ev in enumerate(res.named, 1):
        lines.append("")
        lines.append(f"{i}. {describe(ev)}   (score {ev.score:.4g}, z {ev.t:.1f} on "
                     f"{_or(ev.horizon_s, loc.horizon_s):g} s horizons, explains "
                     f"{100 * ev.explained:.0f} % of the {ev.main_channel} excess)")
        lines.append(f"   before / after on the held-out {_or(ev.report_horizon_s, loc.horizon_s):g} s horizons "
                     "(excess = RMS beyond the tracker noise floor):")
        lines.append(f"   {'channel':8s} {'RMS before':>11s} {'RMS after':>10s} {'excess before':>14s} "
                     f"{'excess after':>13s} {'fit% b':>7s} {'fit% a':>7s} {'white b':>8s} {'white a':>8s}")
        for c in CHANNELS:
            b, a = ev.channels[c]["before"], ev.channels[c]["after"]
            s, u = _UNIT_SCALE[c]
            lines.append(f"   {c:8s} {b['rms'] * s:8.3f} {u:2s} {a['rms'] * s:7.3f} {u:2s}"
                         f" {b['excess_rms'] * s:11.3f} {u:2s}"
                         f" {a['excess_rms'] * s:10.3f} {u:2s} {b['fit_pct']:7.1f} {a['fit_pct']:7.1f}"
                         f" {b['whiteness_p']:8.2g} {a['whiteness_p']:8.2g}")
    if not res.named:
        lines.append("")
        lines.append(f"   {'channel':8s} {'RMS':>10s} {'noise':>10s} {'excess':>10s} {'fit%':>7s} {'white p':>8s}")
        for c in CHANNELS:
            m = loc.channels[c]
            s, u = _UNIT_SCALE[c]
            if c in (loc.unmeasured_channels or ()):
                lines.append(f"   {c:8s} (not in the log)")
                continue
            lines.append(f"   {c:8s} {m['rms'] * s:7.3f} {u:2s} {m['noise_rms'] * s:7.3f} {u:2s} "
                         f"{m['excess_rms'] * s:7.3f} {u:2s} {m['fit_pct']:7.1f} {m['whiteness_p']:8.2g}")
    for r in res.lookalikes:
        lines.append("")
        lines.append("look-alikes: " + "\n   ".join(summary(r)))
    exc = res.excitation
    if exc is not None and exc.text:
        lines.append("")
        lines.append(f"excitation (what this flight could show, {exc.horizons} held-out horizons):")
        lines.extend(f"   {t}" for t in exc.text)
    if res.proposals:
        lines.append("")
        lines.append("proposed flights (--propose-flight; predicted on the model with the log's noise floor):")
        lines.extend(f"   {q['file'] or ''}: {q['reason']}" for q in res.proposals)
    for u in res.unexplained:
        lines.append("")
        lines.append(f"unexplained: {u.channel} (excess {u.excess_rms:.3g}, noise {u.noise_rms:.3g}, "
                     f"whiteness p {u.whiteness_p:.2g})")
        for e in u.equations:
            lines.append(f"   sparse regression: {e}")
    return "\n".join(lines)


def data_notes(res: Result) -> list[str]:
    """What the log lacked and how the workflow adapted (attitude-only, slow or gappy attitude)."""
    notes = []
    d, opt = res.prep.data, res.prep.options
    if res.prep.attitude_only:
        notes.append("attitude-only replay: the log has no position; x, y and heave are not measured (unweighted, "
                     f"never flagged); horizons where armed with the collective stick >= "
                     f"{opt.airborne_collective_fraction:g} x the model's hover value for {opt.liftoff_s:g} s")
    frac = float(np.mean(d.sampled))
    if frac < 0.999:
        rate = d.meta.get("attitude_rate_hz")
        notes.append(f"attitude sampled on {100 * frac:.0f} % of the 50 Hz frames"
                     + (f" (log rate {rate:.0f} Hz)" if rate else "")
                     + ": the residual statistics use those frames only")
    if d.meta.get("segments_s"):
        segs = d.meta["segments_s"]
        notes.append(f"gaps split the log into {len(segs)} segments; "
                     f"the longest ({d.t_s[-1] - d.t_s[0]:.1f} s) is used")
    return notes


def _save(fig, out: Path, name: str) -> str:
    """Lay out, write and close one figure; its file name."""
    import matplotlib.pyplot as plt  # start-up time

    fig.tight_layout()
    fig.savefig(out / name, dpi=80)
    plt.close(fig)
    return name


def _plots(res: Result, out: Path) -> list[str]:
    import matplotlib  # start-up time

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time

    files = []
    n = res.prep.n
    for i, ev in enumerate(res.named, 1):
        r = ev.residuals
        n = r.before.shape[1]
        fig, axes = plt.subplots(6, 1, figsize=(10, 11), sharex=True)
        t = (r.t0_s[:, None] + np.arange(n)[None, :] * FRAME_S)
        for ax, c in zip(axes, CHANNELS, strict=True):
            j = ("x", "y", "heave", "roll", "pitch", "yaw").index(c)
            s, u = _UNIT_SCALE[c]
            k = np.ones(9) / 9.0
            for h in range(t.shape[0]):
                for key, col in (("before", "tab:red"), ("after", "tab:blue")):
                    y = getattr(r, key)[h, :, j] * s
                    ax.plot(t[h], y, color=col, lw=0.4, alpha=0.25)
                    ax.plot(t[h][4:-4], np.convolve(y, k, mode="valid"), color=col, lw=1.4,
                            label=f"{key} (9-frame mean)" if h == 0 else None)
            ax.set_ylabel(f"{c} [{u}]")
        axes[0].legend(loc="upper right")
        axes[0].set_title(f"held-out residual (measured - replayed), {describe(ev)}")
        axes[-1].set_xlabel("time [s]")
        files.append(_save(fig, out, f"residual_{i}_{ev.candidate.name}.png"))
        # bar chart of the excess before / after
        fig, ax = plt.subplots(figsize=(7, 3.5))
        xb = np.arange(len(CHANNELS))
        nb = [ev.channels[c]["before"]["excess_rms"] / max(ev.channels[c]["before"]["noise_rms"], 1e-300)
              for c in CHANNELS]
        na = [ev.channels[c]["after"]["excess_rms"] / max(ev.channels[c]["after"]["noise_rms"], 1e-300)
              for c in CHANNELS]
        ax.bar(xb - 0.2, nb, 0.4, label="before", color="tab:red")
        ax.bar(xb + 0.2, na, 0.4, label="after", color="tab:blue")
        ax.set_xticks(xb, CHANNELS)
        ax.set_ylabel("excess RMS / noise RMS")
        ax.set_title(f"held-out error beyond the tracker noise: {ev.candidate.name}")
        ax.legend()
        files.append(_save(fig, out, f"excess_{i}_{ev.candidate.name}.png"))
    # frequency bands of the given model's residual
    fig, ax = plt.subplots(figsize=(7, 3.5))
    bands = res.localisation.bands
    labels = list(next(iter(bands.values())).keys())
    for c in CHANNELS:
        ax.plot(labels, [bands[c][b] for b in labels], marker="o", label=c)
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set_yscale("log")
    ax.set_ylabel("residual power / noise floor")
    ax.set_title("given model: residual per frequency band")
    ax.legend(ncol=3, fontsize=8)
    files.append(_save(fig, out, "bands.png"))
    return files


def _html(res: Result, doc: dict, pngs: list[str], text: str) -> str:
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>heli-sitl discrepancy</title>",
             "<style>body{font-family:sans-serif;max-width:1000px;margin:auto}pre{background:#f4f4f4;padding:8px}"
             "td,th{padding:2px 8px;text-align:right}</style></head><body>",
             "<h1>Discrepancy report</h1>",
             f"<p><b>{html.escape(doc['verdict'])}</b></p>",
             f"<p>source: {html.escape(str(res.prep.data.meta.get('source', '')))}; "
             f"updated parameters: {html.escape(str(doc.get('params_out')))}</p>",
             "<h2>Table (held-out horizons)</h2>", f"<pre>{html.escape(text)}</pre>"]
    if res.ranking:
        parts.append("<h2>Candidates (first round)</h2><table><tr><th>candidate</th><th>score</th><th>z</th>"
                     "<th>explained</th><th>channel</th><th>significant</th></tr>")
        for e in res.ranking[0]:
            parts.append(f"<tr><td>{html.escape(str(e.candidate))}</td><td>{e.score:.4g}</td>"
                         f"<td>{(e.t or 0):.2f}</td><td>{(e.explained or 0):.2f}</td>"
                         f"<td>{html.escape(str(e.main_channel))}</td><td>{e.significant}</td></tr>")
        parts.append("</table>")
    if res.sparse:
        parts.append("<h2>Sparse regression of the residual acceleration</h2><pre>"
                     + html.escape("\n".join(res.sparse.equations) or "(no term passed the threshold)")
                     + "</pre>")
    parts.append("<h2>Plots</h2>")
    for p in pngs:
        parts.append(f"<p><img src='{html.escape(p)}' style='max-width:100%'></p>")
    parts.append("</body></html>")
    return "\n".join(parts)


NAMES = {"params": "params_updated.toml", "json": "discrepancy.json", "table": "table.txt", "html": "report.html"}


def check_outputs(out_dir, inputs=()) -> None:
    """Raise DiscrepancyError if an output file would be one of the inputs."""
    out = Path(out_dir)
    protected = {os.path.realpath(str(p)) for p in inputs if p is not None}
    if os.path.realpath(str(out)) in protected:
        raise DiscrepancyError(f"the output directory {out} is an input file")
    for n in NAMES.values():
        if os.path.realpath(str(out / n)) in protected:
            raise DiscrepancyError(f"refusing to overwrite the input file {out / n}; choose another --out")
    if out.exists() and not out.is_dir():
        raise DiscrepancyError(f"the output path {out} exists and is not a directory")


def check_writable(out_dir) -> None:
    """Raise DiscrepancyError unless ``out_dir`` is, or can be made, a writable directory (before the analysis)."""
    out = Path(out_dir)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".write_check_")
        os.close(fd)
        os.unlink(probe)
        if created:
            out.rmdir()  # made again by write_outputs: a failed analysis leaves no empty directory
    except OSError as exc:
        raise DiscrepancyError(f"cannot create or write the output directory {str(out)!r}: "
                               f"{exc.strerror or exc}") from None


def write_outputs(res: Result, out_dir, inputs=()) -> dict:
    """Write params_updated.toml, discrepancy.json, table.txt, PNGs and report.html into ``out_dir``."""
    out = Path(out_dir)
    check_outputs(out, inputs)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DiscrepancyError(f"cannot create the output directory {str(out)!r}: {exc}") from None
    names = NAMES
    params_path = out / names["params"]
    res.params_out.to_toml(params_path)
    doc = res.to_json(params_path)
    text = table(res)
    (out / names["table"]).write_text(text + "\n")
    pngs = _plots(res, out)
    (out / names["json"]).write_text(json.dumps(doc, indent=2))
    (out / names["html"]).write_text(_html(res, doc, pngs, text))
    return {"dir": str(out), **{k: str(out / v) for k, v in names.items()}, "png": [str(out / p) for p in pngs],
            "doc": doc, "table_text": text}
