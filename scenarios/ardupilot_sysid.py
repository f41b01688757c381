"""ArduPilot's System Identification mode (SYSTEMID, mode 25) flown over the physics.

``heli-sitl ardupilot sysid --axis roll|pitch|yaw|collective`` (:func:`sysid_flight`): GUIDED
takeoff, LOITER, then STABILIZE with a collective pilot holding the height (and a slow cyclic
pilot pulling the helicopter back to its point, below the chirp's band), then SYSTEMID at the
mixer injection point of the axis (ArduCopter/mode_systemid.cpp, AxisType: MIX_ROLL 10,
MIX_PITCH 11, MIX_YAW 12, MIX_THROTTLE 13, the collective of a TradHeli), then LOITER, LAND,
disarm. SYSTEMID at a mixer axis is refused from LOITER ("Axis requires manual throttle"):
it must be entered from a manual-throttle mode, hence STABILIZE.

The chirp (SID_MAGNITUDE in mixer units, 0.3 to 8 Hz, 5 s fade-in, 60 s recording) is the one
measured to keep roll within about 8 deg on this model; the mode itself adds SYSTEM_ID_DELAY
(1 s) and SID_T_FADE_OUT (2 s).

Logging (ArduCopter/Copter.cpp, Log.cpp, defines.h at 90700977c553), with :data:`LOG_SETTINGS`:

- LOG_BITMASK 137215 = ATTITUDE_FAST (bit 0) + ATTITUDE_MED (1) + GPS (2) + PM (3) + CTUN (4)
  + NTUN (5) + RCIN (6) + IMU (7) + CMD (8) + CURRENT (9) + RCOUT (10) + PID (12) + MOTBATT (17);
  LOG_DISARMED 0, LOG_FILE_BUFSIZE 200 KiB (the largest).
- ATTITUDE_FAST makes ``loop_rate_logging`` (scheduled at the loop rate, 400 Hz in SITL) write
  ANG and RATE and, with PID, PIDR/PIDP/PIDY/PIDA at the loop rate in every mode.
- In SYSTEMID, ATTITUDE_FAST together with ATTITUDE_MED sets ``log_subsample = 1``: SIDD (the
  injected Targ in mixer units, the chirp frequency, gyro and accelerometer), ANG, RATE and the
  PIDs are written on every run() of the mode, at the loop rate.
- RCOU (servo outputs), RCIN, SWSH and HELI are written by ``ten_hz_logging_loop`` only: 10 Hz
  whatever LOG_BITMASK says (no faster RCOU exists in this ArduCopter). The 400 Hz swashplate
  command is the mixer's: SIDD.Targ plus RATE.ROut (roll), RATE.POut (pitch), RATE.YOut (yaw);
  the collective's is SIDD.Targ plus the pilot's collective (RCIN.C3 and CTUN.ThO, both 10 Hz).
- ATT (the AHRS attitude) is written at 10 Hz by ``ten_hz_logging_loop`` (AHRS Write_Attitude);
  the fast attitude is ANG.

Measured with :func:`log_rates` on a roll SYSTEMID flight (speedup 10, ArduPilot 90700977c553),
over the SIDD span: SIDD, ANG, RATE, PIDR, PIDP, PIDY 400 Hz; IMU 50 Hz (two IMUs at 25);
ATT, RCOU, RCIN, SWSH, CTUN 10 Hz; SIDS once (docs/ardupilot.md, "SYSID flights").
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

from sitl.params import load_params

from .ardupilot import (
    CENTRE_US,
    ArduPilotError,
    CollectivePilot,
    FlightPlan,
    Harness,
    Phase,
    arm_and_runup,
    attitude_rms_deg,
    fresh_position,
    land,
    loiter_hold,
    phase_lines,
    prearm,
    samples,
    takeoff,
)

#: SID_AXIS of each axis (ArduCopter/mode.h, ModeSystemId::AxisType): the mixer injection points
AXES = {"roll": 10, "pitch": 11, "yaw": 12, "collective": 13}
#: SID_MAGNITUDE per axis, mixer units (roll/pitch/yaw -1..1; collective 0..1 of the collective range)
MAGNITUDE = {"roll": 0.3, "pitch": 0.3, "yaw": 0.3, "collective": 0.05}

#: logging of every ArduPilot run of heli-sitl ardupilot fly/sysid (see the module docstring)
LOG_BITMASK = ((1 << 0) | (1 << 1) | (1 << 2) | (1 << 3) | (1 << 4) | (1 << 5) | (1 << 6) | (1 << 7) | (1 << 8)
               | (1 << 9) | (1 << 10) | (1 << 12) | (1 << 17))
LOG_SETTINGS = {"LOG_BITMASK": LOG_BITMASK, "LOG_DISARMED": 0, "LOG_FILE_BUFSIZE": 200}


def chirp_settings(axis: str, *, magnitude: float | None = None, f_start_hz: float = 0.3, f_stop_hz: float = 8.0,
                   fade_in_s: float = 5.0, record_s: float = 60.0, fade_out_s: float = 2.0) -> dict:
    """The SID_* parameters of one axis's chirp."""
    if axis not in AXES:
        raise ArduPilotError(f"--axis {axis!r}: wants one of {', '.join(AXES)}")
    return {"SID_AXIS": AXES[axis], "SID_MAGNITUDE": MAGNITUDE[axis] if magnitude is None else magnitude,
            "SID_F_START_HZ": f_start_hz, "SID_F_STOP_HZ": f_stop_hz, "SID_T_FADE_IN": fade_in_s,
            "SID_T_REC": record_s, "SID_T_FADE_OUT": fade_out_s}


