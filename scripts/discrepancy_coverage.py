"""Coverage of the discrepancy workflow's reported parameter uncertainties over seeds (issue 13, item 1).

Hides each effect (``--effects``) in the designed flights of :mod:`experiments.discrepancy_cases` at strengths
drawn from ``RANGES`` (seeds ``--seed0`` + 0..n-1), runs the workflow (one effect), and counts how often the
truth lies inside the fitted value +- 1 and +- 2 reported standard deviations, for each of the three
uncertainties a fit carries: Gauss-Newton (``std_gauss_newton``), the horizon-clustered sandwich
(``std_sandwich``) and the reported one (``std``, the larger of the two). Calibrated: about 68 % and 95 %. The
mean z (fitted - truth over the reported sigma) shows a bias.

Usage::

    nice python scripts/discrepancy_coverage.py --seeds 6 --effects tail_gyro,motor_torque,ground_effect \\
        --jobs 2 --cache coverage.jsonl [--from-power power.jsonl]

(``--seeds 0`` with ``--from-power``: only the detection-power cells.)

The table recorded in docs/discrepancy.md ("Calibrated uncertainties") comes from this script.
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

KINDS = ("std_gauss_newton", "std_sandwich", "std")


def one(job):
    from experiments.discrepancy_cases import FLIGHTS, CaseSpec, run_case

    effect, seed = job
    r = run_case(CaseSpec((effect,), seed=seed, **FLIGHTS.get(effect, {})))
    rows = []
    if r["named"] and r["named"][0]["name"] == effect:
        n = r["named"][0]
        for k, v in n["parameters"].items():
            if k in r["truth"]:
                rows.append({"parameter": k, "truth": r["truth"][k], "value": v,
                             **{kind: n[kind][k] for kind in KINDS}})
    return {"effect": effect, "seed": seed, "named": [n["label"] for n in r["named"]], "rows": rows}


def power_rows(caches) -> list:
    """The named parameters of scripts/detection_power.py's cells (runs at 1x and 2x strength) as coverage rows."""
    rows = []
    for path in caches:
        with open(path) as f:
            for line in f:
                r = json.loads(line)
                if r["strength"] < 1.0:
                    continue
                for p in r["parameters"]:
                    if p.get("std_gauss_newton") is not None:
                        rows.append({"effect": r["name"], "parameter": p["name"], "truth": p["truth"],
                                     "value": p["value"], "std": p["std"], "std_gauss_newton": p["std_gauss_newton"],
                                     "std_sandwich": p["std_sandwich"]})
    return rows


def table(rows, named=None) -> str:
    """Markdown: per effect and parameter, the fraction of |fitted - truth| within 1 and 2 sigma of each kind."""
    named = named or {}
    out = ["| effect | parameter | named | n | " + " | ".join(f"{k}: 1 / 2 sigma" for k in KINDS)
           + " | mean z (reported) |", "|---|---|---|---|" + "---|" * len(KINDS) + "---|"]
    for e, p in sorted({(row["effect"], row["parameter"]) for row in rows}):
        rs = [row for row in rows if row["effect"] == e and row["parameter"] == p]
        cells = []
        for kind in KINDS:
            z = np.array([(row["value"] - row["truth"]) / row[kind] for row in rs if row[kind] > 0])
            cells.append(f"{100 * np.mean(np.abs(z) <= 1):.0f} % / {100 * np.mean(np.abs(z) <= 2):.0f} %"
                         if z.size else "")
        zr = np.array([(row["value"] - row["truth"]) / row["std"] for row in rs if row["std"] > 0])
        out.append(f"| {e} | {p.rsplit('.', 1)[1]} | {named.get(e, '')} | {len(rs)} | " + " | ".join(cells)
                   + (f" | {np.mean(zr):+.2f} |" if zr.size else " | |"))
    z_all = {k: np.array([(row["value"] - row["truth"]) / row[k] for row in rows if row[k] > 0]) for k in KINDS}
    out.append("| all | | | " + str(len(rows)) + " | " + " | ".join(
        f"{100 * np.mean(np.abs(z) <= 1):.0f} % / {100 * np.mean(np.abs(z) <= 2):.0f} %" if z.size else ""
        for z in z_all.values()) + " | |")
    return "\n".join(out)


def main(argv=None) -> int:
    from experiments.discrepancy_cases import RANGES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--effects", default="tail_gyro,motor_torque,ground_effect,hinge_offset")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--seed0", type=int, default=9100)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--cache", default="discrepancy_coverage.jsonl")
    ap.add_argument("--from-power", metavar="CACHE[,CACHE...]",
                    help="add the named parameters of scripts/detection_power.py's cells at 1x and 2x")
    a = ap.parse_args(argv)
    effects = a.effects.split(",")
    bad = [e for e in effects if e not in RANGES or not RANGES[e]]
    if bad:
        print(f"no fitted parameter to cover for {', '.join(bad)}; choose from "
              f"{', '.join(e for e in RANGES if RANGES[e])}", file=sys.stderr)
        return 2
    done = {}
    if os.path.exists(a.cache):
        with open(a.cache) as f:
            for line in f:
                r = json.loads(line)
                done[(r["effect"], r["seed"])] = r
    jobs = [(e, a.seed0 + i) for e in effects for i in range(a.seeds)]
    todo = [j for j in jobs if j not in done]
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        for r in ex.map(one, todo):
            done[(r["effect"], r["seed"])] = r
            with open(a.cache, "a") as f:
                f.write(json.dumps(r) + "\n")
            print(r["effect"], r["seed"], r["named"], flush=True)
    rows = [{**row, "effect": r["effect"]} for j in jobs for r in [done[j]] for row in r["rows"]]
    named = {e: f"{sum(bool(done[j]['rows']) for j in jobs if j[0] == e)}/{sum(j[0] == e for j in jobs)}"
             for e in effects}
    if a.from_power:
        rows += power_rows(a.from_power.split(","))
    print(table(rows, named))
    return 0


if __name__ == "__main__":
    sys.exit(main())
