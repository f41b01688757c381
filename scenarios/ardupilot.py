"""Real ArduPilot (``arducopter-heli``) flying the helicopter: the ``fly`` sequence and its command line.

:func:`fly` is the sequence of ``heli-sitl ardupilot fly``: pre-arm, arm in STABILIZE with the
motor interlock low, rotor run-up, GUIDED takeoff, LOITER hold, 27 s of STABILIZE with centred
sticks (a collective pilot holds the height), an AUTO mission of four waypoints, RTL, LAND and
disarm (the phases: scenarios/ardupilot_phases.py, with the ArduCopter facts they rely on).
:func:`format_flight` prints its result, :func:`add_flight_commands` adds ``fly`` and ``sysid`` to
the ``heli-sitl ardupilot`` group, and :func:`flight_figures` plots a kept DataFlash log.

The pieces live by job and are re-exported here: ArduPilot's facts and :class:`ArduPilotError`
(scenarios/ardupilot_facts.py), the checks and the :class:`Harness` that starts and stops the
physics and ArduPilot (scenarios/ardupilot_harness.py), the MAVLink :class:`Link` and the
:class:`CollectivePilot` (scenarios/ardupilot_link.py), the phases and :class:`FlightPlan`
(scenarios/ardupilot_phases.py).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

from .ardupilot_facts import (
    CENTRE_US,
    HELI_MARKERS,
    IGNORE,
    INTERLOCK_OFF_US,
    INTERLOCK_ON_US,
    LATLON_TO_M,
    LOW_US,
    MODE_NAMES,
    MODES,
    PREARM_BIT,
    RUN_SETTINGS,
    STOCK_PARM,
    ArduPilotError,
)
from .ardupilot_harness import (
    Harness,
    check_binary,
    check_ports,
    format_parm,
    free_instance,
    generated_parameter_file,
    ports,
    stock_parameter_file,
    tail,
)
from .ardupilot_link import CollectivePilot, Link, Sample
from .ardupilot_phases import (
    FlightPlan,
    Phase,
    arm_and_runup,
    attitude_rms_deg,
    auto_mission,
    fresh_position,
    land,
    loiter_hold,
    ne_to_latlon,
    prearm,
    rtl,
    samples,
    stabilize_drift,
    takeoff,
)

__all__ = [
    "CENTRE_US", "HELI_MARKERS", "IGNORE", "INTERLOCK_OFF_US", "INTERLOCK_ON_US", "LATLON_TO_M", "LOW_US",
    "MODE_NAMES", "MODES", "PREARM_BIT", "RUN_SETTINGS", "STOCK_PARM", "ArduPilotError",
    "Harness", "check_binary", "check_ports", "format_parm", "free_instance", "generated_parameter_file", "ports",
    "stock_parameter_file", "tail",
    "CollectivePilot", "Link", "Sample",
    "FlightPlan", "Phase", "arm_and_runup", "attitude_rms_deg", "auto_mission", "fresh_position", "land",
    "loiter_hold", "ne_to_latlon", "prearm", "rtl", "samples", "stabilize_drift", "takeoff",
    "PHASES", "fly", "format_flight", "fmt_value", "phase_lines", "main_fly", "main_sysid", "add_flight_commands",
    "flight_figures",
]


# ----------------------------------------------------------------------------------------------- the sequence
def fly(binary, *, speedup: float = 1.0, model_params=None, out=None, instance: int = 0,
        plan: FlightPlan | None = None, echo=None, settings: dict | None = None) -> dict:
    """``heli-sitl ardupilot fly``: the whole sequence; a dict with ``passed``, ``phases`` and ``physics``.

    A phase that raises (ArduPilot refuses, times out) ends the flight as failed with its reason;
    bad input and ArduPilot exiting early raise :class:`ArduPilotError`.
    """
    plan = plan or FlightPlan()
    phases: list[Phase] = []
    result = {"speedup": speedup, "binary": str(binary), "phases": phases}
    wall0 = time.monotonic()
    from .ardupilot_sysid import LOG_SETTINGS

    with Harness(binary, speedup=speedup, model_params=model_params, out=out, instance=instance, echo=echo,
                 settings=dict(LOG_SETTINGS, **(settings or {}))) as h:
        link = h.link
        try:
            phases.append(prearm(link, plan.prearm_timeout_s))
            home = fresh_position(link)
            phases.append(arm_and_runup(link, plan))
            phases.append(takeoff(link, plan))
            phases.append(loiter_hold(link, plan))
            hover = link.param("H_COL_HOVER")
            phases.append(stabilize_drift(link, plan, hover))
            # back to LOITER (and its height) before the mission
            link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=CENTRE_US, ch4=CENTRE_US)
            if not link.set_mode("LOITER"):
                raise ArduPilotError("LOITER refused after STABILIZE")
            link.hold(plan.settle_s)
            phases.append(auto_mission(link, plan))
            phases.append(rtl(link, plan, home))
            phases.append(land(link, plan, home))
        except ArduPilotError as e:
            if not h.ardupilot or h.ardupilot.poll() is not None or not phases:
                raise
            failed = Phase(_next_phase(phases), passed=False, reasons=[str(e)])
            phases.append(failed)
        result["sim_s"] = round(link.t_s, 2)
    result["wall_s"] = round(time.monotonic() - wall0, 2)
    result["physics"] = h.physics_summary
    result["kept"] = h.kept
    result["passed"] = bool(phases) and all(p.passed for p in phases) and len(phases) == len(PHASES)
    result["phases"] = [p.to_dict() for p in phases]
    return result


#: the phases of :func:`fly`, in order
PHASES = ("prearm", "arm_runup", "guided_takeoff", "loiter_hold", "stabilize_drift", "auto_mission", "rtl", "land")


def _next_phase(done: list[Phase]) -> str:
    return PHASES[len(done)] if len(done) < len(PHASES) else "after_" + done[-1].name


def phase_lines(phases: list) -> list[str]:
    """One line per phase (``Phase.to_dict``): pass/fail, name, metrics; its reasons indented below."""
    lines = []
    for p in phases:
        m = ", ".join(f"{k} {fmt_value(v)}" for k, v in p["metrics"].items())
        lines.append(f"  {'pass' if p['passed'] else 'FAIL'} {p['name']:16s} {m}")
        lines.extend(f"       {r}" for r in p["reasons"])
    return lines


def format_flight(res: dict) -> str:
    """Pass/fail per phase with its metrics, one line each."""
    lines = [f"{'PASS' if res.get('passed') else 'FAIL'} ardupilot fly at speedup {res.get('speedup'):g}: "
             f"{res.get('sim_s', 0):.1f} s simulated in {res.get('wall_s', 0):.1f} s"]
    lines.extend(phase_lines(res["phases"]))
    ph = res.get("physics") or {}
    if ph:
        lines.append(f"  physics: {ph.get('frames')} frames, {ph.get('repeats')} repeated, "
                     f"{ph.get('blowups', 0)} blow-ups, {ph.get('cpu_s', 0):.1f} s CPU in {ph.get('wall_s', 0):.1f} s")
    if res.get("kept"):
        lines.append(f"  kept in {res['kept']['dir']}: {', '.join(Path(x).name for x in res['kept']['logs'])}")
    return "\n".join(lines)


def fmt_value(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    return str(v)


# ----------------------------------------------------------------------------------------------- command line
def _binary_arg(args):
    return args.binary or os.environ.get("HELI_SITL_ARDUPILOT")


def _speedup_arg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ArduPilotError(f"--speedup wants a positive number, got {text!r}")
    return v


def _echo(args):
    return None if args.json or args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))


def main_fly(args) -> int:
    """``heli-sitl ardupilot fly``: exit 0 when every phase passes, 1 otherwise, 2 on bad input."""
    res = fly(_binary_arg(args), speedup=_speedup_arg(args.speedup), model_params=args.params, out=args.out,
              instance=args.instance, echo=_echo(args))
    if args.figures and res.get("kept", {}).get("logs"):
        res["figures"] = flight_figures(res["kept"]["logs"][-1], args.figures)
    print(json.dumps(res, indent=2) if args.json else format_flight(res))
    return 0 if res["passed"] else 1


def main_sysid(args) -> int:
    """``heli-sitl ardupilot sysid``: exit 0 when the mode ran to its end and the helicopter landed."""
    from .ardupilot_sysid import format_sysid, log_rates, sysid_flight

    res = sysid_flight(_binary_arg(args), args.axis, args.out, speedup=_speedup_arg(args.speedup),
                       model_params=args.params, instance=args.instance, echo=_echo(args),
                       magnitude=args.magnitude, hold_position=not args.no_hold)
    if res.get("kept", {}).get("logs"):
        res["log_rates_hz"] = log_rates(res["kept"]["logs"][-1])
    print(json.dumps(res, indent=2) if args.json else format_sysid(res)
          + ("\n  log rates (Hz, over SIDD): " + ", ".join(f"{k} {v:g}" for k, v in res.get("log_rates_hz", {}).items())
             if res.get("log_rates_hz") else ""))
    return 0 if res["passed"] else 1


def add_flight_commands(group) -> None:
    """Add ``fly`` and ``sysid`` to the ``heli-sitl ardupilot`` group (scenarios/ardupilot_cli.py)."""
    common = []

    def opts(p):
        p.add_argument("--binary", metavar="PATH", help="arducopter-heli (default: $HELI_SITL_ARDUPILOT)")
        p.add_argument("--speedup", default="1", metavar="N", help="ArduPilot's --speedup (default 1)")
        p.add_argument("--params", metavar="TOML", help="model parameter file, for the physics and the generated "
                                                        "ArduPilot file (default: the shipped Ikarus ECO)")
        p.add_argument("--instance", type=int, default=0, metavar="I",
                       help="ArduPilot's -I: MAVLink tcp 5760+10I, physics udp 9002+10I (default 0)")
        p.add_argument("--json", action="store_true", help="the result as JSON")
        p.add_argument("--quiet", action="store_true", help="no ArduPilot messages on stderr")
        common.append(p)

    f = group.add_parser("fly", help="fly ArduPilot over the physics: takeoff, LOITER, STABILIZE, AUTO, RTL, LAND",
                         description="Start the physics and arducopter-heli (wiped parameters, copter-heli.parm, "
                                     "the generated file), then: pre-arm, arm in STABILIZE with the interlock low, "
                                     "run-up, GUIDED takeoff, LOITER hold, 27 s of STABILIZE with centred sticks, "
                                     "an AUTO mission of four waypoints, RTL, LAND. Pass/fail per phase.")
    opts(f)
    f.add_argument("--out", metavar="DIR", help="keep ArduPilot's DataFlash log, its output and the parameter files")
    f.add_argument("--figures", metavar="DIR", help="altitude, attitude and track of the kept log as PNGs")
    f.set_defaults(func=main_fly)

    s = group.add_parser("sysid", help="fly ArduPilot's SYSTEMID mode (25) on one axis and keep the log",
                         description="Fly Copter's System Identification mode at the mixer injection point of one "
                                     "axis (SID_AXIS 10 roll, 11 pitch, 12 yaw, 13 collective) from STABILIZE with "
                                     "a collective pilot holding the height; keep the DataFlash log, logged at the "
                                     "loop rate, and the parameters used in --out DIR.")
    opts(s)
    s.add_argument("--axis", required=True, choices=("roll", "pitch", "yaw", "collective"))
    s.add_argument("--out", required=True, metavar="DIR", help="directory for the log and the parameters")
    s.add_argument("--magnitude", type=float, metavar="U", help="SID_MAGNITUDE, mixer units (default per axis)")
    s.add_argument("--no-hold", action="store_true", help="no slow cyclic pilot holding the point during the chirp")
    s.set_defaults(func=main_sysid)


# ----------------------------------------------------------------------------------------------- figures
def flight_figures(log_path, out_dir) -> list[str]:
    """Altitude, attitude and track of a DataFlash log (POS, ATT, CTUN) as three PNGs; their paths."""
    import matplotlib  # start-up time

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time
    from pymavlink import DFReader  # start-up time

    log = DFReader.DFReader_binary(str(log_path), zero_time_base=True)
    pos, att, ctun, mode = [], [], [], []
    while True:
        m = log.recv_match(type=["POS", "ATT", "CTUN", "MODE"])
        if m is None:
            break
        t = m.TimeUS * 1e-6
        kind = m.get_type()
        if kind == "POS":
            pos.append((t, m.Lat, m.Lng, m.RelHomeAlt))
        elif kind == "ATT":
            att.append((t, m.Roll, m.Pitch, m.DesRoll, m.DesPitch))
        elif kind == "CTUN":
            ctun.append((t, m.Alt, m.DAlt))
        else:
            mode.append((t, MODE_NAMES.get(m.ModeNum, str(m.ModeNum))))
    if not pos or not att:
        raise ArduPilotError(f"{log_path}: no POS or ATT messages to plot")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def marks(ax):
        for t, name in mode:
            ax.axvline(t, color="0.8", lw=0.8)
            ax.text(t, 1.0, " " + name, transform=ax.get_xaxis_transform(), rotation=90, va="top", fontsize=7)

    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot([p[0] for p in pos], [p[3] for p in pos], label="POS.RelHomeAlt")
    manual = [(t, name in ("STABILIZE", "ACRO", "SYSTEMID")) for t, name in mode]

    def is_manual(t):   # no altitude target in a manual-throttle mode (CTUN.DAlt reads 0 there)
        now = [m for tm, m in manual if tm <= t]
        return bool(now and now[-1])
    target = [(c[0], math.nan if is_manual(c[0]) else c[2]) for c in ctun]
    if target:
        ax.plot([c[0] for c in target], [c[1] for c in target], "--", label="CTUN.DAlt (target)")
    marks(ax)
    ax.set(xlabel="time (s)", ylabel="altitude above home (m)")
    ax.legend(loc="lower center", fontsize=8)
    fig.tight_layout()
    paths.append(str(out / "ardupilot_flight_altitude.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(2, 1, figsize=(8, 4.5), sharex=True)
    for ax, i, name in ((axs[0], 1, "roll"), (axs[1], 2, "pitch")):
        ax.plot([a[0] for a in att], [a[i] for a in att], lw=0.8, label=f"ATT.{name.capitalize()}")
        ax.plot([a[0] for a in att], [a[i + 2] for a in att], lw=0.8, ls="--", label="desired")
        ax.set_ylabel(f"{name} (deg)")
        ax.legend(loc="upper right", fontsize=8)
        marks(ax)
    axs[1].set_xlabel("time (s)")
    fig.tight_layout()
    paths.append(str(out / "ardupilot_flight_attitude.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    lat0, lng0 = pos[0][1], pos[0][2]
    north = [(p[1] - lat0) * 1e7 * LATLON_TO_M for p in pos]
    east = [(p[2] - lng0) * 1e7 * LATLON_TO_M * math.cos(math.radians(lat0)) for p in pos]
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(east, north, lw=0.9)
    ax.plot(east[0], north[0], "ko", label="home")
    ax.set(xlabel="east (m)", ylabel="north (m)", aspect="equal")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(str(out / "ardupilot_flight_track.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