def sysid_flight(binary, axis: str, out, *, speedup: float = 1.0, model_params=None, instance: int = 0,
                 altitude_m: float = 10.0, hold_position: bool = True, magnitude: float | None = None,
                 echo=None) -> dict:
    """Fly SYSTEMID on one axis; keep the DataFlash log and the parameters used in ``out``.

    Returns a dict with the phases (as :func:`scenarios.ardupilot.fly`), the chirp's settings, the
    attitude and drift during the mode, and the kept files.
    """
    if not out:
        raise ArduPilotError("heli-sitl ardupilot sysid: give --out DIR for the DataFlash log")
    chirp = chirp_settings(axis, magnitude=magnitude)
    plan = FlightPlan(takeoff_alt_m=altitude_m, loiter_hold_s=5.0)
    phases: list[Phase] = []
    res = {"axis": axis, "speedup": speedup, "chirp": chirp}
    with Harness(binary, speedup=speedup, model_params=model_params, out=out, instance=instance, echo=echo,
                 settings=dict(LOG_SETTINGS, **chirp)) as h:
        link = h.link
        phases.append(prearm(link, plan.prearm_timeout_s))
        home = fresh_position(link)
        phases.append(arm_and_runup(link, plan))
        phases.append(takeoff(link, plan))
        phases.append(loiter_hold(link, plan, name="loiter"))
        hover = link.param("H_COL_HOVER")
        start = fresh_position(link)
        pilot = CollectivePilot(link, -start.z, hover, hold_xy=(start.x, start.y) if hold_position else None)
        pilot(start)
        link.on_position = pilot
        ph = Phase("systemid")
        try:
            if not link.set_mode("STABILIZE"):
                raise ArduPilotError("STABILIZE refused before SYSTEMID")
            link.hold(plan.settle_s)
            t0 = link.t_s
            if not link.set_mode("SYSTEMID"):
                raise ArduPilotError(f"ArduPilot refused SYSTEMID: {link.texts_since(t0 - 1)[-2:]}")
            # SYSTEM_ID_DELAY 1 s, the fade-in, two cycles at the start frequency, the recording, the fade-out
            total = (1.0 + chirp["SID_T_FADE_IN"] + 2.0 / chirp["SID_F_START_HZ"] + chirp["SID_T_REC"]
                     + chirp["SID_T_FADE_OUT"])

            def done():
                return any(x.startswith("SystemID Finished") or x.startswith("SystemID Stopped")
                           for x in link.texts_since(t0))
            link.wait(done, total + 20, "SystemID Finished")
            t1 = link.t_s
            ended = [x for x in link.texts_since(t0) if x.startswith("SystemID")][-1]
            ph.metrics["mode_s"] = round(t1 - t0, 2)
            ph.metrics["ended"] = ended
            ph.check(ended.startswith("SystemID Finished"), ended)
            att = [a for a in link.att if t0 <= a[0] <= t1]
            ph.metrics["roll_max_deg"] = round(max(abs(math.degrees(a[1])) for a in att), 2)
            ph.metrics["pitch_max_deg"] = round(max(abs(math.degrees(a[2])) for a in att), 2)
            # about the hover attitude (the roll trim is 5.9 deg): the settled STABILIZE before the mode
            before = [a for a in link.att if t0 - plan.settle_s + 1 <= a[0] < t0]
            for i, name in ((1, "roll"), (2, "pitch")):
                trim = sum(a[i] for a in before) / len(before)
                ph.metrics[f"{name}_excursion_max_deg"] = round(max(abs(math.degrees(a[i] - trim)) for a in att), 2)
            ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t0, t1).items()})
            seg = samples(link, t0, t1)
            ph.metrics["drift_max_m"] = round(max(math.hypot(s.x - start.x, s.y - start.y) for s in seg), 2)
            ph.metrics["altitude_error_max_m"] = round(max(abs(s.z - start.z) for s in seg), 3)
            ph.check(ph.metrics["roll_excursion_max_deg"] <= 15 and ph.metrics["pitch_excursion_max_deg"] <= 15,
                     "attitude more than 15 deg from hover during the chirp")
            res["window_s"] = [round(t0, 2), round(t1, 2)]
            link.set_mode("STABILIZE")
            link.hold(2.0)
        finally:
            link.on_position = None
            phases.append(ph)
        link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=CENTRE_US, ch4=CENTRE_US)
        if not link.set_mode("LOITER"):
            raise ArduPilotError("LOITER refused after SYSTEMID")
        link.hold(plan.settle_s)
        phases.append(land(link, plan, home))
        res["sim_s"] = round(link.t_s, 2)
    res["physics"] = h.physics_summary
    res["kept"] = h.kept
    out = Path(out)
    if model_params is not None:
        shutil.copy2(model_params, out / "model.toml")
    else:   # the truth the log's identification is checked against
        load_params(None).to_toml(out / "model.toml")
    res["passed"] = all(p.passed for p in phases)
    res["phases"] = [p.to_dict() for p in phases]
    (out / "sysid.json").write_text(json.dumps(res, indent=2) + "\n")
    return res


