"""Look-alikes over seeds (docs/discrepancy.md, "Look-alikes"): servo_dynamics and servo_delay hidden, how often
each is named, declared a look-alike of the other, or named as the other.

    python scripts/lookalike_seeds.py [--seeds 8] [--designs tour,designed] [--jsonl OUT]

servo_dynamics at the file's values (5/5/8 Hz), servo_delay with tau drawn from 20-60 ms
(experiments.discrepancy_cases.RANGES); "tour" is the 30 s hover tour, "designed" the effect's designed flight
(the 120 s load flight, experiments.discrepancy_cases.FLIGHTS). Seeds 6101.. and 6201.. (the tests use 6100 and
6200). One line per case as JSON (--jsonl), then the table.
"""

from __future__ import annotations

import argparse
import json
import time

from experiments.discrepancy_cases import FLIGHTS, CaseSpec, make_case

SEED0 = {"servo_dynamics": 6101, "servo_delay": 6201}
OTHER = {"servo_dynamics": "servo_delay", "servo_delay": "servo_dynamics"}


def run_one(effect: str, seed: int, design: str) -> dict:
    from sysid import discrepancy as D

    spec = CaseSpec((effect,), seed=seed, **(dict(FLIGHTS[effect]) if design == "designed" else {}))
    data, model, truth = make_case(spec)
    t0 = time.process_time()
    res = D.run(data, model, max_effects=1)
    cpu = time.process_time() - t0
    names = [ev.candidate.name for ev in res.named]
    declared = [r for r in res.lookalikes if not r.decided]
    if not names:
        outcome = "nothing"
    elif declared:
        outcome = "declared"
    elif names[0] == effect:
        outcome = "named"
    elif names[0] == OTHER[effect]:
        outcome = "named " + OTHER[effect]
    else:
        outcome = "named " + names[0]
    return {"effect": effect, "seed": seed, "design": design, "truth": truth, "outcome": outcome,
            "named": [ev.candidate.label for ev in res.named], "verdict": D.verdict(res), "cpu_s": round(cpu, 1),
            "lookalikes": [{"names": r.names, "decided": r.decided, "winner": r.winner, "score_z": r.score_z,
                            "scores": r.scores, "evidence": r.evidence, "significant": r.significant, "fits": r.fits,
                            "excitation_factor": r.separating["excitation_factor"],
                            "servo": r.separating["servo"]} for r in res.lookalikes]}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--designs", default="tour,designed")
    ap.add_argument("--jsonl", default=None)
    a = ap.parse_args(argv)
    rows = []
    out = open(a.jsonl, "w") if a.jsonl else None
    try:
        for design in a.designs.split(","):
            for effect in ("servo_dynamics", "servo_delay"):
                for k in range(a.seeds):
                    r = run_one(effect, SEED0[effect] + k, design)
                    rows.append(r)
                    line = json.dumps(r)
                    print(line, flush=True)
                    if out:
                        out.write(line + "\n")
                        out.flush()
    finally:
        if out:
            out.close()
    print("\n| hidden | flight | seeds | named | declared | named as the other | other |")
    print("|---|---|---|---|---|---|---|")
    for design in a.designs.split(","):
        for effect in ("servo_dynamics", "servo_delay"):
            rs = [r for r in rows if r["design"] == design and r["effect"] == effect]
            n = {o: sum(r["outcome"] == o for r in rs) for o in ("named", "declared", "named " + OTHER[effect])}
            rest = len(rs) - sum(n.values())
            print(f"| {effect} | {design} | {len(rs)} | {n['named']} | {n['declared']} | "
                  f"{n['named ' + OTHER[effect]]} | {rest} |")


if __name__ == "__main__":
    main()
