"""``heli-sitl bench``: the project's benchmarks in one report.

Each package may provide a ``bench`` module with a ``BENCHMARKS`` dict mapping a
name to a zero-argument-compatible function ``fn(quick: bool) -> dict``. The report
is ``{name: result}``; ``--json`` prints it as JSON.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from sitl.errors import HeliSitlError

BENCH_MODULES = ("heli_sitl.bench", "sitl.bench", "mavlink_bridge.bench", "scenarios.bench",
                 "experiments.bench_identify", "experiments.bench_discrepancy", "campaign.bench",
                 "experiments.bench_logs")


def _wall_s(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, timeout=120)
    return time.perf_counter() - t0


def cli_startup(quick: bool = False) -> dict:
    """Wall time of ``heli-sitl --help`` as a subprocess (start-up: the interpreter, the imports the parser
    needs and the help text), beside the bare interpreter's ``python -c pass`` as the floor. The console
    script next to this interpreter is run when it is there, else the same call through ``python -c``."""
    script = Path(sys.executable).with_name("heli-sitl")
    if script.is_file():
        cmd, how = [str(script), "--help"], "heli-sitl --help"
    else:
        cmd = [sys.executable, "-c", "import sys; from heli_sitl.cli import main; sys.exit(main())", "--help"]
        how = "python -c 'heli_sitl.cli.main()' --help"
    runs = 3 if quick else 7
    _wall_s(cmd)  # warm the file cache and the bytecode
    help_s = sorted(_wall_s(cmd) for _ in range(runs))
    floor_s = sorted(_wall_s([sys.executable, "-c", "pass"]) for _ in range(runs))
    return {"help_wall_s_median": help_s[runs // 2], "help_wall_s_min": help_s[0],
            "python_floor_s_min": floor_s[0], "runs": runs, "command": how}


#: This module's own benchmark (the other packages' come from their ``bench`` modules).
BENCHMARKS = {"cli_startup": cli_startup}


def collect() -> dict:
    found = {}
    for name in BENCH_MODULES:
        found.update(importlib.import_module(name).BENCHMARKS)
    return found


def run(only: list[str] | None = None, quick: bool = False, progress=None) -> dict:
    benches = collect()
    unknown = sorted(set(only or ()) - set(benches))
    if unknown:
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
