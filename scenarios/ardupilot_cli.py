"""``heli-sitl ardupilot``: real ArduPilot (``arducopter-heli``) and this helicopter.

A command group; each member is a sub-subcommand added in :func:`register`:

- ``params``: the TradHeli parameter file derived from the model's parameter TOML and the
  JSON backend's linkage (:mod:`mavlink_bridge.ardupilot_params`);
- ``fly``: the whole flight sequence over the physics, pass/fail per phase
  (:func:`scenarios.ardupilot.fly`);
- ``sysid``: ArduPilot's SYSTEMID mode on one axis, the log kept
  (:func:`scenarios.ardupilot_sysid.sysid_flight`).

The handlers are thin wrappers over library functions; errors meant for the user are
:class:`sitl.errors.HeliSitlError` (one line, exit 2).
"""

from __future__ import annotations

import sys

from scenarios.ardupilot import add_flight_commands
from sitl.errors import HeliSitlError


def _main_params(args) -> int:
    from mavlink_bridge.ardupilot_params import parameter_file  # start-up time

    text = parameter_file(args.params)
    if args.out in (None, "-"):
        sys.stdout.write(text)
        return 0
    try:
        with open(args.out, "w") as f:
            f.write(text)
    except OSError as e:
        raise HeliSitlError(f"--out {args.out}: cannot write ({e.strerror or e})") from None
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _main_group(args) -> int:
    raise HeliSitlError("heli-sitl ardupilot wants a subcommand (heli-sitl ardupilot --help lists them)")


def register(sub) -> None:
    p = sub.add_parser("ardupilot", help="real ArduPilot (arducopter-heli) flying the helicopter: parameters, "
                                         "flight, SYSID",
                       description="ArduPilot's TradHeli firmware with this helicopter as its physics "
                                   "(docs/ardupilot.md).")
    p.set_defaults(func=_main_group)
    group = p.add_subparsers(dest="ardupilot_command", metavar="SUBCOMMAND")

    q = group.add_parser("params", help="write the TradHeli parameter file derived from the model",
                         description="Write an ArduPilot TradHeli parameter file derived from the model's parameter "
                                     "TOML (hover trim, rate response) and the JSON backend's linkage (swashplate, "
                                     "collective and tail throw), to load after copter-heli.parm with --defaults.")
    q.add_argument("--params", metavar="TOML", help="model parameter file (default: the shipped Ikarus ECO)")
    q.add_argument("--out", metavar="FILE", help="write the file here (default: standard output)")
    q.set_defaults(func=_main_params)

    add_flight_commands(group)  # fly and sysid
