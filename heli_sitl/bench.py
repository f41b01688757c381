"""``heli-sitl bench``: the project's benchmarks in one report.

Each package may provide a ``bench`` module with a ``BENCHMARKS`` dict mapping a
name to a zero-argument-compatible function ``fn(quick: bool) -> dict``. The report
is ``{name: result}``; ``--json`` prints it as JSON.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

BENCH_MODULES = ("sitl.bench", "mavlink_bridge.bench", "scenarios.bench", "experiments.bench_identify", "experiments.bench_discrepancy",
                 "campaign.bench", "experiments.bench_logs")


def collect() -> dict:
    found = {}
    for name in BENCH_MODULES:
        found.update(importlib.import_module(name).BENCHMARKS)
    return found


def run(only: list[str] | None = None, quick: bool = False, progress=None) -> dict:
    benches = collect()
    unknown = sorted(set(only or ()) - set(benches))
    if unknown:
        from sitl.errors import HeliSitlError

        raise HeliSitlError(f"unknown benchmark(s) {unknown}; available: {sorted(benches)}")
    report = {}
    for name, fn in benches.items():
        if only and name not in only:
            continue
        if progress:
            progress(name)
        report[name] = fn(quick=quick)
    return report


def _format(report: dict) -> str:
    lines = []
    for name, result in report.items():
        parts = ", ".join(f"{k}={_fmt(v)}" for k, v in result.items() if not isinstance(v, (dict, list)))
        lines.append(f"{name:28s} {parts}")
    return "\n".join(lines)


def _fmt(v):
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _main(args: argparse.Namespace) -> int:
    if args.ardupilot_binary:                # the benchmarks that fly a real ArduPilot read it from here
        import os

        os.environ["HELI_SITL_ARDUPILOT"] = args.ardupilot_binary
    progress = None if args.json else (lambda n: print(f"running {n} ...", file=sys.stderr))
    report = run(args.only, quick=args.quick, progress=progress)
    print(json.dumps(report, indent=2) if args.json else _format(report))
    return 0


def register(sub) -> None:
    p = sub.add_parser("bench", help="run the benchmarks (speed figures)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks")
    p.add_argument("--quick", action="store_true", help="shorter runs (for smoke tests)")
    p.add_argument("--ardupilot-binary", metavar="PATH",
                   help="arducopter-heli for the benchmarks that fly real ArduPilot (default: $HELI_SITL_ARDUPILOT; "
                        "without one they are skipped)")
    p.set_defaults(func=_main)
