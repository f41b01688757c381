"""Manoeuvres and the virtual pilot in the headless simulator (identification data, fast).

:func:`input_provider` builds the ``input_provider`` hook of
:func:`mavlink_bridge.headless.simulate`: called once per 50 Hz frame with the
vehicle's :class:`~mavlink_bridge.vehicle.Telemetry`, it hands the pilot only
``telemetry.measurement`` (the tracker reading, as ATTITUDE / LOCAL_POSITION_NED
carry it) and returns PWM per channel. :func:`simulate` wires it to the
headless vehicle, so the tlog is the one a live flight writes.

Pilots
------
- ``hover`` in free flight: :class:`~scenarios.pilot.VirtualPilot` takes off to
  1 m, holds, flies the manoeuvre on top of its sticks, and lands.
- ``hover`` on a stand: :class:`~scenarios.pilot.StandPilot` holds the stand's axis.
- ``none``: open loop, the trim sticks of the stand (or of hover) plus the
  manoeuvre; on a stand that is the paper's open-loop session, in free flight
  the helicopter will drift (it is unstable).
- ``--flight-plan FILE``: :class:`PlanProvider` flies a designed flight
  (:mod:`control.flightplan`: set-point legs and multisine offsets).
"""

from __future__ import annotations

import os

import numpy as np

from scenarios import maneuvers as mv
from sitl.errors import HeliSitlError

PILOTS = ("hover", "none")
TAKEOFF_AT_S = 0.6
#: Time between reaching the hover and the start of the manoeuvre (s).
SETTLE_S = 3.0
#: Time after the manoeuvre before landing (s).
AFTER_S = 3.0
#: Stand pilot: spool-up and settling before the manoeuvre (s).
STAND_LEAD_S = 4.0


class PilotProvider:
    """Callable ``(Telemetry) -> {channel: us}`` flying a pilot and a manoeuvre.

    Parameters
    ----------
    params : sitl.params.Params
        Model parameters (for the design and the stick-to-PWM mapping).
    pilot : {"hover", "none"}
    maneuver : str, optional
        ``NAME[:axis]`` (see :func:`scenarios.maneuvers.make`); default axis: the
        stand's, else roll.
    stand : str
    seed : int
        Seeds the multisine phases.
    amplitude, maneuver_duration_s : float, optional
        Override the manoeuvre defaults.
    """

    def __init__(self, params, *, pilot: str = "hover", maneuver: str | None = None, stand: str = "free",
                 seed: int = 0, amplitude: float | None = None, maneuver_duration_s: float | None = None):
        from scenarios import pilot as pl  # start-up time: the pilots' kernels import numba (heli-sitl --help)
        from sitl.sticks import sticks_to_pwm

        if pilot not in PILOTS:
            raise HeliSitlError(f"unknown pilot {pilot!r}; choose from {', '.join(PILOTS)}")
        self.params = params
        self.pilot_kind = pilot
        self.stand = stand
        self._pwm = lambda s: sticks_to_pwm(s, params)
        self.spec = None
        if maneuver:
            name, axis = mv.parse_spec(maneuver, default_axis=stand if stand != "free" else "roll")
            self.spec = (name, axis)
        self.rng = np.random.default_rng(seed)
        self.amplitude = amplitude
        self.maneuver_duration_s = maneuver_duration_s
        self.excitation = None
        self.t_landing = None
        if pilot == "hover" and stand == "free":
            self.pilot = pl.VirtualPilot(pl.design(pl.hover_model(params), pl.Weights.from_params(params)))
            self._trim = None
        elif pilot == "hover":
            self.pilot = pl.StandPilot(pl.design_axis(pl.stand_model(params, stand), stand,
                                                      weights=pl.Weights.from_params(params)))
            self._trim = None
        else:
            from sitl.trim import trim_hover  # start-up time: numba, scipy

            self.pilot = None
            self._trim = trim_hover(params, stand=stand).sticks
        self.phase = "ground"

    def _start_excitation(self, t0: float) -> None:
        if self.spec is None or self.excitation is not None:
            return
        name, axis = self.spec
        self.excitation = mv.make(f"{name}:{axis}", amplitude=self.amplitude, duration_s=self.maneuver_duration_s,
                                  start_s=t0, rng=self.rng)

    @property
    def planned_end_s(self) -> float | None:
        """Simulation time at which the flight plan is over (None until the manoeuvre is scheduled)."""
        if self.spec is None:
            return None
        name, _ = self.spec
        dur = self.maneuver_duration_s or mv.DEFAULT_DURATION_S[name]
        return dur

    def __call__(self, tel) -> dict:
        t = float(tel.time_s)
        meas = tel.measurement
        if self.pilot is None:
            self._start_excitation(1.0)
            off = self.excitation(t) if self.excitation else {}
            s = dict(self._trim)
            for axis, v in off.items():
                s["collective" if axis == "heave" else axis] += v
            return self._pwm(s)
        if self.stand != "free":  # the stand pilot (scenarios.pilot.StandPilot)
            if not self.pilot.active and t >= TAKEOFF_AT_S:
                self.pilot.start()
                self._start_excitation(t + STAND_LEAD_S)
            self.pilot.set_offsets(self.excitation(t) if self.excitation else None)
            return self._pwm(self.pilot.step(t, meas.pos_I_m, meas.euler_rad))
        p = self.pilot
        if p.phase == "ground" and t >= TAKEOFF_AT_S and self.phase == "ground":
            p.takeoff(1.0)
            self.phase = "flying"
        if p.phase == "hold" and self.excitation is None and self.spec is not None:
            self._start_excitation(t + SETTLE_S)
        if self.excitation is not None:
            p.set_offsets(self.excitation(t))
            if t >= self.excitation.end_s + AFTER_S and p.phase == "hold":
                p.set_offsets(None)
                p.land()
        return self._pwm(p.step(t, meas.pos_I_m, meas.euler_rad))


