"""Synthetic flights for the discrepancy workflow: the simulator flown closed loop.

The virtual pilot of :mod:`scenarios.pilot` (LQG, designed on the *true* model, as a
human pilot adapts to the helicopter he flies) holds a set point that tours a
pattern chosen so that every effect of the library is observable
(``docs/discrepancy.md``, "Excitation"):

* height steps between 0.25 m and 1.2 m skid height (ground effect, heave);
* forward/backward and sideways legs at up to 3 m/s (fuselage drag, translational
  coupling);
* multisine stick offsets on all four axes, 0.1-8 Hz (servo lag, collective
  compliance, the rotor and yaw dynamics), from :mod:`scenarios.maneuvers`.

Only the tracker readings (noisy, 50 Hz) and the sticks are kept, as a tlog would.
"""

from __future__ import annotations

from control.flightplan import (
    AXES,
    DURATION_MAX_S,
    DesignedFlight,
    Excitation,
    Leg,
    PlanPilot,
    fly_plan,
    pilot_design_for,
)
from sitl.params import load_params
from sitl.sticks import sticks_to_pwm
from sysid.discrepancy.data import FlightData

#: The set-point tour: (duration s, north m, east m, skid height m, speed m/s).
TOUR = (
    (3.0, 0.0, 0.0, 0.6, 0.6),
    (3.0, 4.0, 0.0, 0.6, 1.2),
    (3.0, 4.0, 0.0, 0.35, 0.6),
    (3.0, 0.0, 0.0, 0.35, 1.2),
    (3.0, 0.0, 3.0, 1.2, 1.2),
    (3.0, 0.0, 0.0, 0.4, 1.2),
    (3.0, -3.0, 0.0, 0.9, 1.2),
    (3.0, 0.0, -3.0, 0.4, 1.2),
    (3.0, 0.0, 0.0, 0.8, 1.2),
)


#: A tour for drag: long straight legs at higher speed (the pilot ramps its set point).
FAST_TOUR = (
    (2.0, 25.0, 0.0, 0.8, 5.0),
    (2.0, 0.0, 0.0, 0.8, 5.0),
    (2.0, 0.0, 15.0, 0.8, 4.0),
    (2.0, 0.0, 0.0, 0.8, 4.0),
    (2.0, 0.0, 0.0, 2.5, 1.5),
    (2.0, 0.0, 0.0, 0.6, 1.5),
    (2.0, -20.0, 0.0, 0.8, 5.0),
    (2.0, 0.0, 0.0, 0.8, 5.0),
    (2.0, 0.0, -15.0, 0.8, 4.0),
    (2.0, 0.0, 0.0, 0.8, 4.0),
)
#: A plain hover: the set point stays over the take-off point at 0.6 m skid height (multisine sticks only).
HOLD = ((3.0, 0.0, 0.0, 0.6, 0.6),)
TOURS = {"hover": TOUR, "fast": FAST_TOUR, "hold": HOLD}


def designed_flight(seed: int = 0, excitation: float = 1.0, takeoff_height_m: float = 0.6, tour: str = "hover",
                    axis_scale=(), f_max_hz: float = 8.0, duration_s: float = DURATION_MAX_S) -> DesignedFlight:
    """The flight of :func:`fly` as a :class:`control.flightplan.DesignedFlight` (the arguments are :func:`fly`'s).

    The fast tour flies once, then holds; the others repeat. Each axis's peak is
    ``excitation * axis_scale * DEFAULT_AMPLITUDE``, its phases seeded by ``seed``.
    """
    from scenarios.maneuvers import DEFAULT_AMPLITUDE

    scale = dict(axis_scale)
    amplitude = {ax: excitation * scale.get(ax, 1.0) * DEFAULT_AMPLITUDE[ax] for ax in AXES}
    return DesignedFlight(duration_s, takeoff_height_m, tuple(Leg(*row) for row in TOURS[tour]),
                          repeat_legs=tour != "fast", excitation=Excitation(amplitude, f_max_hz=f_max_hz, seed=seed),
                          purpose=f"the discrepancy workflow's {tour} tour")


