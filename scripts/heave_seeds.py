"""Heave identification over seeds (docs/identification.md, the heave tables).

Flies the tests' two heave-stand cases (defaults; ground effect x0.7, K5 x1.3, K6 x0.7) for
``--duration`` s at seeds ``0..--seeds-1`` with the real vehicle, identifies each with and
without the IMU, and prints per record the error of K1, K2, K3K4, K5, K6 against the trim-height
truth (:func:`sysid.physical.truth`) and the z-score against the truth as flown
(:func:`std_coverage.heave_truth_as_flown`).

Usage::

    python scripts/heave_seeds.py --seeds 5 --duration 120 --logs /tmp/heave_logs
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from std_coverage import PARAMS  # noqa: E402 (after the path insert)

K5, K6 = "effects.collective_compliance.K5_per_s", "effects.collective_compliance.K6_per_s2"
CASES = {"default": {}, "moved": {"effects.ground_effect.strength": 0.7, K5: 27.7 * 1.3, K6: 5760 * 0.7}}
#: parameter name in the result -> key of sysid.physical.truth: the coverage study's heave parameters
NAMES = PARAMS["heave"]


def main(argv=None) -> int:
    from std_coverage import heave_truth_as_flown

    from experiments.stands import fly_stand
    from flightlog.tlog import read_tlog
    from sitl.params import load_params
    from sysid import physical
    from sysid.identify import identify_log

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--logs", default="/tmp/heave_logs")
    args = ap.parse_args(argv)
    os.makedirs(args.logs, exist_ok=True)
    for case, updates in CASES.items():
        params = load_params().with_values({"effects.flybar.model": "quasi_steady"}).with_values(updates)
        for seed in range(args.seeds):
            path = os.path.join(args.logs, f"{case}_{args.duration:g}s_s{seed}.tlog")
            if not os.path.exists(path):
                fly_stand(path + ".tmp", params, "heave", duration_s=args.duration, seed=seed)
                os.replace(path + ".tmp", path)
            trim = physical.truth(params, "heave")
            flown = dict(trim, **heave_truth_as_flown(path, params))
            for sensors in ("auto", "height"):
                res = identify_log(read_tlog(path), axis="heave", params=params, heave_sensors=sensors)
                axis = res.axes["heave"]
                cells = []
                for name, key in NAMES.items():
                    e = axis.parameters[name]
                    if e.value is None or not e.std:
                        cells.append(f"{key} undetermined")
                        continue
                    cells.append(f"{key} {100 * (e.value / trim[key] - 1):+.2f} % "
                                 f"({e.value:.5g} +- {e.std:.2g}, "
                                 f"z as flown {(e.value - flown[key]) / e.std:+.2f})")
                print(f"{case} seed {seed} {axis.record['heave_sensors']}: " + " | ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