def default_duration_s(maneuver: str | None, pilot: str, stand: str) -> float:
    """A duration that covers take-off, the manoeuvre and the landing."""
    dur = 0.0
    if maneuver:
        name, _ = mv.parse_spec(maneuver)
        dur = mv.DEFAULT_DURATION_S[name]
    if pilot == "hover" and stand == "free":
        return TAKEOFF_AT_S + 5.0 + SETTLE_S + dur + AFTER_S + 9.0
    if pilot == "hover":
        return TAKEOFF_AT_S + STAND_LEAD_S + dur + 1.0
    return 1.0 + dur + 1.0


def simulate(params=None, *, maneuver: str | None = None, pilot: str = "hover", duration_s: float | None = None,
             stand: str = "free", seed: int = 0, tlog=None, amplitude: float | None = None,
             maneuver_duration_s: float | None = None, **kwargs) -> dict:
    """Fly a manoeuvre with a pilot in :func:`mavlink_bridge.headless.simulate` and write its tlog.

    Returns the headless summary plus ``maneuver``, ``pilot`` and ``final_phase``.
    """
    from mavlink_bridge.headless import simulate as _simulate  # start-up time: pymavlink
    from sitl.params import Params, load_params

    if params is None or not isinstance(params, Params):
        params = load_params(params)
    provider = PilotProvider(params, pilot=pilot, maneuver=maneuver, stand=stand, seed=seed, amplitude=amplitude,
                             maneuver_duration_s=maneuver_duration_s)
    if duration_s is None:
        duration_s = default_duration_s(maneuver, pilot, stand)
        if maneuver_duration_s is not None and maneuver:
            name, _ = mv.parse_spec(maneuver)
            duration_s += maneuver_duration_s - mv.DEFAULT_DURATION_S[name]
    out = _simulate(params, None, tlog=tlog, stand=stand, seed=seed, duration_s=duration_s,
                    input_provider=provider, **kwargs)
    out.update(maneuver=maneuver, pilot=pilot,
               final_phase=getattr(provider.pilot, "phase", None) if provider.pilot is not None else None)
    return out


