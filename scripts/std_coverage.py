"""Coverage of identify's reported standard deviations over seeds (issue 9, item 4).

Flies ``--seeds`` stand records of ``--duration`` s per axis with the real vehicle
(:func:`experiments.stands.fly_stand`, default parameters, the paper's tracker
noise), identifies each with ``identify`` (one session), and counts how often the
truth (the flown parameter set, :func:`sysid.physical.truth`) lies inside the
reported mean +- 1 std and +- 2 std. Calibrated: about 68 % and 95 %. Run with
both covariances (``--covariance gauss-newton`` and ``sandwich``) to compare. Heave's K1, K2 and K3K4
are linearisations about the height flown (ground effect): their truth is the linearisation averaged
over the record's true heights (:func:`heave_truth_as_flown`).

Usage::

    python scripts/std_coverage.py --seeds 10 --duration 40 --logs /tmp/coverage_logs [--covariance both]

The figures recorded in docs/identification.md ("Calibrated standard deviations")
come from this script.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

AXES = ("roll", "pitch", "yaw", "heave")
#: parameter name in the result -> key of sysid.physical.truth (or a file parameter)
PARAMS = {
    "roll": {"body.I_xx_kg_m2": "file", "roll.a_per_s": "a", "roll.K": "K"},
    "pitch": {"body.I_yy_kg_m2": "file", "pitch.a_per_s": "a", "pitch.K": "K"},
    "yaw": {"body.I_zz_kg_m2": "file", "effects.tail_gyro.K_g_Nms_per_rad": "file"},
    "heave": {"heave.K1_per_s": "K1", "heave.K2_per_s2": "K2", "heave.K3K4_m_per_s4_deg": "K",
              "effects.collective_compliance.K5_per_s": "K5", "effects.collective_compliance.K6_per_s2": "K6"},
}


def fly(logs: str, axis: str, seed: int, duration: float, params) -> str:
    from experiments.stands import fly_stand

    path = os.path.join(logs, f"{axis}_{duration:g}s_s{seed}.tlog")
    if not os.path.exists(path):
        fly_stand(path + ".tmp", params, axis, duration_s=duration, seed=seed)
        os.replace(path + ".tmp", path)
    return path


#: heave truths that are linearisations about the height flown (the ground effect, eq. 20): K1, K2, K3K4
HEIGHT_DEPENDENT = ("K1", "K2", "K")


def heave_truth_as_flown(path: str, params) -> dict:
    """K1, K2, K3K4 of the best linear approximation of the record: the model's linearisation
    (:func:`sitl.analytic.heave`) averaged over the true hub heights the record flew (SIM_STATE, from 0.5 s).

    A linear fit to a static nonlinearity driven by a Gaussian-like signal converges to the mean local slope
    (Bussgang), not to the slope at the trim height: the stand flies 5-10 mm above its trim height, where
    K2 ~ 1/h^3 is ~4 % lower. Without ground effect this equals :func:`sysid.physical.truth`.
    """
    from pymavlink import mavutil  # start-up time

    from sitl import analytic

    log = mavutil.mavlink_connection(path)
    alt = []
    while (msg := log.recv_match(type="SIM_STATE")) is not None:
        alt.append(msg.alt)
    log.close()
    h0 = params["stands.heave_hub_height_m"]
    h = h0 + np.asarray(alt[25:]) - alt[0]  # the record starts at trim; 0.5 s settle at 50 Hz
    lin = [analytic.heave(params, hub_height_m=float(x)) for x in h[::5]]
    return {"K1": np.mean([d["K1"] for d in lin]), "K2": np.mean([d["K2"] for d in lin]),
            "K": np.mean([d["K3K4"] for d in lin])}


def z_scores(path: str, axis: str, params, covariance: str) -> dict:
    from flightlog.tlog import read_tlog
    from sysid import physical, structure
    from sysid.identify import identify_log

    structure.COVARIANCE = covariance
    res = identify_log(read_tlog(path), axis=axis, params=params).axes[axis]
    tr = physical.truth(params, axis)
    if axis == "heave":
        tr = dict(tr, **heave_truth_as_flown(path, params))
    out = {}
    for name, key in PARAMS[axis].items():
        e = res.record["parameters"][name]  # the record: a withheld number is kept there (``_mean``) for coverage
        mean = e["mean"] if e["mean"] is not None else e.get("_mean")
        truth = params[name] if key == "file" else tr[key]
        out[name] = (mean - truth) / e["std"] if e["std"] and math.isfinite(e["std"]) else float("nan")
    return out


def main(argv=None) -> int:
    from sitl.params import load_params

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--logs", default="/tmp/coverage_logs")
    ap.add_argument("--axes", default=",".join(AXES))
    ap.add_argument("--covariance", default="both", choices=["both", "sandwich", "gauss-newton"])
    args = ap.parse_args(argv)
    os.makedirs(args.logs, exist_ok=True)
    params = load_params()
    modes = ("gauss-newton", "sandwich") if args.covariance == "both" else (args.covariance,)
    print("| axis | parameter | covariance | seeds | within 1 std | within 2 std | RMS z | worst z |")
    print("|---|---|---|---|---|---|---|---|")
    for axis in args.axes.split(","):
        t0 = time.time()
        paths = [fly(args.logs, axis, s, args.duration, params) for s in range(args.seeds)]
        for mode in modes:
            zs = [z_scores(p, axis, params, mode) for p in paths]
            for name in PARAMS[axis]:
                z = np.array([d[name] for d in zs], float)
                z = z[np.isfinite(z)]
                print(f"| {axis} | {name} | {mode} | {z.size} | {100 * np.mean(np.abs(z) <= 1):.0f} % | "
                      f"{100 * np.mean(np.abs(z) <= 2):.0f} % | {np.sqrt(np.mean(z**2)):.2f} | "
                      f"{z[np.argmax(np.abs(z))]:+.2f} |", flush=True)
        print(f"<!-- {axis}: {time.time() - t0:.0f} s -->", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
