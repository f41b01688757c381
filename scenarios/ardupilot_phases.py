"""The phases of ``heli-sitl ardupilot fly`` and :class:`FlightPlan`, the figures they are judged by.

Pre-arm, arm in STABILIZE with the motor interlock low, rotor run-up, GUIDED takeoff, LOITER hold,
STABILIZE with centred sticks (a collective pilot holds the height), an AUTO mission of four
waypoints, RTL, LAND and disarm. Each phase returns a :class:`Phase` with pass/fail and its metrics
(units in their names); :func:`scenarios.ardupilot.fly` runs them in order.

Facts of ArduCopter 4.7.0-dev (commit 90700977c553) this relies on:

- arming with the interlock (RC8, SITL's default 1800 us) high fails "Arm: Motor Interlock
  Enabled": ch8 is held at 1000 us to arm and raised afterwards;
- a mode without manual throttle is refused until the rotor's run-up (``H_RSC_RUNUP_TIME``)
  is over ("runup not complete"); the first accepted GUIDED is taken as its end;
- channel 5 is never overridden (1500 us there selects flight-mode slot 4, AUTO in the stock
  file, and pre-arm fails "Mode requires mission"); modes are set with MAV_CMD_DO_SET_MODE;
- LAND disarms by itself after touchdown (``land`` lowers the interlock only if it has not within 10 s).
"""

from __future__ import annotations

import dataclasses
import math

from .ardupilot_facts import (
    CENTRE_US,
    INTERLOCK_OFF_US,
    INTERLOCK_ON_US,
    LATLON_TO_M,
    LOW_US,
    PREARM_BIT,
    ArduPilotError,
)
from .ardupilot_link import CollectivePilot, Link, Sample


# ----------------------------------------------------------------------------------------------- phases
@dataclasses.dataclass
class Phase:
    """One phase of a flight: pass/fail, metrics (units in their names) and reasons."""

    name: str
    passed: bool = True
    metrics: dict = dataclasses.field(default_factory=dict)
    reasons: list = dataclasses.field(default_factory=list)

    def check(self, ok: bool, reason: str) -> None:
        if not ok:
            self.passed = False
            self.reasons.append(reason)

    def to_dict(self) -> dict:
        return {"name": self.name, "passed": self.passed, "metrics": self.metrics, "reasons": self.reasons}


def enter_mode(link: Link, ph: Phase, mode: str) -> bool:
    """Ask ArduPilot for ``mode``; a refusal fails ``ph`` with ArduPilot's latest message as the reason."""
    ok = link.set_mode(mode)
    ph.check(ok, f"{mode} refused: {link.texts_since(link.t_s - 2)[-1:]}")
    return ok


def _rms(values) -> float:
    v = list(values)
    if not v:
        return math.nan
    mean = sum(v) / len(v)
    return math.sqrt(sum((x - mean) ** 2 for x in v) / len(v))


def attitude_rms_deg(link: Link, t0: float, t1: float) -> dict:
    """RMS of roll and pitch about their mean over [t0, t1] (s), deg."""
    a = [x for x in link.att if t0 <= x[0] <= t1]
    return {"roll_rms_deg": math.degrees(_rms(x[1] for x in a)),
            "pitch_rms_deg": math.degrees(_rms(x[2] for x in a))}


def samples(link: Link, t0: float, t1: float = math.inf) -> list[Sample]:
    return [s for s in link.track if t0 <= s.t_s <= t1]


def fresh_position(link: Link) -> Sample:
    """The next LOCAL_POSITION_NED after now (not one queued earlier)."""
    n = len(link.track)
    link.wait(lambda: len(link.track) > n, 5, "fresh LOCAL_POSITION_NED")
    return link.track[n]


@dataclasses.dataclass
class FlightPlan:
    """What :func:`fly` flies; lengths in m, times in s (simulation time)."""

    takeoff_alt_m: float = 5.0
    loiter_hold_s: float = 20.0
    settle_s: float = 5.0
    stabilize_s: float = 27.0
    #: the four waypoints, north and east of the point the mission starts at (m)
    waypoints_ne_m: tuple = ((10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 0.0))
    waypoint_hold_s: float = 1.0
    prearm_timeout_s: float = 180.0
    runup_timeout_s: float = 40.0
    # done-when figures (issue 23)
    stabilize_drift_max_m: float = 10.0
    loiter_hold_max_m: float = 0.5
    waypoint_pass_max_m: float = 1.0
    touchdown_max_mps: float = 1.0