class FlightPilot:
    """The virtual pilot, the set-point tour and the multisine offsets, one :meth:`step` per frame.

    A thin user of :class:`control.flightplan.PlanPilot` flying :func:`designed_flight`; the pilot is designed
    on the true model without its servo dynamics (:func:`control.flightplan.pilot_design_for`).
    """

    def __init__(self, params, seed: int = 0, excitation: float = 1.0, takeoff_height_m: float = 0.6,
                 tour: str = "hover", axis_scale=(), f_max_hz: float = 8.0):
        self.plan = designed_flight(seed, excitation, takeoff_height_m, tour, axis_scale, f_max_hz)
        self.plan_pilot = PlanPilot(self.plan, pilot_design_for(params))
        self.pilot = self.plan_pilot.pilot
        self.excitation = excitation
        self.takeoff_height_m = takeoff_height_m

    @property
    def ground_z(self):
        """NED z of the take-off ground (None before the first reading)."""
        return self.plan_pilot.ground_z

    def step(self, t_s, pos_ned_m, euler_rad) -> dict:
        return self.plan_pilot.step(t_s, pos_ned_m, euler_rad)


def fly(params=None, duration_s: float = 60.0, seed: int = 0, excitation: float = 1.0,
        disturbance=None, takeoff_height_m: float = 0.6, tour: str = "hover", axis_scale=(),
        f_max_hz: float = 8.0) -> FlightData:
    """Fly the true model ``params`` closed loop and log the tracker readings and sticks.

    Parameters
    ----------
    params : Params, optional
        True model (default: the shipped file).
    duration_s : float
        Flight time from arming, s.
    seed : int
        Seeds the tracker noise and the multisine phases.
    excitation : float
        Scale of the multisine stick offsets (1: the manoeuvre module's default
        amplitudes; 0: set-point tour only).
    disturbance : callable, optional
        ``disturbance(truth) -> (moment_B_Nm, force_B_N)``, applied each frame
        (an effect outside the model library, for tests).
    tour : {"hover", "fast", "hold"}
        Set-point tour: :data:`TOUR` (heights, short legs), :data:`FAST_TOUR`
        (long legs at up to 5 m/s, for the fuselage drag) or :data:`HOLD` (a plain hover).
    axis_scale : sequence of (axis, factor), optional
        Extra scale of one axis's multisine ("roll", "pitch", "yaw", "heave"), on top of ``excitation``.
    f_max_hz : float
        Top of the multisine band (the default 8 Hz; servo bandwidths need content above their own).
    """
    plan = designed_flight(seed, excitation, takeoff_height_m, tour, axis_scale, f_max_hz)
    f = fly_plan(params, plan, seed=seed, duration_s=duration_s, disturbance=disturbance)
    return FlightData(f["t_s"], f["sticks"], f["pos_I_m"], f["euler_rad"], f["armed"],
                      meta={"source": "experiments.discrepancy_flights.fly", "seed": seed, "duration_s": duration_s,
                            "truth_pos_I_m": f["truth_state"][:, :3].copy(), "truth_state": f["truth_state"],
                            "ground_z_m": f["ground_z_m"]})


def fly_tlog(path, params=None, duration_s: float = 30.0, seed: int = 0, excitation: float = 1.0) -> dict:
    """The same flight through the headless vehicle (``heli-sitl simulate``), written as a tlog."""
    from mavlink_bridge.headless import simulate  # start-up time: pymavlink

    p = params if params is not None else load_params()
    fp = FlightPilot(p, seed, excitation)

    def provider(tel):
        m = tel.measurement
        s = fp.step(m.time_s, m.pos_I_m, m.euler_rad)
        return sticks_to_pwm(s, p)

    return simulate(p, None, tlog=str(path), seed=seed, duration_s=duration_s, input_provider=provider)
