"""The K_g bias on yaw multisine flights: is it the pilot feeding the logged tracker noise back? (issue 13)

Flies the flight of the bias report, ``heli-sitl simulate --maneuver multisine:yaw --pilot hover`` (50 s, the
shipped model, K_g = 0.4 N m s/rad), over seeds, and fits the tail gyro's K_g with the discrepancy workflow's
own candidate fit (``sysid.discrepancy.fit.fit_candidate``: the effect's parameter together with every horizon's
initial states) on 1 s and 2 s horizons, from a model with the gyro off. The pilot's heading hold sees:

* ``logged``: the tracker measurement that is also logged (what the simulator does, and a real flight);
* ``independent``: the truth plus an independent noise of the same size (2 deg, 12.7 mm) from its own
  generator, so that the sticks are as excited as before but uncorrelated with the logged noise;
* ``truth``: the truth, no noise (the flight is then much less excited in yaw).

Usage::

    python scripts/kg_bias.py --pilot-sees logged,independent --seeds 12 --horizons 1,2

Prints each fit and, per mode and horizon, the mean error and its standard error over the seeds.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from dataclasses import replace

# scripts/ on sys.path would shadow packages that numba probes (see detection_power.py)
sys.path[:] = [d for d in sys.path if os.path.abspath(d or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

K_G = "effects.tail_gyro.K_g_Nms_per_rad"


def _pilot_view(mode: str, seed: int):
    """An input-provider wrapper that hands the pilot the view of ``mode`` (None: the logged measurement)."""
    from sitl.sensors import Measurement

    if mode == "logged":
        return None
    rng = np.random.default_rng(10_000 + seed)

    def view(tel, p):
        tr = tel.truth
        pos = np.array(tr.pos_I_m, float)
        eul = np.array(tr.euler_rad, float)
        if mode == "independent":
            pos = pos + rng.standard_normal(3) * p["sensors.position_noise_m"]
            eul = eul + rng.standard_normal(3) * np.radians(p["sensors.attitude_noise_deg"])
        return replace(tel, measurement=Measurement(tel.measurement.time_s, pos, eul))
    return view


def fit_kg(mode: str, seed: int, horizons=(1.0, 2.0)) -> dict:
    """{horizon_s: (K_g, std)} of one flight whose pilot sees ``mode``."""
    import scenarios.headless as SH
    from sitl.params import load_params
    from sysid import discrepancy as D
    from sysid.discrepancy.fit import fit_candidate
    from sysid.shooting import subset

    p = load_params()
    model = p.with_values({"effects.tail_gyro.enabled": False})
    view = _pilot_view(mode, seed)
    original = SH.PilotProvider.__call__
    if view is not None:
        SH.PilotProvider.__call__ = lambda self, tel: original(self, view(tel, p))
    try:
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "yaw.tlog")
            SH.simulate(p, maneuver="multisine:yaw", pilot="hover", seed=seed, tlog=path)
            data = D.from_log(path, model)
    finally:
        SH.PilotProvider.__call__ = original
    cand = next(c for c in D.candidates(model) if c.name == "tail_gyro")
    out = {}
    for h in horizons:
        opt = D.Options()
        ph = D.prepare(data, model, replace(opt, horizon_s=h))
        keep = subset(np.flatnonzero(ph.train), opt.max_fit_horizons)
        ph = replace(ph, K0=ph.K0[keep], train=np.ones(keep.size, bool))
        fit = fit_candidate(ph, D.replay(ph, model), cand)
        out[h] = (float(fit.theta[0]), float(fit.std[0]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pilot-sees", default="logged,independent", help="logged, independent and/or truth")
    ap.add_argument("--seeds", type=int, default=8, help="seeds 0..n-1")
    ap.add_argument("--horizons", default="1,2", help="horizon lengths, s (comma-separated)")
    a = ap.parse_args(argv)
    modes = a.pilot_sees.split(",")
    bad = set(modes) - {"logged", "independent", "truth"}
    if bad:
        print(f"--pilot-sees: unknown {', '.join(sorted(bad))}; choose logged, independent, truth", file=sys.stderr)
        return 2
    from sitl.params import load_params

    truth = load_params()[K_G]
    rows = []
    for mode in modes:
        for seed in range(a.seeds):
            for h, (v, s) in fit_kg(mode, seed, tuple(float(x) for x in a.horizons.split(","))).items():
                rows.append((mode, h, v))
                print(f"{mode:11s} seed {seed} {h:g} s: K_g error {100 * (v / truth - 1):+6.1f} % "
                      f"(1 sigma {100 * s / truth:.1f} %)", flush=True)
    print("\n| pilot sees | horizons | mean K_g error | standard error | seeds |\n|---|---|---|---|---|")
    for mode in modes:
        for h in sorted({r[1] for r in rows}):
            v = np.array([r[2] for r in rows if r[0] == mode and r[1] == h]) / truth - 1
            sem = v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else float("nan")
            print(f"| {mode} | {h:g} s | {100 * v.mean():+.1f} % | {100 * sem:.1f} % | {v.size} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