def prearm(link: Link, timeout_s: float) -> Phase:
    """Wait for SYS_STATUS's pre-arm bit; name the failing check (STATUSTEXT "PreArm: ...") otherwise."""
    ph = Phase("prearm")
    # the interlock is a pre-arm check: low (and the collective low, the sticks centred) from the start
    link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=LOW_US, ch4=CENTRE_US, ch8=INTERLOCK_OFF_US)

    def ok():
        s = link.last.get("SYS_STATUS")
        gps = link.last.get("GPS_RAW_INT")
        return (s is not None and s.onboard_control_sensors_health & PREARM_BIT and link.pos is not None
                and gps is not None and gps.fix_type >= 3)

    def failure():
        fails = [x for x in link.texts_since(0) if x.startswith(("PreArm:", "Arm:"))]
        if not fails:   # ask: an arming attempt names the failing check at once
            try:
                link.command(400, 1, timeout_s=3)
                link.hold(1.0)
            except ArduPilotError:
                pass
            fails = [x for x in link.texts_since(0) if x.startswith(("PreArm:", "Arm:"))]
        return (f"ArduPilot's pre-arm checks did not pass within {timeout_s:g} s: "
                + (fails[-1] if fails else "no PreArm message (SYS_STATUS never showed the pre-arm bit)"))

    ph.metrics["time_s"] = round(link.wait(ok, timeout_s, "pre-arm", fail=failure), 2)
    return ph


def arm_and_runup(link: Link, plan: FlightPlan) -> Phase:
    """STABILIZE, sticks centred and collective low, interlock low; arm; interlock high; run-up."""
    ph = Phase("arm_runup")
    link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=LOW_US, ch4=CENTRE_US, ch8=INTERLOCK_OFF_US)
    if not link.set_mode("STABILIZE"):
        raise ArduPilotError(f"ArduPilot refused STABILIZE: {link.texts_since(link.t_s - 2)}")
    t0 = link.t_s
    end = t0 + 30
    result = -1
    while link.t_s < end:
        result = link.arm()
        if result == 0:
            break
        link.hold(1.0)
    if not link.armed:
        said = [x for x in link.texts_since(t0) if "Arm" in x]
        raise ArduPilotError(f"ArduPilot did not arm in STABILIZE (result {result}): "
                             f"{said[-1] if said else 'no reason given'}")
    ph.metrics["arm_time_s"] = round(link.t_s - t0, 2)
    link.rc(ch8=INTERLOCK_ON_US)
    t1 = link.t_s
    runup = link.param("H_RSC_RUNUP_TIME")
    # a mode without manual throttle is refused until the run-up is complete: the first accepted GUIDED ends it
    # (asked from H_RSC_RUNUP_TIME on, so that the log does not fill with refusals)
    link.hold(max(0.0, runup - (link.t_s - t1)))
    while True:
        if link.set_mode("GUIDED"):
            break
        if link.t_s - t1 > plan.runup_timeout_s:
            raise ArduPilotError(f"rotor run-up not complete within {plan.runup_timeout_s:g} s: "
                                 f"{link.texts_since(t1)[-1:] or 'GUIDED refused'}")
        link.hold(0.5)
    ph.metrics["runup_s"] = round(link.t_s - t1, 2)
    ph.metrics["H_RSC_RUNUP_TIME_s"] = runup
    ph.check(link.armed, "disarmed during the run-up")
    return ph


