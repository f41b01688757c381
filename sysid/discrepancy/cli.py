"""``heli-sitl discrepancy LOG``: the discrepancy workflow on a flight log.

``heli-sitl discrepancy LOG [--sysid N] [--input SRC] [--channels R,P,C,Y] [--params F] [--out DIR]
[--max-effects K] [--json] [--propose-flight FILE]``.

A thin wrapper: parse the arguments, call :func:`sysid.discrepancy.pipeline.analyse_log` (which runs
:func:`sysid.discrepancy.run` and writes the report) and print. Errors meant for the user are
:class:`sitl.errors.HeliSitlError` subclasses, printed by the console script as
one line (exit status 2).
"""

from __future__ import annotations

import json
import sys

from flightlog.cli import add_read_options, read_options
from sysid.cli import one_log


def main_discrepancy(log, params=None, out=None, max_effects=3, as_json=False, workers=2, stream=None,
                     read_options=None, propose_flight=None) -> dict:
    """The command's body (tests call it directly): :func:`sysid.discrepancy.pipeline.analyse_log`, then the report
    or its JSON printed to ``stream``; returns the outputs dict."""
    from sysid.discrepancy.pipeline import analyse_log  # start-up time

    stream = stream or sys.stdout
    progress = None if as_json else (lambda s: print(s, file=sys.stderr))
    outs = analyse_log(log, params=params, out=out, max_effects=max_effects, workers=workers,
                       read_options=read_options, progress=progress, propose_flight=propose_flight)
    if as_json:
        print(json.dumps(outs["doc"], indent=2), file=stream)
    else:
        print(outs["table_text"], file=stream)
        print(f"\nwrote {outs['params']}, {outs['json']}, {outs['html']}", file=stream)
        files = list(dict.fromkeys(q["file"] for q in outs["doc"].get("proposals") or [] if q["file"]))
        if propose_flight is not None:
            print("proposed flights: " + (", ".join(f"{f} (and {f}.txt)" for f in files) if files else
                                          "none needed: the log shows every effect down to the target"), file=stream)
    return outs


def _main(args) -> int:
    main_discrepancy(one_log(args.log), params=args.params, out=args.out, max_effects=args.max_effects,
                     as_json=args.json, workers=args.workers, read_options=read_options(args),
                     propose_flight=args.propose_flight)
    return 0


def register(sub) -> None:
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
    p.add_argument("--propose-flight", metavar="FILE", default=None,
                   help="write designed flights for the effects this log could not show (or tell from a look-alike) "
                        "to FILE (FILE-2... for more plans), each with a summary FILE.txt; JSON key proposals")
    p.set_defaults(func=_main)
