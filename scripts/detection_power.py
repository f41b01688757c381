"""Detection power of the discrepancy workflow as a curve (issue 13, item 5).

Every library effect, the data edits that the all-axes library effects do not produce (a cyclic-only delay, a
cyclic rate limit, a 3 Hz cyclic lag, gusty wind, a tracker bias) and a negative control are hidden in designed
flights (:mod:`experiments.discrepancy_cases`, ``POWER_EFFECTS``) at multiples of a realistic strength, over
seeds, on two flight designs: the effect's designed flight (the hover tour, or the longer or faster flight
``FLIGHTS`` gives it) and a plain 30 s hover with multisine sticks (``hold``). Per cell it records the naming
rate, the false-naming rate, the "unexplained" rate (and "unexplained" on a channel that is fine after the naming), the
parameter error and its sigma coverage, and whether the excitation report of the given model predicted that the
flight would show the effect at its true strength, against what happened.

Usage::

    nice python scripts/detection_power.py --seeds 3 --strengths 0.25,0.5,1,2 --designs designed,hold \\
        --effects all --jobs 2 --cache power.jsonl --table power.md --plot power.png

``--effects`` takes names of ``POWER_EFFECTS`` (``none`` is the negative control, ``edit:...`` the edits);
the switches without a strength (flybar, tail_side_force) and the negative control run at 1x only; for the
governor, the servo dynamics, the compliance and the rate-limit and lag edits the strength is the effect's
slowness or softness (``PowerEffect.powers``: a bandwidth, rate limit, governor gain or stiffness as 1/strength).
Cells already in ``--cache`` are not run again, so a
reduced grid can be extended later. ``--renew-predictions`` recomputes only the excitation report's predictions of
the cached cells at the current code (the report does not feed the naming) and rewrites the cache. The table and
the plot in docs/discrepancy.md ("Detection power") come from this script.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

# scripts/coverage.py (identify's coverage script) would shadow the coverage package that numba probes
sys.path[:] = [d for d in sys.path if os.path.abspath(d or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402


def cells(effects, strengths, seeds, designs):
    from experiments.discrepancy_cases import POWER_EFFECTS

    out = []
    for name in effects:
        pe = POWER_EFFECTS[name]
        for design in designs:
            for s in (strengths if pe.scaled else [1.0]):
                for seed in seeds:
                    out.append((name, float(s), int(seed), design))
    return out


def _key(c):
    return f"{c[0]}|{c[1]:g}|{c[2]}|{c[3]}"


def load_cache(path):
    done = {}
    if path and os.path.exists(path):
        with open(path) as f:
            for line in f:
                if line.strip():
                    r = json.loads(line)
                    done[_key((r["name"], r["strength"], r["seed"], r["design"]))] = r
    return done


def summarise(rows):
    """Per (effect, design, strength): the rates and the parameter statistics."""
    groups = {}
    for r in rows:
        groups.setdefault((r["name"], r["design"], r["strength"]), []).append(r)
    out = []
    for (name, design, s), rs in sorted(groups.items()):
        n = len(rs)
        z = [p["z"] for r in rs for p in r["parameters"] if p["z"] is not None]
        rel = [abs(p["error"] / p["truth"]) for r in rs for p in r["parameters"] if p["truth"]]
        pred = [r for r in rs if r.get("predicted")]
        out.append({
            "effect": name, "design": design, "strength": s, "n": n,
            "named": sum(r["correct"] for r in rs) / n, "false": sum(r["false"] for r in rs) / n,
            "unexplained": sum(bool(r["unexplained"]) for r in rs) / n,
            "unexplained_on_fixed": sum(bool(r.get("unexplained_on_fixed")) for r in rs),
            "unexplained_on_reduced": sum(bool(r.get("unexplained_on_reduced")) for r in rs),
            "rel_error_median": float(np.median(rel)) if rel else None,
            "cover1": float(np.mean(np.abs(z) <= 1)) if z else None,
            "cover2": float(np.mean(np.abs(z) <= 2)) if z else None, "n_z": len(z),
            "predicted_shows": sum(r["predicted"]["shows"] for r in pred),
            "predicted_shows_named": sum(r["predicted"]["shows"] and r["correct"] for r in pred),
            "predicted_n": len(pred),
            "named_as": sorted({r["named"][0] for r in rs if r["named"]}),
        })
    return out


def _pct(v):
    return "" if v is None else f"{100 * v:.0f} %"


def table(summary) -> str:
    lines = ["| hidden | flight | strength | n | named | false | unexplained (on a fine / a reduced channel) | "
             "median abs error | within 1 / 2 sigma | excitation report | named as |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in summary:
        cov = "" if g["cover1"] is None else f"{_pct(g['cover1'])} / {_pct(g['cover2'])} ({g['n_z']})"
        pred = (f"{g['predicted_shows']}/{g['predicted_n']} say shows, {g['predicted_shows_named']} of them named"
                if g["predicted_n"] else "(no prediction)")
        lines.append(f"| {g['effect']} | {g['design']} | {g['strength']:g}x | {g['n']} | {_pct(g['named'])} | "
                     f"{_pct(g['false'])} | {_pct(g['unexplained'])} "
                     f"({g['unexplained_on_fixed']} / {g['unexplained_on_reduced']}) | "
                     f"{_pct(g['rel_error_median'])} | {cov} | {pred} | {', '.join(g['named_as']) or '-'} |")
    return "\n".join(lines)


def coverage_table(rows) -> str:
    """Sigma coverage pooled over every cell where the hidden effect was named (all strengths, both designs):
    per effect and overall, the share of fitted parameters whose truth is within 1 and 2 reported sigma."""
    per = {}
    for r in rows:
        for p in r["parameters"]:
            if p["z"] is not None:
                per.setdefault(r["name"], []).append(p["z"])
    lines = ["| hidden | parameters | within 1 sigma | within 2 sigma | mean z |", "|---|---|---|---|---|"]
    every = []
    for name in sorted(per):
        z = np.array(per[name])
        every += list(z)
        lines.append(f"| {name} | {z.size} | {_pct(np.mean(np.abs(z) <= 1))} | {_pct(np.mean(np.abs(z) <= 2))} | "
                     f"{np.mean(z):+.2f} |")
    if every:
        z = np.array(every)
        lines.append(f"| all | {z.size} | {_pct(np.mean(np.abs(z) <= 1))} | {_pct(np.mean(np.abs(z) <= 2))} | "
                     f"{np.mean(z):+.2f} |")
    return "\n".join(lines)


def targets(rows) -> str:
    """The issue's targets over the cells: naming at 1x on the designed flight per library effect, false naming
    overall, "unexplained" on a channel the named effect fixed (fine after the naming: its held-out excess within
    the flagging ratio of the noise), and "the report says it shows, it is shown"."""
    lib = [r for r in rows if r["design"] == "designed" and r["strength"] == 1.0 and not r["name"].startswith("edit:")
           and r["name"] != "none"]
    by = {}
    for r in lib:
        by.setdefault(r["name"], []).append(r["correct"])
    worst = min(by, key=lambda n: np.mean(by[n])) if by else None
    shows = [r for r in rows if r.get("predicted") and r["predicted"]["shows"]]
    unseen = [r for r in rows if r.get("predicted") and not r["predicted"]["shows"]]
    missed = sorted({_key((r["name"], r["strength"], r["seed"], r["design"])) for r in shows if not r["correct"]})
    fixed = [r for r in rows if r.get("unexplained_on_fixed")]
    reduced = [r for r in rows if r.get("unexplained_on_reduced")]
    out = [f"correct naming at 1x on the designed flight, lowest over the library effects: "
           f"{_pct(np.mean(by[worst])) if worst else '-'} ({worst})",
           f"false naming: {sum(r['false'] for r in rows)} of {len(rows)} cells "
           f"({_pct(sum(r['false'] for r in rows) / max(len(rows), 1))})",
           f"'unexplained' on a channel the named effect fixed (fine after it): {len(fixed)} cells"
           + (f" ({', '.join(sorted({r['name'] for r in fixed}))})" if fixed else "")
           + f"; on a channel whose excess it reduced: {len(reduced)} cells"
           + (f" ({', '.join(sorted({r['name'] for r in reduced}))})" if reduced else ""),
           f"the report says the flight shows the effect: {len(shows)} cells, named in "
           f"{sum(r['correct'] for r in shows)}"
           + (f" (not: {', '.join(missed)})" if missed else ""),
           f"the report says it would not show, and it was named (the report conservative): "
           f"{sum(r['correct'] for r in unseen)} of {len(unseen)} cells"]
    return "\n".join("* " + line for line in out)


def plot(summary, path):
    """Left: correct naming against strength on the designed flights (effects run at several strengths).
    Right: at 1x, per effect, correct and false naming on each flight design."""
    import matplotlib  # start-up time

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(14.5, 6), gridspec_kw={"width_ratios": [1, 1.3]})
    curves = sorted({g["effect"] for g in summary if g["design"] == "designed" and g["strength"] != 1.0})
    styles = ["o-", "s--", "^-.", "D:", "v-", "P--", "X-."]
    for i, name in enumerate(curves):
        gs = sorted((g for g in summary if g["design"] == "designed" and g["effect"] == name),
                    key=lambda g: g["strength"])
        ax.plot([g["strength"] for g in gs], [100 * g["named"] + 1.5 * (i - len(curves) / 2) for g in gs],
                styles[i % len(styles)], label=name, alpha=0.85)
    ax.set_xscale("log", base=2)
    ax.set_xlabel("strength (x realistic)")
    ax.set_ylabel("correct naming, % of seeds (lines offset by 1.5 % to separate them)")
    ax.set_title("designed flight: naming against strength")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    names = sorted({g["effect"] for g in summary if g["strength"] == 1.0})
    designs = sorted({g["design"] for g in summary})
    h = 0.8 / len(designs)
    for k, design in enumerate(designs):
        by = {g["effect"]: g for g in summary if g["design"] == design and g["strength"] == 1.0}
        y = [n + k * h for n in range(len(names))]
        bx.barh(y, [100 * by[n]["named"] if n in by else 0 for n in names], height=h, label=f"{design}: correct")
        bx.barh(y, [100 * by[n]["false"] if n in by else 0 for n in names], height=h * 0.45, color="red",
                label=f"{design}: false" if k == 0 else None)
        for yy, n in zip(y, names, strict=True):
            if n not in by:
                bx.text(1, yy, "not run", va="center", fontsize=7, color="grey")
    bx.set_yticks([n + 0.4 - h / 2 for n in range(len(names))], names, fontsize=8)
    bx.set_xlabel("% of seeds at 1x")
    bx.set_title("1x: correct and false naming (none: false naming of the negative control)")
    bx.grid(True, axis="x", alpha=0.3)
    bx.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main(argv=None) -> int:
    from experiments.discrepancy_cases import POWER_EFFECTS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--effects", default="all", help="comma-separated POWER_EFFECTS names, or all")
    ap.add_argument("--strengths", default="0.25,0.5,1,2")
    ap.add_argument("--seeds", default="3", help="a count (seeds 0..n-1, offset 5000) or a comma list")
    ap.add_argument("--designs", default="designed,hold")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--cache", default="detection_power.jsonl", help="JSON lines of finished cells (resumed)")
    ap.add_argument("--table", help="write the markdown table here")
    ap.add_argument("--plot", help="write the PNG plot here")
    ap.add_argument("--report", metavar="CACHE[,CACHE...]",
                    help="run nothing: the table and plot of every cell in these caches (several runs merged)")
    ap.add_argument("--renew-predictions", action="store_true",
                    help="recompute the excitation report's prediction of every cell of the grid found in --cache "
                         "at this code, keep the naming (the report does not feed it) and rewrite the cache")
    a = ap.parse_args(argv)
    if a.report:
        rows = {}
        for path in a.report.split(","):
            rows.update(load_cache(path))
        return _write(summarise(list(rows.values())), a, list(rows.values()))
    names = list(POWER_EFFECTS) if a.effects == "all" else a.effects.split(",")
    unknown = [n for n in names if n not in POWER_EFFECTS]
    if unknown:
        print(f"unknown effect(s) {', '.join(unknown)}; choose from {', '.join(POWER_EFFECTS)}", file=sys.stderr)
        return 2
    designs = a.designs.split(",")
    if set(designs) - {"designed", "hold"}:
        print("--designs: designed and/or hold", file=sys.stderr)
        return 2
    seeds = ([5000 + i for i in range(int(a.seeds))] if "," not in a.seeds and int(a.seeds) < 1000
             else [int(s) for s in a.seeds.split(",")])
    strengths = [float(s) for s in a.strengths.split(",")]
    todo = cells(names, strengths, seeds, designs)
    done = load_cache(a.cache)
    if a.renew_predictions:
        return _renew_predictions(a, todo, done)
    run = [c for c in todo if _key(c) not in done]
    print(f"{len(todo)} cells, {len(todo) - len(run)} cached, {len(run)} to run", flush=True)
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        for r in ex.map(_run_one, run):
            done[_key((r["name"], r["strength"], r["seed"], r["design"]))] = r
            with open(a.cache, "a") as f:
                f.write(json.dumps(r) + "\n")
            print(f"{time.time() - t0:6.0f} s  {r['name']} {r['strength']:g}x seed {r['seed']} {r['design']}: "
                  f"{r['verdict']}", flush=True)
    return _write(summarise([done[_key(c)] for c in todo]), a, [done[_key(c)] for c in todo])


def _renew_predictions(a, todo, done) -> int:
    """--renew-predictions: the prediction of every cached cell of ``todo`` recomputed, the cache rewritten."""
    have = [c for c in todo if _key(c) in done]
    print(f"{len(have)} cached cells of {len(todo)}: renewing their predictions", flush=True)
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        for c, pred in zip(have, ex.map(_predict_one, have), strict=True):
            done[_key(c)]["predicted"] = pred
    tmp = a.cache + ".tmp"
    with open(tmp, "w") as f:
        for r in done.values():
            f.write(json.dumps(r) + "\n")
    os.replace(tmp, a.cache)
    print(f"{time.time() - t0:.0f} s", flush=True)
    return _write(summarise([done[_key(c)] for c in have]), a, [done[_key(c)] for c in have])


def _predict_one(cell):
    from experiments.discrepancy_cases import power_prediction
    from sitl.errors import HeliSitlError

    try:
        return power_prediction(cell)
    except HeliSitlError:
        return None


def _run_one(cell):
    """run_power_case, with a cell whose flight or workflow fails recorded as such (the grid goes on)."""
    from experiments.discrepancy_cases import run_power_case
    from sitl.errors import HeliSitlError

    try:
        return run_power_case(cell)
    except HeliSitlError as exc:
        name, strength, seed, design = cell
        return {"name": name, "strength": strength, "seed": seed, "design": design, "named": [],
                "verdict": f"failed: {exc}", "unexplained": [], "correct": False, "false": False,
                "parameters": [], "predicted": None, "error": str(exc)}


def _write(summary, a, rows=()) -> int:
    md = table(summary)
    if rows:
        md += "\n\nSigma coverage over the named cells:\n\n" + coverage_table(rows) + "\n\n" + targets(rows)
    print(md)
    if a.table:
        with open(a.table, "w") as f:
            f.write(md + "\n")
    if a.plot:
        plot(summary, a.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