def takeoff(link: Link, plan: FlightPlan) -> Phase:
    """GUIDED takeoff (MAV_CMD_NAV_TAKEOFF) to the plan's altitude: time to altitude, then 5 s hold."""
    ph = Phase("guided_takeoff")
    z0 = fresh_position(link).z
    t0 = link.t_s
    result = link.command(22, 0, 0, 0, 0, 0, 0, plan.takeoff_alt_m)      # MAV_CMD_NAV_TAKEOFF
    ph.check(result == 0, f"takeoff refused (MAV_RESULT {result}): {link.texts_since(t0 - 1)[-1:]}")
    if result != 0:
        return ph
    target = plan.takeoff_alt_m
    link.wait(lambda: z0 - link.pos.z >= 0.95 * target, 30, f"climb to {0.95 * target:g} m")
    ph.metrics["time_to_altitude_s"] = round(link.t_s - t0, 2)
    t1 = link.t_s
    link.hold(plan.settle_s)
    seg = samples(link, t1)
    ph.metrics["peak_altitude_m"] = round(max(z0 - s.z for s in seg), 3)
    ph.metrics["altitude_error_max_m"] = round(max(abs(z0 - s.z - target) for s in samples(link, t1 + 2)), 3)
    ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t1, link.t_s).items()})
    ph.check(ph.metrics["time_to_altitude_s"] <= 20, "climb slower than 20 s")
    return ph


def loiter_hold(link: Link, plan: FlightPlan, name: str = "loiter_hold") -> Phase:
    """LOITER with centred sticks: a fresh reference after settling, then the worst 3-D wander."""
    ph = Phase(name)
    link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=CENTRE_US, ch4=CENTRE_US)
    if not enter_mode(link, ph, "LOITER"):
        return ph
    link.hold(plan.settle_s)
    ref = fresh_position(link)
    t0 = ref.t_s
    link.hold(plan.loiter_hold_s)
    seg = samples(link, t0)
    worst = max(math.dist((s.x, s.y, s.z), (ref.x, ref.y, ref.z)) for s in seg)
    ph.metrics["position_hold_max_m"] = round(worst, 3)
    ph.metrics["horizontal_hold_max_m"] = round(max(math.hypot(s.x - ref.x, s.y - ref.y) for s in seg), 3)
    ph.metrics["altitude_error_max_m"] = round(max(abs(s.z - ref.z) for s in seg), 3)
    ph.metrics["hold_s"] = round(seg[-1].t_s - t0, 2)
    ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t0, link.t_s).items()})
    ph.check(worst <= plan.loiter_hold_max_m, f"LOITER wandered {worst:.2f} m > {plan.loiter_hold_max_m} m")
    return ph


def stabilize_drift(link: Link, plan: FlightPlan, hover_stick: float) -> Phase:
    """STABILIZE with centred cyclic and yaw sticks; a collective pilot holds the height. Drift in 27 s."""
    ph = Phase("stabilize_drift")
    start = fresh_position(link)
    pilot = CollectivePilot(link, -start.z, hover_stick)
    pilot(start)
    link.on_position = pilot
    try:
        ok = link.set_mode("STABILIZE")
        ph.check(ok, "STABILIZE refused")
        if not ok:
            return ph
        t0 = link.t_s
        ref = fresh_position(link)
        link.hold(plan.stabilize_s)
    finally:
        link.on_position = None
    seg = samples(link, t0)
    drift = [math.hypot(s.x - ref.x, s.y - ref.y) for s in seg]
    ph.metrics["drift_m"] = round(drift[-1], 3)
    ph.metrics["drift_max_m"] = round(max(drift), 3)
    ph.metrics["seconds"] = round(seg[-1].t_s - t0, 2)
    ph.metrics["altitude_error_max_m"] = round(max(abs(s.z - ref.z) for s in seg), 3)
    ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t0, link.t_s).items()})
    ph.check(max(drift) <= plan.stabilize_drift_max_m,
             f"STABILIZE drifted {max(drift):.1f} m > {plan.stabilize_drift_max_m} m in {plan.stabilize_s:g} s")
    return ph


def ne_to_latlon(lat_e7: int, lon_e7: int, north_m: float, east_m: float) -> tuple[int, int]:
    """ArduPilot's Location::offset (flat earth, LATLON_TO_M, longitude scaled by cos(latitude))."""
    dlat = north_m / LATLON_TO_M
    dlon = east_m / (LATLON_TO_M * max(math.cos(math.radians(lat_e7 * 1e-7)), 0.01))
    return int(round(lat_e7 + dlat)), int(round(lon_e7 + dlon))


