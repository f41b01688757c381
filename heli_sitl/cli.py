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
    "mavlink_bridge.cli",
    "scenarios.cli",
    "sysid.cli",
    "sysid.discrepancy_cli",
    "heli_sitl.bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="heli-sitl",
        description="MAVLink SITL vehicle of the Kim-Tilbury flybar model helicopter.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            # A package still under construction has no cli module yet.
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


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