def log_rates(path, types=("SIDD", "SIDS", "ANG", "RATE", "ATT", "RCOU", "RCIN", "SWSH", "PIDR", "PIDP", "PIDY",
                           "CTUN", "IMU"), window_us: tuple | None = None) -> dict:
    """Messages per second of each type in a DataFlash log (over ``window_us``, default: the SIDD span).

    Measured on a roll SYSTEMID flight at speedup 1 with :data:`LOG_SETTINGS`: see docs/ardupilot.md.
    """
    from pymavlink import DFReader  # start-up time

    log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    stamps: dict = {t: [] for t in types}
    while True:
        m = log.recv_match(type=list(types))
        if m is None:
            break
        t = getattr(m, "TimeUS", None)
        if t is not None:
            stamps[m.get_type()].append(t)
    if window_us is None:
        sidd = stamps.get("SIDD") or []
        window_us = (sidd[0], sidd[-1]) if len(sidd) > 1 else None
    rates = {}
    for k, ts in stamps.items():
        if window_us is not None:
            inside = [t for t in ts if window_us[0] <= t <= window_us[1]]
            span = (window_us[1] - window_us[0]) * 1e-6
        else:
            inside = ts
            span = (ts[-1] - ts[0]) * 1e-6 if len(ts) > 1 else 0.0
        rates[k] = round(len(inside) / span, 1) if span > 0 else 0.0
    return rates


def log_parameters(path, names=None) -> dict:
    """The parameters a DataFlash log holds (its PARM messages; the last value of each), or only ``names``."""
    from pymavlink import DFReader  # start-up time

    log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    values = {}
    while True:
        m = log.recv_match(type="PARM")
        if m is None:
            break
        if names is None or m.Name in names:
            values[m.Name] = m.Value
    return values


def format_sysid(res: dict) -> str:
    lines = [f"{'PASS' if res.get('passed') else 'FAIL'} ardupilot sysid {res['axis']} at speedup "
             f"{res['speedup']:g}: SID_AXIS {res['chirp']['SID_AXIS']}, magnitude {res['chirp']['SID_MAGNITUDE']}"]
    lines.extend(phase_lines(res["phases"]))
    if res.get("kept"):
        lines.append(f"  kept in {res['kept']['dir']}: {', '.join(Path(x).name for x in res['kept']['logs'])}")
    return "\n".join(lines)


__all__ = ["AXES", "MAGNITUDE", "LOG_BITMASK", "LOG_SETTINGS", "chirp_settings", "sysid_flight", "log_rates",
           "log_parameters", "format_sysid"]
