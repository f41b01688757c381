"""How much of a named effect's refit error comes from the flight's ground-height estimate.

``sysid.discrepancy.replay.prepare`` puts the ground at the median of the first resting readings (at most 20
frames, 0.4 s, of the tracker's 12.7 mm noise on the detection-power flights). The default model has the
ground effect on, so an error in that estimate is an error in the hub height of every horizon of the flight:
one error common to the whole flight, proportional to the tracker noise, whose effect on the heave grows with
the horizon length. This script refits the named effect on the training horizons of 2 s and 4 s twice, with
the estimated ground and with the simulator's true one, on cells of the detection-power grid
(``experiments.discrepancy_cases.power_spec``). docs/discrepancy.md ("The ground height") has its output.

    python scripts/ground_height_bias.py servo_delay:5000,5001,5002 rotor_speed:5002
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np


def refits(name: str, seed: int, strength: float = 1.0, design: str = "designed") -> str:
    from experiments.discrepancy_cases import make_case, power_spec
    from sysid import discrepancy as D
    from sysid.discrepancy.fit import fit_candidate
    from sysid.discrepancy.options import Options
    from sysid.discrepancy.replay import prepare, replay, subset

    data, model, truth = make_case(power_spec(name, strength, seed, design))
    res = D.run(data, model, max_effects=1)
    if not res.named:
        return f"{name} seed {seed}: nothing named"
    ev = res.named[0]
    z_true = data.meta["truth_state"][:, 2]
    out, err_mm = [], 0.0
    for h in (2.0, 4.0):
        opt = replace(Options(), horizon_s=h)
        ph = prepare(data, ev.params, opt)
        n_fit = max(4, int(opt.max_fit_horizons * min(1.0, opt.long_horizon_s / h)))   # as workflow._refit
        keep = subset(np.flatnonzero(ph.train), n_fit)
        ph = replace(ph, K0=ph.K0[keep], train=np.ones(keep.size, bool))
        err = float(np.median(ph.Ymeas[:, 2] - z_true))   # the estimated ground's error (m; noise averages out)
        err_mm = 1e3 * err
        Y = ph.Ymeas.copy()
        Y[:, 2] -= err
        for tag, pp in (("estimated ground", ph), ("true ground", replace(ph, Ymeas=Y, z_shift_m=ph.z_shift_m - err))):
            fit = fit_candidate(pp, replay(pp, ev.params), ev.candidate, scan=False)
            vals = [f"{k.split('.')[-1]} {100 * (v / truth[k] - 1):+.1f} %"
                    for k, v in zip(ev.candidate.parameters, fit.theta) if isinstance(truth.get(k), float) and truth[k]]
            out.append(f"{h:g} s, {tag}: " + ", ".join(vals))
    return f"{name} seed {seed} (ground estimate off by {err_mm:+.1f} mm): " + "; ".join(out)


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
