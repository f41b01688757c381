"""``heli-sitl log info|convert``: what a log holds, and its canonical form (thin wrappers)."""

from __future__ import annotations

import json

from flightlog.channels import PRESETS
from flightlog.mavlink import INPUT_ORDER


def add_read_options(p) -> None:
    """The options every command that reads a log takes (identify, discrepancy, log)."""
    p.add_argument("--sysid", type=int, metavar="N", help="the vehicle's system id (a tlog holding several)")
    p.add_argument("--input", metavar="SOURCE",
                   help=f"input source: tlog {', '.join(INPUT_ORDER)} (sticks: that order) or DEBUG_FLOAT_ARRAY "
                        "(this vehicle's commands in use); DataFlash RCIN (sticks), RATE (a TradHeli's mixer "
                        "commands) or RCOU (its servos, demixed); ULog input_rc, manual_control_setpoint or "
                        "actuator_outputs. Default: the actuator commands where a closed loop stood between them "
                        "and the sticks (docs/logs.md, 'The input'), else the sticks")
    p.add_argument("--channels", metavar="R,P,C,Y",
                   help="log channels of roll, pitch, collective, yaw, or a preset: " + ", ".join(sorted(PRESETS))
                        + " (default: the log's own map, else the model's [sticks])")


def read_options(args) -> dict:
    return {"sysid": args.sysid, "input": args.input, "channels": args.channels}


def _info(args) -> int:
    import flightlog  # start-up time
    from flightlog.info import describe, format_info  # start-up time

    d = describe(flightlog.read_log(args.log, **read_options(args)))
    print(json.dumps(d, indent=2, default=float) if args.json else format_info(d))
    return 0


def _convert(args) -> int:
    from flightlog.convert import convert  # start-up time

    d = convert(args.log, args.to, args.out, **read_options(args))
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        n = d.get("records", d.get("rows"))
        print(f"wrote {d['output']} ({args.to}, {n} {'records' if args.to == 'tlog' else 'rows'}, "
              f"{len(d['signals'])} signals) from {d['input']} ({d['format']})")
    return 0


def register(sub) -> None:
    p = sub.add_parser("log", help="what a flight log holds (info), or its canonical tlog / CSV form (convert)")
    lsub = p.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)
    pi = lsub.add_parser("info", help="messages or topics, rates, duration, gaps, and what the analyses would take")
    pi.add_argument("log", metavar="LOG", help="tlog, DataFlash .bin/.log, ULog .ulg or CSV")
    add_read_options(pi)
    pi.add_argument("--json", action="store_true", help="print JSON")
    pi.set_defaults(func=_info)
    pc = lsub.add_parser("convert", help="write the log as a tlog or CSV of the canonical signals")
    pc.add_argument("log", metavar="LOG", help="tlog, DataFlash .bin/.log, ULog .ulg or CSV")
    pc.add_argument("--to", required=True, choices=("tlog", "csv"), help="output format")
    pc.add_argument("out", metavar="OUT", help="output file")
    add_read_options(pc)
    pc.add_argument("--json", action="store_true", help="print JSON")
    pc.set_defaults(func=_convert)
