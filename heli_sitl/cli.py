"""The ``heli-sitl`` console script.

Each package contributes its subcommands through a ``register(subparsers)``
function in its ``cli`` module; the handlers are thin wrappers over library
functions that tests call directly. Errors meant for the user
(:class:`sitl.errors.HeliSitlError`) are printed as one line and exit with
status 2; set ``HELI_SITL_DEBUG=1`` to see tracebacks of unexpected errors.
"""

from __future__ import annotations

import argparse
import ast
import functools
import importlib
import os
import sys
from pathlib import Path

from sitl.errors import HeliSitlError

#: Modules whose ``register(subparsers)`` adds subcommands, in help order.
COMMAND_MODULES = (
    "sitl.cli",
    "flightlog.cli",
    "mavlink_bridge.cli",
    "scenarios.cli",
    "scenarios.ardupilot_cli",
    "sysid.cli",
    "sysid.discrepancy.cli",
    "campaign.cli",
    "experiments.figures",
    "heli_sitl.bench",
)


def declared_commands() -> dict | None:
    """``{command: (module, help)}`` of the top-level commands, in help order, read from the source of
    :data:`COMMAND_MODULES` (their ``register(sub)``'s ``sub.add_parser(NAME, help=TEXT)`` calls) without
    importing them: importing them all costs numpy, pymavlink and the rest before a word of help (0.47 s
    against 0.06 s for the bare interpreter). None when a module is not beside this one or a call is not of
    that literal form; the parser is then built from every module."""
    root = Path(__file__).resolve().parents[1]
    out = {}
    for mod in COMMAND_MODULES:
        try:
            tree = ast.parse((root / (mod.replace(".", "/") + ".py")).read_text())
        except (OSError, SyntaxError):
            return None
        reg = next((f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name == "register"), None)
        if reg is None or not reg.args.args:
            return None
        sub = reg.args.args[0].arg
        for node in ast.walk(reg):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_parser"
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == sub):
                text = next((k.value for k in node.keywords if k.arg == "help"), None)
                if not (node.args and isinstance(node.args[0], ast.Constant) and isinstance(text, ast.Constant)):
                    return None
                out[node.args[0].value] = (mod, text.value)
    return out


