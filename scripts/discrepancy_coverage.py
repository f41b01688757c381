"""Coverage of the discrepancy workflow's reported parameter uncertainties over seeds (issue 13, item 1).

Hides each effect (``--effects``) in the designed flights of :mod:`experiments.discrepancy_cases` at strengths
drawn from ``RANGES`` (seeds ``--seed0`` + 0..n-1), runs the workflow (one effect), and counts how often the
truth lies inside the fitted value +- 1 and +- 2 reported standard deviations, for each of the three
uncertainties a fit carries: Gauss-Newton (``std_gauss_newton``), the horizon-clustered sandwich
(``std_sandwich``) and the reported one (``std``, the larger of the two). Calibrated: about 68 % and 95 %. The
mean z (fitted - truth over the reported sigma) shows a bias.

Usage::

    nice python scripts/discrepancy_coverage.py --seeds 6 --effects tail_gyro,motor_torque,ground_effect \\
        --jobs 2 --cache coverage.jsonl

The table recorded in docs/discrepancy.md ("Calibrated uncertainties") comes from this script.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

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


def main(argv=None) -> int:
    from experiments.discrepancy_cases import RANGES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--effects", default="tail_gyro,motor_torque,ground_effect,hinge_offset")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--seed0", type=int, default=9100)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--cache", default="discrepancy_coverage.jsonl")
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
    print("| effect | parameter | named | n | " + " | ".join(f"{k}: 1 / 2 sigma" for k in KINDS)
          + " | mean z (reported) |")
    print("|---|---|---|---|" + "---|" * len(KINDS) + "---|")
    for e in effects:
        rs = [done[j] for j in jobs if j[0] == e]
        named = sum(bool(r["rows"]) for r in rs)
        for p in sorted({row["parameter"] for r in rs for row in r["rows"]}):
            rows = [row for r in rs for row in r["rows"] if row["parameter"] == p]
            cells = []
            for kind in KINDS:
                z = np.array([(row["value"] - row["truth"]) / row[kind] for row in rows if row[kind] > 0])
                cells.append(f"{100 * np.mean(np.abs(z) <= 1):.0f} % / {100 * np.mean(np.abs(z) <= 2):.0f} %")
            zr = np.array([(row["value"] - row["truth"]) / row["std"] for row in rows if row["std"] > 0])
            print(f"| {e} | {p.rsplit('.', 1)[1]} | {named}/{len(rs)} | {len(rows)} | " + " | ".join(cells)
                  + f" | {np.mean(zr):+.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
