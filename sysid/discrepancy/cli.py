"""``heli-sitl discrepancy LOG [--sysid N] [--input SRC] [--channels R,P,C,Y] [--params F] [--out DIR] [--max-effects K] [--json]``.

A thin wrapper: parse the arguments, call :func:`sysid.discrepancy.run` and
:func:`sysid.discrepancy.report.write_outputs`. Errors meant for the user are
:class:`sitl.errors.HeliSitlError` subclasses, printed by the console script as
one line (exit status 2).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main_discrepancy(log, params=None, out=None, max_effects=3, as_json=False, workers=2, stream=None,
                     read_options=None) -> dict:
    """Library entry of the command (tests call it directly); returns the outputs dict."""
    from concurrent.futures import ThreadPoolExecutor

    from sitl.params import load_params
    from sysid import discrepancy as D
    from sysid.discrepancy.data import DiscrepancyError, from_log
    from sysid.discrepancy.report import write_outputs

    stream = stream or sys.stdout
    log = Path(log)
    if not log.exists():
        raise DiscrepancyError(f"no such log file: {log}")
    if log.is_dir():
        raise DiscrepancyError(f"{log} is a directory, not a log file")
    if max_effects < 0 or max_effects > 9:
        raise DiscrepancyError("--max-effects must be between 0 and 9")
    p = load_params(params) if params else load_params()
    out_dir = Path(out) if out else Path(f"{log.stem}_discrepancy")
    from sysid.discrepancy.report import check_outputs, check_writable

    check_outputs(out_dir, inputs=(log, params))
    check_writable(out_dir)  # before the analysis, not after it
    data = from_log(log, p, **(read_options or {}))
    progress = None if as_json else (lambda s: print(s, file=sys.stderr))
    with ThreadPoolExecutor(max_workers=max(1, int(workers))) as ex:
        res = D.run(data, p, max_effects=max_effects, executor=ex, progress=progress)
    outs = write_outputs(res, out_dir, inputs=(log, params))
    if as_json:
        print(json.dumps(outs["doc"], indent=2), file=stream)
    else:
        print(outs["table_text"], file=stream)
        print(f"\nwrote {outs['params']}, {outs['json']}, {outs['html']}", file=stream)
    return outs


def _main(args) -> int:
    from flightlog.cli import read_options

    from sysid.cli import one_log

    main_discrepancy(one_log(args.log), params=args.params, out=args.out, max_effects=args.max_effects, as_json=args.json,
                     workers=args.workers, read_options=read_options(args))
    return 0


def register(sub) -> None:
    from flightlog.cli import add_read_options

    p = sub.add_parser("discrepancy", help="find, name and add the effect the model is missing (from a flight log)")
    p.add_argument("log", metavar="LOG", nargs="+",
                   help="flight log: tlog, DataFlash, ULog or CSV (attitude, position and sticks); several logs, a "
                        "directory or a glob: a batch into one table (--out DIR)")
    add_read_options(p)
    p.add_argument("--params", metavar="F", help="model parameter file (default: the shipped one); never modified")
    p.add_argument("--out", metavar="DIR", help="output directory (default: LOG_discrepancy); with several logs: "
                                                "the batch's directory (required)")
    p.add_argument("--max-effects", type=int, default=3, metavar="K", help="name at most K effects (default 3)")
    p.add_argument("--workers", type=int, default=2, help="threads for the candidate fits (default 2); with "
                                                        "several logs: worker processes of the local cluster")
    p.add_argument("--json", action="store_true", help="print the JSON result")
    p.set_defaults(func=_main)