class PlanProvider:
    """Callable ``(Telemetry) -> {channel: us}`` flying a designed flight (:mod:`control.flightplan`).

    The pilot (:class:`control.flightplan.PlanPilot`, designed on ``params`` without the servo dynamics, as
    :func:`control.flightplan.fly_plan` does) takes off at the first frame, flies the legs and adds the multisine;
    the flight ends airborne at the plan's duration, as the discrepancy workflow's synthetic flights do.
    """

    def __init__(self, params, plan):
        from control.flightplan import PlanPilot, pilot_design_for  # start-up time: numba
        from sitl.sticks import sticks_to_pwm

        self.plan = plan
        self.plan_pilot = PlanPilot(plan, pilot_design_for(params))
        self.pilot = self.plan_pilot.pilot
        self._pwm = lambda s: sticks_to_pwm(s, params)

    def __call__(self, tel) -> dict:
        m = tel.measurement
        return self._pwm(self.plan_pilot.step(m.time_s, m.pos_I_m, m.euler_rad))


def add_simulate_arguments(parser) -> None:
    """The arguments ``heli-sitl simulate`` gains from this package (for mavlink_bridge.cli to call)."""
    parser.add_argument("--flight-plan", metavar="FILE",
                        help="fly a designed flight (JSON, e.g. from 'heli-sitl discrepancy LOG --propose-flight'); "
                             "default duration: the plan's")
    parser.add_argument("--maneuver", metavar="NAME[:AXIS]",
                        help=f"excitation: {', '.join(mv.NAMES)}, axis roll|pitch|yaw|heave (e.g. 3211:yaw)")
    parser.add_argument("--pilot", choices=PILOTS, default=None,
                        help="hover: the virtual pilot flies (takes off, holds, lands; holds the stand's axis); "
                             "none: open loop about trim")
    parser.add_argument("--amplitude", type=float, metavar="STICK", help="manoeuvre peak, normalised stick units")


def provider_from_args(args, params):
    """``(input_provider or None, default duration s or None)`` from parsed simulate arguments.

    ``args`` carries ``maneuver``, ``pilot``, ``amplitude`` (from :func:`add_simulate_arguments`),
    ``stand`` and ``seed``. No manoeuvre and no pilot: ``(None, None)``.
    """
    maneuver = getattr(args, "maneuver", None)
    pilot = getattr(args, "pilot", None)
    plan_path = getattr(args, "flight_plan", None)
    if plan_path:
        from control.flightplan import DesignedFlight

        clash = [opt for opt, v in (("--maneuver", maneuver), ("--pilot", pilot),
                                    ("--amplitude", getattr(args, "amplitude", None)),
                                    ("--inputs", getattr(args, "inputs", None))) if v]
        if clash:
            raise HeliSitlError(f"--flight-plan flies its own pilot and excitation: drop {', '.join(clash)}")
        if (getattr(args, "stand", "free") or "free") != "free":
            raise HeliSitlError("--flight-plan is a free flight: drop --stand")
        tlog = getattr(args, "tlog", None)
        if tlog and os.path.abspath(tlog) == os.path.abspath(plan_path):
            raise HeliSitlError(f"--tlog {tlog} would overwrite the flight plan")
        plan = DesignedFlight.load(plan_path)
        return PlanProvider(params, plan), plan.duration_s
    if not maneuver and not pilot:
        return None, None
    pilot = pilot or "hover"
    stand = getattr(args, "stand", "free") or "free"
    provider = PilotProvider(params, pilot=pilot, maneuver=maneuver, stand=stand, seed=int(getattr(args, "seed", 0)),
                             amplitude=getattr(args, "amplitude", None))
    return provider, default_duration_s(maneuver, pilot, stand)
