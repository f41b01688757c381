"""The designed-flight loop over hidden seeds (issue 26, items 2 and 5): missed, proposed, flown, named.

For each case of :data:`experiments.discrepancy_loop.LOOP_CASES` and seed: the effect hidden in the default 30 s
hover tour, the workflow run, a flight proposed (:func:`sysid.discrepancy.propose.propose_flight`), that flight
flown with the same truth and the workflow run again (:func:`experiments.discrepancy_loop.run_loop`). Writes the
rows (JSON lines, a cache: rows already there are not run again), a table of the naming rate before and after,
the z of the fitted values against the truth and their 1- and 2-sigma coverage, and the figure of
docs/discrepancy.md ("Designed flights: missed, proposed, flown, named"): the minimum detectable strength on the
default flight, predicted on the proposal, measured on the proposal flown, and the truth, per effect.

Usage::

    nice python scripts/designed_flights.py --seeds 7300-7304 --jobs 2 --cache loop.jsonl \\
        --table loop.md --plot docs/figures/designed_flights.png
    nice python scripts/designed_flights.py --seeds 7400-7401 --strengths 0.25,0.5,1,2 --jobs 2 \\
        --cases collective_compliance,fuselage_drag,servo_delay,rotor_speed,sensor_bias --cache power.jsonl \\
        --table power.md --plot docs/figures/designed_flights_power.png

(the second: detection power against strength on the default tour and with the proposed flight, item 5).

The docs' seeds (7300+) are apart from the tests' (9200+).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor

# scripts/coverage.py (identify's coverage script) would shadow the coverage package that numba probes
sys.path[:] = [d for d in sys.path if os.path.abspath(d or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402


def _seeds(text: str) -> list:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def _load(path, curves: bool = False):
    rows = {}
    if path and os.path.exists(path):
        with open(path) as f:
            for line in f:
                if line.strip():
                    r = json.loads(line)
                    rows[(r["case"], r["seed"], r["strength"]) if curves else (r["case"], r["seed"])] = r
    return rows


def table(rows) -> str:
    from experiments.discrepancy_loop import LOOP_CASES

    lines = ["| hidden effect (strength) | seeds | named on the default flight | proposed flight (median s) | "
             "predicted s_min (median) | named on it | named in the end | \\|z\\| <= 1 | \\|z\\| <= 2 | "
             "z (each parameter) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for case in LOOP_CASES:
        rs = [r for r in rows if r["case"] == case]
        if not rs:
            continue
        n = len(rs)
        before = sum(r["before"]["correct"] for r in rs) if case != "none" else sum(
            r["before"]["named"] is None for r in rs)
        after = [r["after"] for r in rs if r["after"]]
        named = sum(a["correct"] for a in after)
        zs = [z for a in after if a["correct"] for z in a["z"].values()]
        dur = np.median([a["duration_s"] for a in after]) if after else float("nan")
        pred = np.median([a["predicted_strength_min"] for a in after]) if after else float("nan")
        cov1 = f"{sum(abs(z) <= 1 for z in zs)}/{len(zs)}" if zs else "-"
        cov2 = f"{sum(abs(z) <= 2 for z in zs)}/{len(zs)}" if zs else "-"
        zt = ", ".join(f"{z:+.1f}" for z in zs) or "-"
        label = "none (negative control)" if case == "none" else f"{case} ({rs[0]['strength']:g}x)"
        what = "nothing named" if case == "none" else "named"
        end = sum(_outcome(r)[1] for r in rs)
        lines.append(f"| {label} | {n} | {what} {before}/{n} | {dur:g} | {pred:.2g} | "
                     f"{('nothing named ' if case == 'none' else '')}{named}/{len(after)} | {end}/{n} | {cov1} | "
                     f"{cov2} | {zt} |")
    return "\n".join(lines)


def _outcome(r) -> tuple:
    """(named on the default flight, named in the end: on the default flight, or on the proposed one flown)."""
    first = bool(r["before"]["correct"]) if r["label"] else r["before"]["named"] is None
    after = r["after"]
    if r["label"] is None:
        return first, first and (after is None or after["named"] is None)
    return first, first or bool(after and after["correct"])


def curve_table(rows) -> str:
    """Detection power against strength (issue 26, item 5): per case and strength, the naming rate on the default
    30 s tour and with the proposed flight (a cell the default flight names needs no flight: named)."""
    lines = ["| hidden effect | strength (grid's) | s_true (x file) | seeds | named on the default tour | "
             "named with the proposed flight | flight (median s) |", "|---|---|---|---|---|---|---|"]
    groups = {}
    for r in rows:
        groups.setdefault((r["case"], r["strength"]), []).append(r)
    for (case, s), rs in sorted(groups.items()):
        oc = [_outcome(r) for r in rs]
        dur = [r["after"]["duration_s"] for r in rs if r["after"]]
        lines.append(f"| {case} | {s:g} | {rs[0]['s_true']:.2g} | {len(rs)} | {sum(o[0] for o in oc)}/{len(rs)} | "
                     f"{sum(o[1] for o in oc)}/{len(rs)} | {np.median(dur) if dur else float('nan'):g} |")
    return "\n".join(lines)


def plot_curves(rows, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = sorted({r["case"] for r in rows if r["label"]})
    fig, axes = plt.subplots(1, len(cases), figsize=(2.6 * len(cases), 3.0), sharey=True, squeeze=False)
    for ax, case in zip(axes[0], cases, strict=True):
        groups = {}
        for r in rows:
            if r["case"] == case:
                groups.setdefault(r["s_true"], []).append(_outcome(r))
        xs = sorted(groups)
        ax.plot(xs, [np.mean([o[0] for o in groups[x]]) for x in xs], "v-", color="tab:red", label="default tour")
        ax.plot(xs, [np.mean([o[1] for o in groups[x]]) for x in xs], "o-", color="tab:blue",
                label="with the proposed flight")
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(xs)
        ax.set_xticklabels([f"{x:.2g}" for x in xs], fontsize=8)
        ax.set_title(case.replace("_", " "), fontsize=9)
        ax.set_xlabel("strength (x file)")
        ax.set_ylim(-0.05, 1.05)
    axes[0][0].set_ylabel("P(named first)")
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot(rows, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.discrepancy_loop import LOOP_CASES

    # the cases with a proposed flight flown (an effect the default flight named needs none)
    cases = [c for c in LOOP_CASES if c != "none" and any(r["case"] == c and r["after"] for r in rows)]
    fig, ax = plt.subplots(figsize=(8.5, 4.2))
    for i, case in enumerate(cases):
        rs = [r for r in rows if r["case"] == case]
        jit = np.linspace(-0.15, 0.15, len(rs)) if len(rs) > 1 else [0.0]
        for j, r in zip(jit, rs, strict=True):
            a = r["after"] or {}
            ax.scatter(i + j - 0.2, r["before"]["strength_min"] or np.nan, marker="v", color="tab:red",
                       label="default flight (30 s tour)" if i == 0 and j == jit[0] else None)
            ax.scatter(i + j, a.get("predicted_strength_min") or np.nan, marker="o", facecolors="none",
                       edgecolors="tab:blue", label="proposed: predicted on the model" if i == 0 and j == jit[0]
                       else None)
            named = a.get("correct")
            ax.scatter(i + j + 0.2, a.get("strength_min") or np.nan, marker="o",
                       color="tab:blue" if named else "tab:gray",
                       label="proposed, flown with the truth (filled: named)" if i == 0 and j == jit[0] else None)
        ax.hlines(rs[0]["s_true"], i - 0.35, i + 0.35, color="k", lw=2, label="truth" if i == 0 else None)
    ax.axhline(1.0, color="k", lw=0.5, ls=":")
    ax.set_yscale("log")
    ax.set_xticks(range(len(cases)))
    ax.set_xticklabels([c.replace("_", "\n") for c in cases])
    ax.set_ylabel("minimum detectable strength\n(x the parameter file's)")
    ax.set_title("Designed flights: missed on the default flight, proposed, flown, named")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    from experiments.discrepancy_loop import LOOP_CASES, run_loop

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="7300-7302")
    ap.add_argument("--cases", default="all")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--table", default=None)
    ap.add_argument("--plot", default=None)
    ap.add_argument("--strengths", default=None,
                    help="detection power: these strengths (the grid's units, comma-separated) instead of the cases'")
    args = ap.parse_args(argv)
    cases = list(LOOP_CASES) if args.cases == "all" else args.cases.split(",")
    done = _load(args.cache, bool(args.strengths))
    strengths = [float(x) for x in args.strengths.split(",")] if args.strengths else [None]

    def key(c, s, st):
        return (c, s) if st is None else (c, s, st)

    jobs = [key(c, s, st) for c in cases for s in _seeds(args.seeds) for st in strengths
            if key(c, s, st) not in done]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as ex:
        for r in ex.map(run_loop, jobs):
            done[key(r["case"], r["seed"], r["strength"] if args.strengths else None)] = r
            a = r["after"] or {}
            print(f"{r['case']} {r['seed']}: before {r['before']['named']}, after {a.get('named')} "
                  f"z {a.get('z')}", flush=True)
            if args.cache:
                with open(args.cache, "a") as f:
                    f.write(json.dumps(r) + "\n")
    rows = [done[k] for k in sorted(done) if k[0] in cases and k[1] in _seeds(args.seeds)]
    if args.strengths:
        rows = [r for r in rows if r["strength"] in strengths]
        text = curve_table(rows)
        print(text)
        if args.table:
            with open(args.table, "w") as f:
                f.write(text + "\n")
        if args.plot:
            plot_curves(rows, args.plot)
        return 0
    text = table(rows)
    print(text)
    if args.table:
        with open(args.table, "w") as f:
            f.write(text + "\n")
    if args.plot:
        plot(rows, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
