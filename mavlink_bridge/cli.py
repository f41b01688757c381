"""``heli-sitl run`` and ``heli-sitl simulate``: thin wrappers over the library."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys

from mavlink_bridge.endpoints import EndpointError, parse_address
from sitl.errors import HeliSitlError

_FIDELITIES = ("averaged", "blade")
_STANDS = ("free", "roll", "pitch", "yaw", "heave")


def parse_home(text: str):
    try:
        parts = [float(x) for x in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) != 3 or not all(map(math.isfinite, parts)):
        raise HeliSitlError(f"--home wants LAT,LON,ALT (deg, deg, m AMSL), got {text!r}")
    return tuple(parts)


def _seed(text: str) -> int:
    """argparse type of ``--seed``: a non-negative integer (numpy's generators want one)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"wants a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"wants a non-negative integer, got {text!r}")
    return value


def parse_duration(value, what: str = "--duration"):
    """None or a finite duration in (0, 24 h] of simulation time."""
    from mavlink_bridge.headless import MAX_DURATION_S  # start-up time

    if value is None:
        return None
    if not (math.isfinite(value) and value > 0):
        raise HeliSitlError(f"{what} must be a positive number of seconds, got {value:g}")
    if value > MAX_DURATION_S:
        raise HeliSitlError(f"{what} {value:g} s is more than the {MAX_DURATION_S:g} s (24 h) of simulation "
                            "time one run may cover")
    return value


def parse_rates(items) -> dict:
    out = {}
    for item in items or ():
        name, sep, hz = item.partition("=")
        try:
            value = float(hz)
        except ValueError:
            value = math.nan
        if not sep or not math.isfinite(value) or value < 0:
            raise HeliSitlError(f"--rate wants MESSAGE=HZ (e.g. ATTITUDE=100, SIM_STATE=0), got {item!r}")
        out[name.strip().upper()] = value
    return out


def _key(args):
    if getattr(args, "signing_key", None) is None:
        return None
    from mavlink_bridge.vehicle import signing_key_from_passphrase  # start-up time

    text = args.signing_key
    if text.lower().startswith("hex:"):
        try:
            key = bytes.fromhex(text[4:])
        except ValueError:
            key = b""
        if len(key) != 32:
            raise HeliSitlError("--signing-key hex:... must be 64 hex digits (32 bytes)")
        return key
    if not text:
        raise HeliSitlError("--signing-key must not be empty")
    return signing_key_from_passphrase(text)


def setup_logging(quiet: bool) -> None:
    logging.basicConfig(level=logging.WARNING if quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _run(args) -> int:
    from mavlink_bridge.runner import run  # start-up time

    setup_logging(args.quiet)
    if args.ardupilot_json is not None:
        return _run_ardupilot_json(args)
    if not (math.isfinite(args.speedup) and args.speedup > 0):
        raise HeliSitlError(f"--speedup must be positive, got {args.speedup:g}")
    duration = parse_duration(args.duration)
    outs = None
    if args.out:
        outs = []
        for text in args.out:
            scheme, host, port = parse_address(text)
            if scheme != "udp":
                raise EndpointError(f"--out {text!r}: only udp destinations (use --tcp for a TCP server)")
            if port == 0:
                raise EndpointError(f"--out {text!r}: port 0 is no destination (give the port the peer listens on)")
            outs.append((host, port))
    listens = []
    for text in args.listen or ():
        scheme, host, port = parse_address(text)
        if scheme != "udp":
            raise EndpointError(f"--listen {text!r}: only udp")
        listens.append((host, port))
    tcp = None
    if args.tcp is None:      # as ArduPilot's SITL instances: 5760, 5770, ... by system id
        tcp = ("127.0.0.1", 5760 + 10 * (args.sysid - 1))
    elif args.tcp.lower() != "none":
        _, host, port = parse_address(args.tcp, default_scheme="tcp")
        tcp = (host, port)
    if not 1 <= args.sysid <= 255:
        raise HeliSitlError(f"--sysid must be 1..255, got {args.sysid}")
    summary = run(params=args.params, fidelity=args.fidelity, stand=args.stand, outs=outs, listens=listens, tcp=tcp,
                  speedup=args.speedup, lockstep=args.lockstep, tlog=args.tlog, seed=args.seed, sysid=args.sysid,
                  duration_s=duration, home=parse_home(args.home) if args.home else None, signing_key=_key(args),
                  gcs_sysid=args.gcs_sysid, override_timeout_s=args.override_timeout, rates_hz=parse_rates(args.rate),
                  status=None if not args.no_status else False, ready_file=args.ready_file)
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0


def _run_ardupilot_json(args) -> int:
    """``run --ardupilot-json``: the physics of ArduPilot's SITL (no MAVLink here; ArduPilot paces the run)."""
    from mavlink_bridge.ardupilot_json import serve  # start-up time

    mavlink_only = {"--out": args.out, "--listen": args.listen, "--tcp": args.tcp, "--lockstep": args.lockstep,
                    "--tlog": args.tlog, "--signing-key": args.signing_key, "--rate": args.rate, "--home": args.home,
                    "--speedup": args.speedup != 1.0}
    given = [k for k, v in mavlink_only.items() if v]
    if given:
        raise HeliSitlError(f"--ardupilot-json makes this the physics of ArduPilot's SITL: {', '.join(given)} "
                            "belong to the MAVLink vehicle (connect ground stations to ArduPilot, tcp:5760; "
                            "pace with ArduPilot's --speedup; set home with its --home)")
    text = args.ardupilot_json
    _, host, port = parse_address(text if ":" in text else f"127.0.0.1:{text}")
    summary = serve(params=args.params, fidelity=args.fidelity, stand=args.stand, seed=args.seed, host=host,
                    port=port, duration_s=parse_duration(args.duration), ready_file=args.ready_file)
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0


#: How an upper layer plugs pilot inputs into ``simulate`` without replacing its handler: it adds its own
#: arguments to the parser and sets the defaults ``input_source`` (a callable ``(args, params) ->
#: (input_provider or None, default duration s or None)``, see :func:`mavlink_bridge.headless.simulate`) and
#: ``input_hint`` (its options, named in the error when neither they nor ``--inputs`` are given).
SIMULATE_EXTENSION_DEFAULTS = ("input_source", "input_hint")


def _simulate(args) -> int:
    from mavlink_bridge.headless import simulate  # start-up time
    from mavlink_bridge.vehicle import DEFAULT_HOME  # start-up time

    source = getattr(args, "input_source", None)
    params, provider, default_duration, protect = args.params, None, None, ()
    if source is not None:
        from sitl.params import load_params  # deferred: start-up time of heli-sitl --help

        params, protect = load_params(args.params), (args.params,)
        provider, default_duration = source(args, params)
    if provider is None and not args.inputs:
        hint = getattr(args, "input_hint", None)
        raise HeliSitlError(f"give --inputs FILE.csv, or {hint}" if source is not None and hint else
                            "give --inputs FILE.csv (time_s and RC PWM per channel)")
    setup_logging(True)
    duration = parse_duration(args.duration) if args.duration is not None else default_duration
    summary = simulate(params, args.inputs, tlog=args.tlog, fidelity=args.fidelity, stand=args.stand,
                       seed=args.seed, duration_s=duration, home=parse_home(args.home) if args.home else DEFAULT_HOME,
                       rates_hz=parse_rates(args.rate), input_provider=provider, protect=protect)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print(f"simulated {summary['sim_time_s']:.2f} s in {summary['wall_s']:.2f} s "
              f"({summary['speed_x']:.0f}x real time); tlog {args.tlog}")
    return 0


def _common(p) -> None:
    p.add_argument("--params", metavar="F", help="model parameter file (TOML; default: the shipped one)")
    p.add_argument("--fidelity", choices=_FIDELITIES, default="averaged", help="rotor model (default averaged)")
    p.add_argument("--stand", choices=_STANDS, default="free", help="test stand (default free flight)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument("--home", metavar="LAT,LON,ALT", help="geodetic origin (default Ann Arbor, 42.2936,-83.7166,256)")
    p.add_argument("--rate", action="append", metavar="MSG=HZ",
                   help="stream rate of a message (repeatable), e.g. ATTITUDE=100 or DEBUG_FLOAT_ARRAY=0")
    p.add_argument("--json", action="store_true", help="print a JSON summary at the end")


def register(sub) -> None:
    p = sub.add_parser("run", help="run the MAVLink vehicle (UDP/TCP)",
                       description="Run the simulated helicopter as a MAVLink 2 vehicle. By default it streams to "
                                   "127.0.0.1:14550 (ground stations) and 127.0.0.1:14540 (MAVSDK), answers whoever "
                                   "writes to it, and serves TCP on 127.0.0.1:5760 (5770 for --sysid 2, ...).")
    _common(p)
    p.add_argument("--out", action="append", metavar="udp:HOST:PORT",
                   help="UDP destination (repeatable; replaces the defaults)")
    p.add_argument("--listen", action="append", metavar="udp:HOST:PORT", help="UDP port to listen on (repeatable)")
    p.add_argument("--tcp", default=None, metavar="HOST:PORT",
                   help="TCP server address (default 127.0.0.1:5760 + 10 (sysid - 1); 'none' for no TCP server)")
    p.add_argument("--speedup", type=float, default=1.0, metavar="X", help="run X times faster than real time")
    p.add_argument("--lockstep", action="store_true",
                   help="advance only as far as a client grants (SYSTEM_TIME with time_unix_usec=0)")
    p.add_argument("--tlog", metavar="PATH", help="write every message sent and received to this tlog")
    p.add_argument("--sysid", type=int, default=1, help="our MAVLink system id (default 1)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of simulation time")
    p.add_argument("--signing-key", metavar="PASSPHRASE|hex:KEY",
                   help="MAVLink 2 signing: key = SHA-256 of the passphrase (as MAVProxy), or 32 bytes in hex")
    p.add_argument("--gcs-sysid", type=int, default=0, metavar="N",
                   help="accept RC overrides / MANUAL_CONTROL only from system N (default 0: any)")
    p.add_argument("--override-timeout", type=float, default=3.0, metavar="S",
                   help="RC override timeout in s of simulation time (default 3; -1 never)")
    p.add_argument("--ardupilot-json", nargs="?", const="127.0.0.1:9002", default=None, metavar="HOST:PORT",
                   help="be the physics of ArduPilot's SITL (arducopter-heli --model JSON:HOST) on UDP HOST:PORT "
                        "(default 127.0.0.1:9002) instead of a MAVLink vehicle; docs/ardupilot.md")
    p.add_argument("--no-status", action="store_true", help="no live status line even on a terminal")
    p.add_argument("--quiet", action="store_true", help="log warnings only")
    p.add_argument("--ready-file", metavar="PATH", help=argparse_suppress())
    p.set_defaults(func=_run)

    q = sub.add_parser("simulate", help="fly the vehicle headless from an inputs CSV and write its tlog",
                       description="Fly the same vehicle without sockets, as fast as possible, from a CSV of "
                                   "time_s and RC PWM per channel (ch1..ch18), and write the tlog a live run "
                                   "would write.")
    _common(q)
    q.add_argument("--inputs", metavar="FILE.csv",
                   help="time_s,ch1,ch2,... in us (required unless the pilot flies: "
                        "heli-sitl simulate --maneuver/--pilot)")
    q.add_argument("--tlog", required=True, metavar="OUT", help="tlog to write")
    q.add_argument("--duration", type=float, metavar="S", help="simulated time (default: to the last input)")
    q.set_defaults(func=_simulate)


def argparse_suppress():
    return argparse.SUPPRESS
