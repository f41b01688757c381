"""Designed flights: a set-point tour relative to the take-off point plus multisine stick offsets.

A :class:`DesignedFlight` is what a designed identification flight is: take off to
``takeoff_height_m`` (skid height above the take-off ground), fly the :class:`Leg` s
(set points north/east of the take-off point and at a skid height, reached at a
speed, then held ``duration_s``), and from ``excitation.start_s`` add a periodic
random-phase multisine to each stick axis (:class:`Excitation`). The discrepancy
workflow's proposer (``heli-sitl discrepancy LOG --propose-flight FILE``) writes one
as JSON (:meth:`DesignedFlight.save`); it is flown

* in the simulator by :func:`fly_plan` (and ``heli-sitl simulate --flight-plan FILE``),
  with :class:`PlanPilot`, the virtual pilot of :mod:`control.pilot` flying the tour;
* by a person through the onboard stabiliser's modes, from :func:`describe`;
* by a MAVSDK scenario against the live vehicle (``heli-sitl scenario flight-plan``).

:class:`PlanPilot` flies exactly what ``experiments.discrepancy_flights.FlightPilot``
has always flown (that class is now a thin user of it): the first leg starts
:data:`FIRST_LEG_S` after the first reading once the take-off is done, the next one
when the set point has arrived and the leg's hold is over; the multisine table of
each axis is one period long, indexed by the frame count, its phases drawn from
``numpy.random.default_rng(seed + SEED_OFFSET)`` for the axes in the order of
:data:`AXES`.

Units: m, m/s, s, Hz; stick offsets in the normalised units of
:meth:`sitl.simulator.Simulator.set_sticks` (roll, pitch, yaw of -1..1, collective of
0..1; ``heave`` is the collective). Pure maths except :meth:`DesignedFlight.save` /
:meth:`DesignedFlight.load`.

>>> plan = DesignedFlight(30.0, 0.6, (Leg(3.0, 4.0, 0.0, 0.6, 1.2),), excitation=Excitation({"heave": 0.04}))
>>> DesignedFlight.from_dict(plan.to_dict()) == plan
True
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.design import design, hover_model
from control.excitation import design_multisine, multisine
from control.pilot import FlightPlan as PilotFlightPlan
from control.pilot import VirtualPilot
from sitl.errors import HeliSitlError
from sitl.sensors import FRAME_S

FORMAT = "heli-sitl flight plan"
VERSION = 1

#: Stick axes of the excitation, in the order their multisine phases are drawn; ``heave`` is the collective.
AXES = ("roll", "pitch", "yaw", "heave")
#: Peak multisine offset allowed on an axis (normalised stick: a full half-throw of roll, pitch and yaw, the whole
#: collective range).
STICK_AMPLITUDE_MAX = 1.0
#: Skid heights a plan may ask for (take-off and legs), m.
HEIGHT_MIN_M = 0.1
HEIGHT_MAX_M = 20.0
#: Fastest set-point move, m/s (the pilot's set point; the helicopter follows it).
SPEED_MAX_M_S = 8.0
#: Top of the multisine band, Hz (below the 25 Hz Nyquist frequency of the 50 Hz frame).
F_MAX_LIMIT_HZ = 20.0
#: Longest flight, s.
DURATION_MAX_S = 3600.0
#: The first leg starts this long after the first reading (and once the take-off is done), s.
FIRST_LEG_S = 4.0
#: The multisine phases come from ``default_rng(excitation.seed + SEED_OFFSET)``.
SEED_OFFSET = 7919
#: Crest-factor trials of each axis's multisine (:func:`control.excitation.design_multisine`).
N_TRIALS = 4
#: The set point counts as arrived within this distance of the leg's target, m.
ARRIVED_M = 0.05
#: Set-point acceleration of the pilot on the legs, m/s^2 (brisker than the pilot's default).
ACCEL_M_S2 = 1.0
#: The onboard stabiliser's modes a person may fly a plan in (docs/vehicle.md).
MODE_HINTS = ("ALT_HOLD", "POSITION", "STABILIZE", "GUIDED", "MANUAL")


class FlightPlanError(HeliSitlError, ValueError):
    """A flight plan (file or value) is invalid; the message names the field."""


@dataclass(frozen=True)
class Leg:
    """One set point of the tour: ``north_m``/``east_m`` of the take-off point, ``height_m`` skid height above the
    take-off ground, reached at ``speed_m_s`` and then held ``duration_s``."""

    duration_s: float
    north_m: float
    east_m: float
    height_m: float
    speed_m_s: float


@dataclass(frozen=True)
class Excitation:
    """Multisine stick offsets: ``amplitude`` is the peak offset per axis (``roll``, ``pitch``, ``yaw``, ``heave``;
    missing or 0 = none), on the harmonics of ``1/period_s`` in ``f_min_hz..f_max_hz``, added from ``start_s`` s after
    the first reading; ``seed`` draws the phases."""

    amplitude: dict = field(default_factory=dict)
    f_min_hz: float = 0.1
    f_max_hz: float = 8.0
    period_s: float = 12.0
    start_s: float = 3.0
    seed: int = 0

    def amplitude_of(self, axis: str) -> float:
        """Peak offset on ``axis`` (0 if the plan leaves it out)."""
        return float(self.amplitude.get(axis, 0.0))

    @property
    def active(self) -> bool:
        """True if any axis is excited."""
        return any(self.amplitude_of(ax) != 0.0 for ax in AXES)


@dataclass(frozen=True)
class DesignedFlight:
    """A designed flight: take-off height, set-point legs, multisine excitation, and what it is for.

    ``repeat_legs``: after the last leg start again from the first (else hold the last set point).
    ``effects``/``predicted``: the library effects it is meant to reveal and, per effect, what the proposer
    predicts (``{"strength_min": float, "parameters": {...}}``). ``mode_hint``: the onboard stabiliser's mode a
    person flies it in (:data:`MODE_HINTS`).
    """

    duration_s: float
    takeoff_height_m: float
    legs: tuple = ()
    repeat_legs: bool = True
    excitation: Excitation = field(default_factory=Excitation)
    purpose: str = ""
    effects: tuple = ()
    predicted: dict = field(default_factory=dict)
    mode_hint: str = "ALT_HOLD"

    def __post_init__(self):
        object.__setattr__(self, "legs", tuple(self.legs))
        object.__setattr__(self, "effects", tuple(self.effects))
        validate(self)

    # -- JSON ---------------------------------------------------------------
    def to_dict(self) -> dict:
        """The plan as the JSON object of a flight-plan file."""
        ex = self.excitation
        return {
            "format": FORMAT, "version": VERSION,
            "duration_s": float(self.duration_s), "takeoff_height_m": float(self.takeoff_height_m),
            "legs": [{"duration_s": float(g.duration_s), "north_m": float(g.north_m), "east_m": float(g.east_m),
                      "height_m": float(g.height_m), "speed_m_s": float(g.speed_m_s)} for g in self.legs],
            "repeat_legs": bool(self.repeat_legs),
            "excitation": {"amplitude": {ax: float(v) for ax, v in ex.amplitude.items()},
                           "f_min_hz": float(ex.f_min_hz), "f_max_hz": float(ex.f_max_hz),
                           "period_s": float(ex.period_s), "start_s": float(ex.start_s), "seed": int(ex.seed)},
            "purpose": self.purpose, "effects": list(self.effects), "predicted": _plain(self.predicted),
            "mode_hint": self.mode_hint,
        }

    @classmethod
    def from_dict(cls, d) -> "DesignedFlight":
        """Read a plan from the JSON object of a flight-plan file; raise :class:`FlightPlanError` naming the fault."""
        if not isinstance(d, dict):
            raise FlightPlanError("flight plan: expected a JSON object")
        if d.get("format") != FORMAT:
            raise FlightPlanError(f"flight plan: 'format' must be {FORMAT!r}, got {d.get('format')!r}")
        if d.get("version") != VERSION:
            raise FlightPlanError(f"flight plan: unsupported version {d.get('version')!r} (this reads {VERSION})")
        _known(d, {"format", "version", "duration_s", "takeoff_height_m", "legs", "repeat_legs", "excitation",
                   "purpose", "effects", "predicted", "mode_hint"}, "flight plan")
        duration_s = _num(d, "duration_s", "flight plan")
        takeoff_height_m = _num(d, "takeoff_height_m", "flight plan")
        legs_raw = _need(d, "legs", "flight plan")
        if not isinstance(legs_raw, list):
            raise FlightPlanError("flight plan: 'legs' must be a list")
        legs = []
        for i, g in enumerate(legs_raw):
            where = f"legs[{i}]"
            if not isinstance(g, dict):
                raise FlightPlanError(f"flight plan: {where} must be an object")
            _known(g, {"duration_s", "north_m", "east_m", "height_m", "speed_m_s"}, where)
            legs.append(Leg(*(_num(g, k, where) for k in ("duration_s", "north_m", "east_m", "height_m",
                                                          "speed_m_s"))))
        ex_raw = _need(d, "excitation", "flight plan")
        if not isinstance(ex_raw, dict):
            raise FlightPlanError("flight plan: 'excitation' must be an object")
        _known(ex_raw, {"amplitude", "f_min_hz", "f_max_hz", "period_s", "start_s", "seed"}, "excitation")
        amp = _need(ex_raw, "amplitude", "excitation")
        if not isinstance(amp, dict):
            raise FlightPlanError("flight plan: excitation.amplitude must be an object of axis -> peak stick")
        amplitude = {str(ax): _num(amp, ax, "excitation.amplitude") for ax in amp}
        defaults = Excitation()
        ex = Excitation(amplitude,
                        *(_num(ex_raw, k, "excitation") if k in ex_raw else getattr(defaults, k)
                          for k in ("f_min_hz", "f_max_hz", "period_s", "start_s")),
                        seed=_int(ex_raw, "seed", "excitation") if "seed" in ex_raw else defaults.seed)
        repeat = d.get("repeat_legs", True)
        if not isinstance(repeat, bool):
            raise FlightPlanError("flight plan: 'repeat_legs' must be true or false")
        effects = d.get("effects", [])
        if not (isinstance(effects, list) and all(isinstance(e, str) for e in effects)):
            raise FlightPlanError("flight plan: 'effects' must be a list of effect names")
        predicted = d.get("predicted", {})
        if not (isinstance(predicted, dict) and all(isinstance(v, dict) for v in predicted.values())):
            raise FlightPlanError("flight plan: 'predicted' must be an object of effect -> object")
        for key in ("purpose", "mode_hint"):
            if key in d and not isinstance(d[key], str):
                raise FlightPlanError(f"flight plan: {key!r} must be a string")
        return cls(duration_s, takeoff_height_m, tuple(legs),
                   repeat, ex, d.get("purpose", ""), tuple(effects), predicted, d.get("mode_hint", "ALT_HOLD"))

    def save(self, path) -> Path:
        """Write the plan as JSON to ``path``; returns the path."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        return path

    @classmethod
    def load(cls, path) -> "DesignedFlight":
        """Read a plan file; a missing, unreadable or invalid file raises :class:`FlightPlanError` (one line)."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise FlightPlanError(f"flight plan {path}: cannot read it ({exc.strerror or exc})") from None
        except UnicodeDecodeError:
            raise FlightPlanError(f"flight plan {path}: not a text (JSON) file") from None
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FlightPlanError(f"flight plan {path}: not JSON ({exc.msg} at line {exc.lineno})") from None
        try:
            return cls.from_dict(d)
        except FlightPlanError as exc:
            raise FlightPlanError(f"{path}: {exc}") from None


def _plain(obj):
    """JSON-ready copy of nested dicts/lists of numbers and strings."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    return float(obj)


