"""How much of a named effect's refit error comes from the flight's ground-height estimate.

``sysid.discrepancy.replay.ground_height`` estimates the ground from the tracker's noisy readings (on the
detection-power flights, armed from the first frame with the collective coming up, the median of the 30-40 frames
the skids rest: good to about 2.8 mm; before issue 26's take-off rule the lowest point of the 13-frame smoothed
height, stated good to 3.5 mm and leaning one way). The default model has the ground effect on, so an error in
that estimate is an error in the hub height of every horizon of the flight: one error common to the whole flight,
proportional to the tracker noise, whose effect on the heave grows with the horizon length. This script refits
the named effect on the training horizons of 2 s and of the longest length the workflow refits on (4 s, or 3 s on a
30 s flight), twice (``workflow.refit_candidate``), with the estimated ground and with the simulator's true one, on
cells of the detection-power grid (``experiments.discrepancy_cases.power_spec``). docs/discrepancy.md
("The ground height") has its output.

    python scripts/ground_height_bias.py servo_delay:5000,5001,5002 rotor_speed:5002
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def refits(name: str, seed: int, strength: float = 1.0, design: str = "designed") -> str:
    from experiments.discrepancy_cases import make_case, power_spec
    from sysid import discrepancy as D
    from sysid.discrepancy.options import Options
    from sysid.discrepancy.workflow import refit_candidate, refit_lengths

    data, model, truth = make_case(power_spec(name, strength, seed, design))
    res = D.run(data, model, max_effects=1)
    if not res.named:
        return f"{name} seed {seed}: nothing named"
    ev = res.named[0]
    opt = Options()
    # the estimated ground's error (m): the readings' median offset from the simulator's z (noise averages out)
    err = float(np.median(D.prepare(data, ev.params, opt).Ymeas[:, 2] - data.meta["truth_state"][:, 2]))
    out = []
    # 2 s, and the longest length the workflow's refit takes (the first of refit_lengths that refits)
    longest = next((h for h in refit_lengths(opt, opt.long_horizon_s)
                    if refit_candidate(data, model, ev.params, ev.candidate, h, opt, None) is not None), None)
    for h in [opt.long_horizon_s] + ([longest] if longest else []):
        for tag, shift in (("estimated ground", 0.0), ("true ground", err)):
            fit = refit_candidate(data, model, ev.params, ev.candidate, h, opt, None, shift)
            if fit is None:
                out.append(f"{h:g} s, {tag}: no refit (fewer than 4 training horizons replay, or undetermined)")
                continue
            vals = [f"{k.split('.')[-1]} {100 * (v / truth[k] - 1):+.1f} %"
                    for k, v in zip(ev.candidate.parameters, fit.theta, strict=True)
                    if isinstance(truth.get(k), float) and truth[k]]
            out.append(f"{h:g} s, {tag}: " + ", ".join(vals))
    return f"{name} seed {seed} (ground estimate off by {1e3 * err:+.1f} mm): " + "; ".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cells", nargs="+", help="EFFECT:SEED[,SEED...] (1x, designed tour)")
    a = ap.parse_args(argv)
    for cell in a.cells:
        name, _, seeds = cell.partition(":")
        for s in (seeds or "5000").split(","):
            print(refits(name, int(s)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