def _command_of(argv) -> str | None:
    """The command word of a command line (the first argument that is no option), or None."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(command: str | None = None, full: bool = True) -> argparse.ArgumentParser:
    """The ``heli-sitl`` parser. ``full`` (default): every package's commands with all their options. Otherwise
    only ``command``'s module registers its options; the other commands are named with their one-line help
    (:func:`declared_commands`), so ``heli-sitl --help`` and ``heli-sitl CMD ...`` import only what they use."""
    parser = argparse.ArgumentParser(
        prog="heli-sitl",
        description="MAVLink SITL vehicle of the Kim-Tilbury flybar model helicopter.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    declared = None if full else declared_commands()
    if declared is None:
        for name in COMMAND_MODULES:
            importlib.import_module(name).register(sub)
    else:
        wanted = declared.get(command, (None,))[0]
        for name, (mod, text) in declared.items():  # (a module's commands are adjacent: the help order holds)
            if mod != wanted:
                sub.add_parser(name, help=text)
            elif name not in sub.choices:  # the first of its commands: the module registers them all
                importlib.import_module(mod).register(sub)
    if declared is None or command == "simulate":
        _extend_simulate(sub)
    if declared is None or command in _BATCH_OPTIONS:
        _extend_batch_analysis(sub)
    return parser


#: identify's options that shape one log's output (files, plots, other modes): not for a batch.
_SINGLE_LOG_ONLY = {"identify": ("graybox", "apply", "plot", "order", "window", "filter_input", "filter_output"),
                    "discrepancy": ("propose_flight",)}
#: options passed to each log's analysis in a batch, besides the read options.
_BATCH_OPTIONS = {"identify": ("axis", "sessions", "prefilter_mode", "heave_sensors", "delay"),
                  "discrepancy": ("max_effects",)}


def _extend_batch_analysis(sub) -> None:
    """Let ``identify`` and ``discrepancy`` (registered by sysid, layer 4) take several logs: a
    directory, a glob or a list run as a batch on the campaign engine (Dask) into one table
    (:func:`campaign.cli.main_batch`). sysid cannot import the campaign layer, so the two meet
    here, in layer 5. One plain file still goes to the command's own handler."""
    choices = sub.choices if hasattr(sub, "choices") else {}
    try:
        import campaign.cli  # noqa: F401 - optional: the campaign layer (Dask) may be absent
    except ModuleNotFoundError:
        return
    for kind in ("identify", "discrepancy"):
        parser = choices.get(kind)
        if parser is None:
            continue
        # the commands take LOG... themselves; --out and --workers are added where the command has none
        for flags, kw in (("--out", dict(metavar="DIR", help="with several logs: the batch's directory (required; "
                                                              "results.parquet, one row per log)")),
                          ("--workers", dict(type=int, metavar="N", help="with several logs: worker processes of "
                                                                         "the local cluster (default: one per core)"))):
            try:
                parser.add_argument(flags, **kw)
            except argparse.ArgumentError:
                pass  # the command's own option, whose help says what it means for a batch
        parser.add_argument("--scheduler", metavar="ADDRESS",
                            help="with several logs: Dask scheduler, e.g. tcp://HOST:8786 (default: a local cluster)")
        parser.add_argument("--resume", action="store_true",
                            help="with several logs: skip the logs the --out DIR table already holds")
        parser.set_defaults(func=functools.partial(_batch_or_single, kind, parser.get_default("func")))


def _is_batch(logs: list) -> bool:
    if len(logs) != 1:
        return True
    one = logs[0]
    return os.path.isdir(one) or (not os.path.exists(one) and any(c in one for c in "*?["))


def _batch_or_single(kind, single, args) -> int:
    """One plain file: the command's own handler; several logs, a directory or a glob: a batch."""
    if not _is_batch(args.log):
        args.log = args.log[0]
        return single(args)
    from campaign.cli import main_batch  # start-up time
    from flightlog.cli import read_options  # start-up time: numpy

    if not args.out:
        raise HeliSitlError(f"several logs ({' '.join(args.log)}) are a batch with one table of results: "
                            "give its directory with --out DIR")
    given = [f"--{d.replace('_', '-')}" for d in _SINGLE_LOG_ONLY.get(kind, ()) if getattr(args, d, None)]
    if given:
        raise HeliSitlError(f"{', '.join(given)}: for one log only, not a batch of several")
    options = dict(read_options(args), **{k: getattr(args, k) for k in _BATCH_OPTIONS[kind]})
    main_batch(kind, args.log, out=args.out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
               as_json=args.json, params=args.params, **options)
    return 0


def _extend_simulate(sub) -> None:
    """Give ``simulate`` (registered by the vehicle layer) the pilot and manoeuvres of
    the scenarios layer: ``--maneuver NAME[:axis]``, ``--pilot hover|none``. The vehicle
    layer cannot import the scenarios layer, so the two meet here, in layer 5, through the
    handler's extension defaults (:data:`mavlink_bridge.cli.SIMULATE_EXTENSION_DEFAULTS`):
    the vehicle layer's own handler runs."""
    parser = sub.choices.get("simulate") if hasattr(sub, "choices") else None
    if parser is None:
        return
    try:
        from scenarios.headless import add_simulate_arguments, provider_from_args  # optional layer; start-up time
    except ModuleNotFoundError:
        return
    add_simulate_arguments(parser)
    parser.set_defaults(input_source=provider_from_args,
                        input_hint="--maneuver NAME[:axis] and/or --pilot hover|none, or --flight-plan FILE")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(argv), full=False)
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