def _known(d: dict, keys: set, where: str) -> None:
    extra = sorted(set(d) - keys)
    if extra:
        name = extra[0] if where == "flight plan" else f"{where}.{extra[0]}"
        raise FlightPlanError(f"flight plan: unknown field {name!r} (known: {', '.join(sorted(keys))})")


def _need(d: dict, key: str, where: str):
    if key not in d:
        inside = "" if where == "flight plan" else f" in {where}"
        raise FlightPlanError(f"flight plan: missing field {key!r}{inside}")
    return d[key]


def _num(d: dict, key: str, where: str) -> float:
    v = _need(d, key, where)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise FlightPlanError(f"flight plan: {where}.{key} must be a finite number, got {v!r}")
    return float(v)


def _int(d: dict, key: str, where: str) -> int:
    v = _need(d, key, where)
    if isinstance(v, bool) or not isinstance(v, int):
        raise FlightPlanError(f"flight plan: {where}.{key} must be an integer, got {v!r}")
    return v


def _finite(v, what: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise FlightPlanError(f"flight plan: {what} must be a number, got {v!r}") from None
    if not math.isfinite(x):
        raise FlightPlanError(f"flight plan: {what} must be finite, got {v!r}")
    return x


def _height(v, what: str) -> None:
    h = _finite(v, what)
    if not HEIGHT_MIN_M <= h <= HEIGHT_MAX_M:
        raise FlightPlanError(f"flight plan: {what} {h:g} m is outside {HEIGHT_MIN_M:g}..{HEIGHT_MAX_M:g} m")


def validate(plan: DesignedFlight) -> None:
    """Raise :class:`FlightPlanError` (one line naming the field) unless the plan is within the limits."""
    dur = _finite(plan.duration_s, "duration_s")
    if not 0.0 < dur <= DURATION_MAX_S:
        raise FlightPlanError(f"flight plan: duration_s must be in (0, {DURATION_MAX_S:g}] s, got {dur:g}")
    _height(plan.takeoff_height_m, "takeoff_height_m")
    for i, g in enumerate(plan.legs):
        if not isinstance(g, Leg):
            raise FlightPlanError(f"flight plan: legs[{i}] must be a Leg, got {type(g).__name__}")
        d = _finite(g.duration_s, f"legs[{i}].duration_s")
        if d < 0.0:
            raise FlightPlanError(f"flight plan: legs[{i}].duration_s must not be negative, got {d:g}")
        _finite(g.north_m, f"legs[{i}].north_m")
        _finite(g.east_m, f"legs[{i}].east_m")
        _height(g.height_m, f"legs[{i}].height_m")
        v = _finite(g.speed_m_s, f"legs[{i}].speed_m_s")
        if not 0.0 < v <= SPEED_MAX_M_S:
            raise FlightPlanError(f"flight plan: legs[{i}].speed_m_s {v:g} m/s is outside (0, {SPEED_MAX_M_S:g}]")
    ex = plan.excitation
    if not isinstance(ex, Excitation):
        raise FlightPlanError("flight plan: excitation must be an Excitation")
    if not isinstance(ex.amplitude, dict):
        raise FlightPlanError("flight plan: excitation.amplitude must be a dict of axis -> peak stick")
    for ax, a in ex.amplitude.items():
        if ax not in AXES:
            raise FlightPlanError(f"flight plan: unknown axis {ax!r} in excitation.amplitude (axes: {', '.join(AXES)})")
        a = _finite(a, f"excitation.amplitude.{ax}")
        if not 0.0 <= a <= STICK_AMPLITUDE_MAX:
            raise FlightPlanError(f"flight plan: excitation.amplitude.{ax} {a:g} is beyond the stick range "
                                  f"(0..{STICK_AMPLITUDE_MAX:g})")
    f_min = _finite(ex.f_min_hz, "excitation.f_min_hz")
    f_max = _finite(ex.f_max_hz, "excitation.f_max_hz")
    period = _finite(ex.period_s, "excitation.period_s")
    start = _finite(ex.start_s, "excitation.start_s")
    if f_min <= 0.0:
        raise FlightPlanError(f"flight plan: excitation.f_min_hz must be positive, got {f_min:g}")
    if f_max > F_MAX_LIMIT_HZ:
        raise FlightPlanError(f"flight plan: excitation.f_max_hz {f_max:g} Hz is above {F_MAX_LIMIT_HZ:g} Hz")
    if f_max < f_min:
        raise FlightPlanError(f"flight plan: excitation.f_max_hz {f_max:g} Hz is below f_min_hz {f_min:g} Hz")
    if not 0.0 < period <= DURATION_MAX_S:
        raise FlightPlanError(f"flight plan: excitation.period_s must be in (0, {DURATION_MAX_S:g}] s, got {period:g}")
    if max(1, math.ceil(f_min * period - 1e-9)) > math.floor(f_max * period + 1e-9):
        raise FlightPlanError(f"flight plan: no harmonic of 1/{period:g} s lies in {f_min:g}..{f_max:g} Hz; "
                              "lengthen excitation.period_s")
    if start < 0.0:
        raise FlightPlanError(f"flight plan: excitation.start_s must not be negative, got {start:g}")
    if isinstance(ex.seed, bool) or not isinstance(ex.seed, (int, np.integer)) or ex.seed < 0:
        raise FlightPlanError(f"flight plan: excitation.seed must be a non-negative integer, got {ex.seed!r}")
    if plan.mode_hint not in MODE_HINTS:
        raise FlightPlanError(f"flight plan: mode_hint {plan.mode_hint!r} is not one of {', '.join(MODE_HINTS)}")
    if not isinstance(plan.predicted, dict):
        raise FlightPlanError("flight plan: predicted must be a dict of effect -> {strength_min, parameters}")


# ------------------------------------------------------------------------------
# Flying it
# ------------------------------------------------------------------------------

class PlanPilot:
    """The virtual pilot flying a :class:`DesignedFlight`: one :meth:`step` per 50 Hz tracker reading.

    Parameters
    ----------
    plan : DesignedFlight
    design : control.design.PilotDesign
        The pilot's gains (:func:`pilot_design_for` gives the ones :func:`fly_plan` uses).
    """

    def __init__(self, plan: DesignedFlight, design):
        self.plan = plan
        ex = plan.excitation
        rng = np.random.default_rng(int(ex.seed) + SEED_OFFSET)
        self.pilot = VirtualPilot(design, PilotFlightPlan(hover_height_m=plan.takeoff_height_m,
                                                          accel_m_s2=ACCEL_M_S2))
        designs = {ax: design_multisine(ex.period_s, rng, f_min_hz=ex.f_min_hz, f_max_hz=ex.f_max_hz,
                                        n_trials=N_TRIALS) for ax in AXES}
        self.n_per = int(round(ex.period_s / FRAME_S))
        t_per = np.arange(self.n_per) * FRAME_S
        self.table = {ax: ex.amplitude_of(ax) * np.asarray(multisine(t_per, 1.0, designs[ax]), float)
                      for ax in AXES}
        self.excited = ex.active
        self.target = None
        self.tour_t = FIRST_LEG_S
        self.leg = 0             # legs started so far
        self.ground_z = None     # NED z of the take-off ground, from the first reading
        self.t0 = None
        self.k = 0

    def step(self, t_s: float, pos_ned_m, euler_rad) -> dict:
        """Take one tracker reading (LOCAL_POSITION_NED m, ATTITUDE rad, time s) and return the sticks."""
        pilot, plan = self.pilot, self.plan
        if self.ground_z is None:
            pilot.takeoff(plan.takeoff_height_m)
        s = pilot.step(t_s, pos_ned_m, euler_rad)
        if self.ground_z is None:
            self.ground_z = pilot.ground_z_m
            self.t0 = t_s
        tk = t_s - self.t0
        legs = plan.legs
        once_done = not plan.repeat_legs and self.leg >= len(legs)  # flown once: hold the last set point
        arrived = self.target is None or np.linalg.norm(np.asarray(pilot.setpoint_ned) - self.target) < ARRIVED_M
        if legs and tk >= self.tour_t and pilot.phase == "hold" and not once_done and arrived:
            g = legs[self.leg % len(legs)]
            self.target = np.array([g.north_m, g.east_m, self.ground_z - g.height_m])
            pilot.goto(g.north_m, g.east_m, self.ground_z - g.height_m, speed_m_s=g.speed_m_s)
            self.tour_t = tk + g.duration_s
            self.leg += 1
        if tk > plan.excitation.start_s and self.excited:
            pilot.set_offsets({ax: float(tab[self.k % self.n_per]) for ax, tab in self.table.items()})
        self.k += 1
        return s


@functools.lru_cache(maxsize=32)
def _cached_design(params):
    return design(hover_model(params))


def pilot_design_for(params):
    """The pilot's design for a true model: without the servo rate limits and bandwidths (the hover model has no
    states for them), as a pilot flies a helicopter whose servos he does not know. Cached by parameter values."""
    design_params = (params.with_values({"effects.servo_dynamics.enabled": False})
                     if params.effect_enabled("servo_dynamics") else params)
    return _cached_design(design_params)


def fly_plan(params, plan: DesignedFlight, seed: int = 0, fidelity: str = "averaged", duration_s: float | None = None,
             disturbance=None) -> dict:
    """Fly ``plan`` on the simulator closed loop (the pilot designed on the true model ``params``: a Params, a
    parameter file, or None for the shipped one).

    Returns a dict of arrays, one row per 50 Hz frame from arming: ``t_s``, ``sticks`` (n, 4: roll, pitch,
    collective, yaw, normalised), ``pos_I_m`` and ``euler_rad`` (the noisy tracker readings; yaw unwrapped),
    ``armed``, ``truth_state`` (the simulator's state), and ``ground_z_m`` (float: NED z of the take-off
    ground). ``seed`` seeds the tracker noise. ``duration_s`` flies another time than the plan's;
    ``disturbance(truth) -> (moment_B_Nm, force_B_N)``, applied each frame, is an effect outside the model
    library (for tests).
    """
    from sitl.params import Params, load_params
    from sitl.simulator import Simulator  # start-up time: numba

    p = params if isinstance(params, Params) else load_params(params)
    sim = Simulator(p, fidelity=fidelity, stand="free", seed=seed)
    fp = PlanPilot(plan, pilot_design_for(p))
    n = int(round((plan.duration_s if duration_s is None else duration_s) / FRAME_S))
    t = np.arange(n) * FRAME_S
    sticks = np.zeros((n, 4))
    pos = np.zeros((n, 3))
    eul = np.zeros((n, 3))
    armed = np.ones(n, bool)
    truth_state = np.zeros((n, sim.state.size))
    sim.armed = True
    for k in range(n):
        meas = sim.measure()
        pos[k] = meas.pos_I_m
        eul[k] = meas.euler_rad
        truth_state[k] = sim.state
        s = fp.step(meas.time_s, meas.pos_I_m, meas.euler_rad)
        sticks[k] = [s["roll"], s["pitch"], s["collective"], s["yaw"]]
        sim.set_sticks(**s)
        if disturbance is not None:
            mom, force = disturbance(sim.truth())
            sim.set_disturbance(mom, force)
        sim.step(FRAME_S)
    eul[:, 2] = np.unwrap(eul[:, 2])
    return {"t_s": t, "sticks": sticks, "pos_I_m": pos, "euler_rad": eul, "armed": armed,
            "truth_state": truth_state, "ground_z_m": fp.ground_z}


# ------------------------------------------------------------------------------
# In human terms
# ------------------------------------------------------------------------------

#: What each stick does in each mode a person may fly a plan in (docs/vehicle.md, "Flight modes").
_MODE_TEXT = {
    "ALT_HOLD": "roll/pitch stick = attitude (+-20 deg), collective stick = climb rate (+-1 m/s; 1475-1525 us holds "
                "the height), yaw stick = yaw rate",
    "POSITION": "roll/pitch stick = velocity (+-2 m/s; centred holds the position), collective stick = climb rate "
                "as ALT_HOLD, yaw stick = yaw rate",
    "STABILIZE": "roll/pitch stick = attitude (+-20 deg), collective stick = thrust (hover at about 40 %), yaw "
                 "stick = yaw rate",
    "GUIDED": "set points by SET_POSITION_TARGET_LOCAL_NED; the sticks are not read",
    "MANUAL": "sticks straight to the swashplate and tail rotor (unstable without a pilot)",
}
_AXIS_WORD = {"roll": "roll", "pitch": "pitch", "yaw": "yaw", "heave": "collective"}
#: Half the PWM range of a centred stick and the whole range of the collective, us per normalised unit.
_US_PER_UNIT = {"roll": 500.0, "pitch": 500.0, "yaw": 500.0, "heave": 1000.0}


def _leg_text(g: Leg) -> str:
    where = []
    if g.north_m:
        where.append(f"{abs(g.north_m):g} m {'north' if g.north_m > 0 else 'south'}")
    if g.east_m:
        where.append(f"{abs(g.east_m):g} m {'east' if g.east_m > 0 else 'west'}")
    place = " and ".join(where) + " of take-off" if where else "back over the take-off point"
    return f"{place} at {g.height_m:g} m height, at {g.speed_m_s:g} m/s; hold {g.duration_s:g} s"


def describe(plan: DesignedFlight) -> str:
    """The plan in human terms: what a person flying it through the onboard stabiliser's modes does.

    >>> print(describe(DesignedFlight(60.0, 1.0, excitation=Excitation({"heave": 0.08}, 0.5, 4.0))).splitlines()[0])
    ALT_HOLD at 1 m; collective multisine 0.5-4 Hz, +-8 % stick (+-80 us), 60 s
    """
    ex = plan.excitation
    axes = [ax for ax in AXES if ex.amplitude_of(ax) > 0.0]
    head = f"{plan.mode_hint} at {plan.takeoff_height_m:g} m"
    if axes:
        peaks = [f"+-{100 * ex.amplitude_of(ax):.3g} % stick (+-{_US_PER_UNIT[ax] * ex.amplitude_of(ax):.0f} us)"
                 for ax in axes]
        head += f"; {' + '.join(_AXIS_WORD[ax] for ax in axes)} multisine {ex.f_min_hz:g}-{ex.f_max_hz:g} Hz, "
        head += peaks[0] if len(axes) == 1 else ", ".join(f"{_AXIS_WORD[ax]} {pk}"
                                                           for ax, pk in zip(axes, peaks, strict=True))
    head += f", {plan.duration_s:g} s"
    if plan.legs:
        head += "; then legs: " + "; ".join(_leg_text(g) for g in plan.legs[:3]) + ("; ..." if len(plan.legs) > 3
                                                                                     else "")
    lines = [head, ""]
    if plan.purpose or plan.effects:
        lines.append(f"Purpose: {plan.purpose or 'reveal ' + ', '.join(plan.effects)}"
                     + (f" (effects: {', '.join(plan.effects)})" if plan.effects else ""))
    lines.append(f"Mode: {plan.mode_hint}: {_MODE_TEXT[plan.mode_hint]}.")
    lines.append(f"1. Arm and take off to {plan.takeoff_height_m:g} m skid height over the take-off point; hold it.")
    step = 2
    if axes:
        lines.append(f"{step}. From {ex.start_s:g} s after arming, keep adding the stick sweep to what holds the "
                     f"helicopter: a multisine of the harmonics of {1.0 / ex.period_s:.3g} Hz between "
                     f"{ex.f_min_hz:g} and {ex.f_max_hz:g} Hz, repeating every {ex.period_s:g} s (seed {ex.seed}; "
                     "`heli-sitl simulate --flight-plan` flies the exact signal), peaks of:")
        for ax in axes:
            a = ex.amplitude_of(ax)
            lines.append(f"   - {_AXIS_WORD[ax]}: +-{100 * a:.3g} % stick, +-{_US_PER_UNIT[ax] * a:.0f} us PWM")
        if plan.mode_hint in ("ALT_HOLD", "POSITION"):
            lines.append(f"   In {plan.mode_hint} the stabiliser ignores sticks within +-25 us of centre and the "
                         "collective commands a climb rate: sweeps smaller than that reach the rotor only in "
                         "STABILIZE (or from a transmitter's mixer, or `heli-sitl scenario flight-plan`).")
        step += 1
    if plan.legs:
        again = ("then start again from the first, until the end" if plan.repeat_legs
                 else "then hold the last set point until the end")
        lines.append(f"{step}. From {FIRST_LEG_S:g} s after arming (once at the height), fly the legs (heights "
                     "are skid heights above the take-off ground; move at the speed given, brisk starts and stops), "
                     f"{again}:")
        for i, g in enumerate(plan.legs):
            lines.append(f"   {chr(ord('a') + i) if i < 26 else i + 1}. {_leg_text(g)}")
        step += 1
    lines.append(f"{step}. At {plan.duration_s:g} s from arming the flight is over: land.")
    if plan.predicted:
        lines.append("")
        lines.append("Predicted (smallest strength this flight reveals, from the excitation report):")
        for eff, pr in plan.predicted.items():
            s_min = pr.get("strength_min")
            params = pr.get("parameters") or {}
            par = ", ".join(f"{k} = {v:.3g}" if isinstance(v, (int, float)) else f"{k} = {v}"
                            for k, v in params.items())
            lines.append(f"   - {eff}: strength_min {s_min:.3g}" if isinstance(s_min, (int, float))
                         else f"   - {eff}: strength_min {s_min}")
            if par:
                lines[-1] += f" ({par})"
    return "\n".join(lines) + "\n"
