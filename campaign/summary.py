"""The campaign's summary: pass rate with its interval, metric distributions, sensitivities, plots, HTML.

- **Pass rate** with the Wilson score interval (95 %): unlike the normal approximation
  it stays inside [0, 1] and is honest at 0 or 100 % passes with few runs.
- **Metric distributions**: count, mean, standard deviation and the 5/50/95 %
  quantiles of each numeric ``m.*`` column over the runs that produced it.
- **Sensitivity ranking**: Spearman's rank correlation of each sampled parameter with
  failure (1 for a failed or errored run) and with each metric. Rank correlation
  because the effects are monotone but rarely linear, and it is invariant to the
  parameter's units; sorted by the absolute correlation with failure. With few
  runs these are noisy: the ranking reports ``n`` beside each figure.
- ``summary.json``, PNG plots (matplotlib, Agg backend) and ``summary.html`` beside
  the table.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np

Z95 = 1.959963984540054


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (``(nan, nan)`` for n = 0)."""
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def _ranks(x: np.ndarray) -> np.ndarray:
    """Average ranks (ties share their mean rank)."""
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x))
    xs = x[order]
    i = 0
    while i < len(xs):
        j = i
        while j + 1 < len(xs) and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def spearman(x, y) -> float:
    """Spearman's rank correlation of ``x`` and ``y`` (pairs with a NaN dropped; NaN if either is constant)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3:
        return math.nan
    rx, ry = _ranks(x), _ranks(y)
    sx, sy = rx.std(), ry.std()
    if sx == 0 or sy == 0:
        return math.nan
    return float(np.mean((rx - rx.mean()) * (ry - ry.mean())) / (sx * sy))


def _numeric(col) -> np.ndarray | None:
    vals = col.to_pylist()
    if not vals or not all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
        return None
    return np.array([math.nan if v is None else float(v) for v in vals])


def summarize(table) -> dict:
    """The summary dict of a results table (pyarrow Table)."""
    n = table.num_rows
    status = table.column("status").to_pylist() if n else []
    k = sum(s == "passed" for s in status)
    lo, hi = wilson_interval(k, n)
    fail = np.array([0.0 if s == "passed" else 1.0 for s in status])
    params = {c: _numeric(table.column(c)) for c in table.column_names if c.startswith("p.")}
    params = {c: v for c, v in params.items() if v is not None}
    metrics = {c: _numeric(table.column(c)) for c in table.column_names if c.startswith("m.")}
    metrics = {c: v for c, v in metrics.items() if v is not None and np.isfinite(v).any()}
    dist = {}
    for c, v in metrics.items():
        f = v[np.isfinite(v)]
        dist[c[2:]] = {"n": int(len(f)), "mean": float(f.mean()), "sd": float(f.std(ddof=1)) if len(f) > 1 else 0.0,
                       "p05": float(np.quantile(f, 0.05)), "p50": float(np.quantile(f, 0.5)),
                       "p95": float(np.quantile(f, 0.95)), "min": float(f.min()), "max": float(f.max())}
    sens = []
    for c, v in params.items():
        entry = {"parameter": c[2:], "n": int(np.isfinite(v).sum()), "failure": spearman(v, fail),
                 "metrics": {m[2:]: spearman(v, mv) for m, mv in metrics.items()}}
        sens.append(entry)
    sens.sort(key=lambda e: -abs(e["failure"]) if math.isfinite(e["failure"]) else 0.0)
    errors = {}
    if n and "error" in table.column_names:
        for e in table.column("error").to_pylist():
            if e:
                key = e.splitlines()[0][:200]
                errors[key] = errors.get(key, 0) + 1
    return {"runs": n, "passed": k, "failed": sum(s == "failed" for s in status),
            "errors": sum(s == "error" for s in status),
            "pass_rate": k / n if n else math.nan, "pass_rate_ci95": [lo, hi], "ci_method": "Wilson score, 95 %",
            "metrics": dist, "sensitivity": sens, "error_messages": errors}


def _jsonable(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_jsonable(v) for v in o]
    return o


def plots(table, summary: dict, out_dir: Path, max_metrics: int = 6) -> list[str]:
    """PNG plots: metric histograms, pass/fail scatter of the top parameter, the sensitivity bars."""
    import matplotlib  # start-up time

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time

    out = []
    status = table.column("status").to_pylist()
    passed = np.array([s == "passed" for s in status])
    names = list(summary["metrics"])[:max_metrics]
    if names:
        cols = min(3, len(names))
        rows = -(-len(names) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
        for ax, name in zip(axes.flat, names, strict=False):  # the grid's last row may have panels to spare
            v = _numeric(table.column(f"m.{name}"))
            ax.hist([v[passed & np.isfinite(v)], v[~passed & np.isfinite(v)]], bins=20, stacked=True,
                    label=["passed", "failed"], color=["tab:green", "tab:red"])
            ax.set_title(name, fontsize=9)
        for ax in list(axes.flat)[len(names):]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=8)
        fig.tight_layout()
        p = out_dir / "metrics.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        out.append(p.name)
    sens = [e for e in summary["sensitivity"] if e["failure"] is not None and math.isfinite(e["failure"])]
    if summary["sensitivity"]:
        fig, ax = plt.subplots(figsize=(6, 0.5 + 0.4 * len(summary["sensitivity"])))
        labels = [e["parameter"] for e in summary["sensitivity"]]
        vals = [e["failure"] if e["failure"] is not None and math.isfinite(e["failure"]) else 0.0
                for e in summary["sensitivity"]]
        ax.barh(labels[::-1], vals[::-1], color="tab:blue")
        ax.set_xlim(-1, 1)
        ax.set_xlabel("Spearman rank correlation with failure")
        fig.tight_layout()
        p = out_dir / "sensitivity.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        out.append(p.name)
    if sens and names:
        top = sens[0]["parameter"]
        x = _numeric(table.column(f"p.{top}"))
        y = _numeric(table.column(f"m.{names[0]}"))
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.scatter(x[passed], y[passed], s=12, c="tab:green", label="passed")
        ax.scatter(x[~passed], y[~passed], s=12, c="tab:red", marker="x", label="failed")
        ax.set_xlabel(top)
        ax.set_ylabel(names[0])
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = out_dir / "scatter.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        out.append(p.name)
    return out


def write_summary(table_path, out_dir=None, make_plots: bool = True) -> dict:
    """Summarize ``results.parquet``; write ``summary.json``, the plots and ``summary.html``; return the summary."""
    import pyarrow.parquet as pq  # start-up time

    table_path = Path(table_path)
    out_dir = Path(out_dir) if out_dir else table_path.parent
    table = pq.read_table(table_path)
    summary = summarize(table)
    meta = table.schema.metadata or {}
    summary["spec_sha256"] = meta.get(b"heli_sitl.spec_sha256", b"").decode() or None
    summary["package_version"] = meta.get(b"heli_sitl.package_version", b"").decode() or None
    summary["table"] = str(table_path)
    summary["plots"] = plots(table, summary, out_dir) if make_plots and table.num_rows else []
    summary = _jsonable(summary)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    (out_dir / "summary.html").write_text(_html(summary, meta.get(b"heli_sitl.spec", b"").decode()))
    return summary


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _html(s: dict, spec_text: str) -> str:
    e = html.escape
    lo, hi = s["pass_rate_ci95"]
    rows = "".join(f"<tr><td>{e(k)}</td>" + "".join(f"<td>{_fmt(d[c])}</td>" for c in
                                                     ("n", "mean", "sd", "p05", "p50", "p95")) + "</tr>"
                   for k, d in s["metrics"].items())
    sens = "".join(f"<tr><td>{e(x['parameter'])}</td><td>{_fmt(x['failure'])}</td><td>{x['n']}</td></tr>"
                   for x in s["sensitivity"])
    errs = "".join(f"<li>{n} x {e(m)}</li>" for m, n in s["error_messages"].items())
    imgs = "".join(f'<p><img src="{e(p)}" alt="{e(p)}"></p>' for p in s["plots"])
    rate = "-" if s["pass_rate"] is None else f"{100 * s['pass_rate']:.1f} %"
    ci = "" if lo is None else f" (95 % Wilson interval {100 * lo:.1f} - {100 * hi:.1f} %)"
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>heli-sitl campaign</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:auto}}td,th{{padding:2px 8px;text-align:right}}
td:first-child{{text-align:left}}</style></head><body>
<h1>Campaign summary</h1>
<p>{s['runs']} runs: {s['passed']} passed, {s['failed']} failed, {s['errors']} errors. Pass rate {rate}{ci}.</p>
<p>Package {e(str(s.get('package_version')))}, spec sha256 {e(str(s.get('spec_sha256')))}.</p>
<h2>Sensitivity (Spearman rank correlation with failure)</h2>
<table><tr><th>parameter</th><th>rho</th><th>n</th></tr>{sens}</table>
<h2>Metrics</h2><table><tr><th>metric</th><th>n</th><th>mean</th><th>sd</th><th>5 %</th><th>50 %</th><th>95 %</th></tr>
{rows}</table>
{('<h2>Errors</h2><ul>' + errs + '</ul>') if errs else ''}
{imgs}
<h2>Spec</h2><pre>{e(spec_text)}</pre></body></html>
"""
