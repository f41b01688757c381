"""The ``heli-sitl`` console script.

Each package contributes its subcommands through a ``register(subparsers)``
function in its ``cli`` module; the handlers are thin wrappers over library
functions that tests call directly. Errors meant for the user
(:class:`sitl.errors.HeliSitlError`) are printed as one line and exit with
status 2; set ``HELI_SITL_DEBUG=1`` to see tracebacks of unexpected errors.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from sitl.errors import HeliSitlError

#: Modules whose ``register(subparsers)`` adds subcommands, in help order.
COMMAND_MODULES = (
    "sitl.cli",
    "flightlog.cli",
    "mavlink_bridge.cli",
    "scenarios.cli",
    "sysid.cli",
    "sysid.discrepancy_cli",
    "campaign.cli",
    "heli_sitl.bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="heli-sitl",
        description="MAVLink SITL vehicle of the Kim-Tilbury flybar model helicopter.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    _extend_simulate(sub)
    return parser


def _extend_simulate(sub) -> None:
    """Give ``simulate`` (registered by the vehicle layer) the pilot and manoeuvres of
    the scenarios layer: ``--maneuver NAME[:axis]``, ``--pilot hover|none``. The vehicle
    layer cannot import the scenarios layer, so the two meet here, in layer 5."""
    parser = sub.choices.get("simulate") if hasattr(sub, "choices") else None
    if parser is None:
        return
    try:
        from scenarios.headless import add_simulate_arguments
    except ModuleNotFoundError:
        return
    for action in parser._actions:
        if action.dest == "inputs":
            action.required = False
            action.help = (action.help or "") + " (or fly --maneuver/--pilot instead)"
    add_simulate_arguments(parser)
    parser.set_defaults(func=_simulate)


def _simulate(args) -> int:
    import json

    from mavlink_bridge import cli as bridge_cli
    from mavlink_bridge.headless import simulate
    from mavlink_bridge.vehicle import DEFAULT_HOME
    from scenarios.headless import provider_from_args
    from sitl.params import load_params

    params = load_params(args.params)
    provider, default_duration = provider_from_args(args, params)
    if provider is None and not args.inputs:
        raise HeliSitlError("give --inputs FILE.csv, or --maneuver NAME[:axis] and/or --pilot hover|none")
    bridge_cli._setup_logging(True)
    duration = bridge_cli._duration(args.duration) if args.duration is not None else default_duration
    summary = simulate(params, args.inputs, tlog=args.tlog, fidelity=args.fidelity, stand=args.stand,
                       seed=args.seed, duration_s=duration,
                       home=bridge_cli._home(args.home) if args.home else DEFAULT_HOME,
                       rates_hz=bridge_cli._rates(args.rate), input_provider=provider,
                       protect=(args.params,))
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print(f"simulated {summary['sim_time_s']:.2f} s in {summary['wall_s']:.2f} s "
              f"({summary['speed_x']:.0f}x real time); tlog {args.tlog}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except HeliSitlError as exc:
        print(f"heli-sitl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"heli-sitl {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # noqa: BLE001 - last line of defence for users
        if os.environ.get("HELI_SITL_DEBUG"):
            raise
        print(
            f"heli-sitl {args.command}: internal error: {type(exc).__name__}: {exc}\n"
            "  (this is a bug; rerun with HELI_SITL_DEBUG=1 for the traceback and report it)",
            file=sys.stderr,
        )
        return 3
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