def auto_mission(link: Link, plan: FlightPlan) -> Phase:
    """Four waypoints from here at the current altitude; the closest approach to each."""
    ph = Phase("auto_mission")
    here = fresh_position(link)
    g = link.last["GLOBAL_POSITION_INT"]
    alt = g.relative_alt / 1000.0
    items = [(0, 16, 0, 0, 0, 0, g.lat, g.lon, 0.0)]
    targets = []
    for n, e in plan.waypoints_ne_m:
        lat, lon = ne_to_latlon(g.lat, g.lon, n, e)
        items.append((6, 16, plan.waypoint_hold_s, 0, 0, 0, lat, lon, alt))    # GLOBAL_RELATIVE_ALT_INT
        targets.append((here.x + n, here.y + e, here.z))
    link.upload_mission(items)
    link.reached.clear()
    if not enter_mode(link, ph, "AUTO"):
        return ph
    t0 = link.t_s
    last = len(plan.waypoints_ne_m)
    link.wait(lambda: last in link.reached, 120, f"waypoint {last} reached")
    link.hold(plan.waypoint_hold_s + 1)
    seg = samples(link, t0)
    passes = [min(math.dist((s.x, s.y, s.z), wp) for s in seg) for wp in targets]
    ph.metrics["waypoint_pass_m"] = [round(d, 3) for d in passes]
    ph.metrics["duration_s"] = round(link.reached[last] - t0, 2)
    ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t0, link.t_s).items()})
    for i, d in enumerate(passes, 1):
        ph.check(d <= plan.waypoint_pass_max_m, f"waypoint {i} passed at {d:.2f} m > {plan.waypoint_pass_max_m} m")
    return ph


def rtl(link: Link, plan: FlightPlan, home: Sample) -> Phase:
    """RTL at the current altitude until over home (within 1 m, slower than 0.3 m/s)."""
    ph = Phase("rtl")
    if not enter_mode(link, ph, "RTL"):
        return ph
    t0 = link.t_s

    def over_home():
        p = link.pos
        return math.hypot(p.x - home.x, p.y - home.y) <= 1.0 and math.hypot(p.vx, p.vy) < 0.3
    link.wait(over_home, 90, "return over home")
    p = link.pos
    ph.metrics["return_s"] = round(link.t_s - t0, 2)
    ph.metrics["home_error_m"] = round(math.hypot(p.x - home.x, p.y - home.y), 3)
    return ph


def land(link: Link, plan: FlightPlan, home: Sample) -> Phase:
    """LAND: touchdown speed (descent rate where the skids are within 0.3 m of the ground), then the
    interlock low (a TradHeli disarms at ground idle) and disarm."""
    ph = Phase("land")
    if not enter_mode(link, ph, "LAND"):
        return ph
    t0 = link.t_s

    def landed():
        e = link.last.get("EXTENDED_SYS_STATE")
        return (e is not None and e.landed_state == 1) or not link.armed
    link.wait(landed, 120, "touchdown (EXTENDED_SYS_STATE on ground)")
    ph.metrics["descent_s"] = round(link.t_s - t0, 2)
    seg = samples(link, t0)
    low = [s for s in seg if home.z - s.z <= 0.3]
    ph.metrics["touchdown_speed_mps"] = round(low[0].vz, 3) if low else math.nan
    p = link.pos
    ph.metrics["landing_error_m"] = round(math.hypot(p.x - home.x, p.y - home.y), 3)
    t1 = link.t_s
    try:    # ArduPilot's LAND disarms by itself once the land detector is sure
        link.wait(lambda: not link.armed, 10, "disarm after landing")
        ph.metrics["disarmed_by"] = "LAND"
    except ArduPilotError:
        link.rc(ch3=LOW_US, ch8=INTERLOCK_OFF_US)
        link.wait(lambda: not link.armed, 30, "disarm after landing, interlock low")
        ph.metrics["disarmed_by"] = "interlock low"
    ph.metrics["disarm_after_s"] = round(link.t_s - t1, 2)
    ph.check(not link.armed, "did not disarm")
    if low:
        ph.check(low[0].vz <= plan.touchdown_max_mps,
                 f"touchdown at {low[0].vz:.2f} m/s > {plan.touchdown_max_mps} m/s")
    return ph
