"""``heli-sitl scenario``: fly a scenario against the vehicle through MAVSDK and judge it."""

from __future__ import annotations

import json
import logging
import math
import sys

from sitl.errors import HeliSitlError


def _speedup(text: str) -> float | None:
    if text.lower() in ("max", "inf", "0"):
        return None
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise HeliSitlError(f"--speedup wants a positive number or 'max', got {text!r}")
    return v


def format_result(res: dict) -> str:
    """One verdict line, then the metrics and reasons, indented."""
    verdict = "PASS" if res.get("passed") else "FAIL"
    head = f"{verdict} {res.get('scenario')} (seed {res.get('seed')})"
    sim, wall = res.get("sim_elapsed_s", res.get("sim_time_s")), res.get("wall_s")
    if sim and wall:
        head += f": {sim:.2f} s simulated in {wall:.2f} s ({sim / wall:.1f}x)"
    lines = [head]

    def emit(d, indent):
        for k, v in d.items():
            if isinstance(v, dict):
                lines.append(f"{indent}{k}:")
                emit(v, indent + "  ")
            elif isinstance(v, float):
                lines.append(f"{indent}{k} = {v:.4g}")
            else:
                lines.append(f"{indent}{k} = {v}")

    emit(res.get("metrics", {}), "  ")
    for r in res.get("reasons", []):
        lines.append(f"  reason: {r}")
    if res.get("tlog"):
        lines.append(f"  tlog: {res['tlog']}")
    return "\n".join(lines)


def _main(args) -> int:
    from scenarios.library import SCENARIOS  # start-up time

    logging.basicConfig(level=logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.name == "list":
        if args.json:
            print(json.dumps({n: s.description for n, s in SCENARIOS.items()}, indent=2))
        else:
            for n, s in SCENARIOS.items():
                print(f"{n:13s} {s.description}")
        return 0
    if args.name not in SCENARIOS:
        raise HeliSitlError(f"unknown scenario {args.name!r}; 'heli-sitl scenario list' shows them")
    extra = {}
    if args.plan:
        if args.name != "flight-plan":
            raise HeliSitlError("--plan FILE is for the flight-plan scenario only")
        extra["plan_path"] = args.plan
    res = SCENARIOS[args.name].run(seed=args.seed, speedup=_speedup(args.speedup), tlog=args.tlog,
                                   connect=args.connect, params_path=args.params,
                                   connect_timeout_s=args.connect_timeout, input_kind=args.input, **extra)
    print(json.dumps(res, indent=2, default=_jsonable) if args.json else format_result(res))
    return 0 if res.get("passed") else 1


def _jsonable(v):
    try:
        import numpy as np  # start-up time

        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, np.ndarray):
            return v.tolist()
    except ImportError:  # pragma: no cover
        pass
    return str(v)


def register(sub) -> None:
    p = sub.add_parser("scenario", help="fly a MAVSDK scenario against the vehicle and judge it",
                       description="Start the vehicle (lockstep, loopback) or connect to one, fly the scenario "
                                   "through MAVSDK with the virtual pilot, print the verdict and metrics. "
                                   "Exit status 0 only on pass.")
    p.add_argument("name", metavar="NAME|list", help="scenario to fly, or 'list' to describe them")
    p.add_argument("--speedup", default="1", metavar="X",
                   help="pace the flight at X times real time by the vehicle's clock; 'max' as fast as possible "
                        "(default 1)")
    p.add_argument("--tlog", metavar="OUT", help="tlog the started vehicle writes (gust: OUT-flybar / OUT-noflybar)")
    p.add_argument("--connect", metavar="URL",
                   help="MAVSDK URL of a running vehicle, e.g. udpin://0.0.0.0:14540 (default: start one)")
    p.add_argument("--seed", type=int, default=0, help="seed of the vehicle's sensor noise and the manoeuvres")
    p.add_argument("--params", metavar="F", help="model parameter file for the started vehicle and the pilot design")
    p.add_argument("--connect-timeout", type=float, default=20.0, metavar="S",
                   help="wait this long (wall clock) for the vehicle's heartbeat (default 20)")
    p.add_argument("--input", choices=("rc", "manual"), default="rc",
                   help="sticks as RC_CHANNELS_OVERRIDE (MavlinkDirect, default) or MANUAL_CONTROL (ManualControl)")
    p.add_argument("--plan", metavar="FILE",
                   help="the designed flight (JSON) the flight-plan scenario flies (heli-sitl discrepancy "
                        "--propose-flight writes one)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_main)
