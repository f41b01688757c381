"""The scenario Mission API: what a scenario author writes against.

A scenario is a :class:`Mission`: a few class attributes (name, stand, time limit, input
message) and hooks that the frame loop calls. The loop that calls them is either the live
one, :class:`scenarios.runner.Flight` (the vehicle process in lockstep, through MAVSDK), or
the headless one of :func:`campaign.flight.fly_mission` (the same vehicle in-process); a
mission cannot tell them apart and needs no MAVLink or MAVSDK of its own.

Hooks, in the order they are called
-----------------------------------
- :meth:`Mission.on_start` ``(io)``: once, after the link is up and before the first frame;
  requests made here (``io.arm()``, ``io.set_param(...)``) run before the first frame.
- :meth:`Mission.on_frame` ``(t_s, pos_ned_m, euler_rad, io)``: every 20 ms frame, with the
  tracker reading (LOCAL_POSITION_NED and ATTITUDE of one ``time_boot_ms``: noisy, as a pilot
  sees it). Return the normalised sticks to send (``{"roll", "pitch", "yaw"}`` in -1..1,
  ``"collective"`` in 0..1), or None to send none. The sticks go out at once and act over the
  next frame; the loop maps them to PWM with :mod:`sitl.sticks`, the one stick mapping.
- :meth:`Mission.on_truth` ``(truth)``: each SIM_STATE, the vehicle's noise-free :class:`Truth`,
  for judging only (never for flying).
- :meth:`Mission.on_action_done` ``(kind, error)``: after each request of :class:`MissionIO`
  (``"arm"``, ``"disarm"``, ``"param"``) with None or the reason it failed; the default fails
  the mission on an error.
- :meth:`Mission.result` ``()``: at the end, ``{"passed": bool, "metrics": {...}, "reasons": [...]}``.

Set ``self.finished = True`` to end the flight, or call :meth:`Mission.fail` with a reason.
Time is only the vehicle's ``time_boot_ms`` (``t_s``): a mission with a given seed flies the
same at any speedup. :attr:`Mission.statustext` collects the vehicle's STATUSTEXT lines
``(t_s, text)``, :attr:`Mission.armed` and :attr:`Mission.landed_state` follow HEARTBEAT and
EXTENDED_SYS_STATE.

Example: a new scenario
-----------------------
Take off to 1 m with the virtual pilot, climb 1 m, hold, land and disarm; pass if the true
height held 2 m within 0.2 m (``tests/scenarios/test_mission_api.py`` flies this very code)::

    from scenarios import pilot as pl
    from scenarios.mission import Mission
    from sitl.params import load_params


    class Climb(Mission):
        name = "climb"
        description = "take off to 1 m, climb 1 m, hold within 0.2 m (truth), land and disarm"
        max_sim_s = 60.0
        rates = {"HIGHRES_IMU": 0}     # streams the vehicle need not send for this flight

        def __init__(self, seed=0, params_path=None):
            super().__init__(seed=seed, params=load_params(params_path))
            self.pilot = pl.VirtualPilot(pl.design(pl.hover_model(self.params)))
            self.t_climb = self.t_land = None
            self.arm_ok = self.disarming = False
            self.z0 = None
            self.heights = []          # (t, true height above the start)

        def on_start(self, io):
            io.arm()

        def on_frame(self, t_s, pos_ned_m, euler_rad, io):
            p = self.pilot
            if p.phase == "ground" and self.arm_ok and t_s >= 0.5:
                p.takeoff(1.0)
            if p.phase == "hold" and self.t_climb is None:
                self.t_climb = t_s
                north, east, down = p.setpoint_ned
                p.goto(north, east, down - 1.0)          # NED: up is -z
            if self.t_climb is not None and self.t_land is None and t_s >= self.t_climb + 8.0:
                self.t_land = t_s
                p.land()
            if p.phase == "landed" and not self.disarming:
                self.disarming = True
                io.disarm()
            return p.step(t_s, pos_ned_m, euler_rad)

        def on_truth(self, truth):
            if self.z0 is None:
                self.z0 = truth.pos_ned_m[2]
            self.heights.append((truth.t_s, self.z0 - truth.pos_ned_m[2]))

        def on_action_done(self, kind, error):
            super().on_action_done(kind, error)      # an error fails the mission
            if kind == "arm" and not error:
                self.arm_ok = True
            if kind == "disarm" and not error:
                self.finished = True

        def result(self):
            reasons = [self.failure] if self.failure else []
            held = [] if self.t_climb is None else [
                abs(h - 2.0) for t, h in self.heights if self.t_climb + 5.0 <= t < self.t_climb + 8.0]
            if not held:
                reasons.append("never held the climbed height")
            elif max(held) > 0.2:
                reasons.append(f"height error {max(held):.2f} m > 0.2 m")
            return {"passed": not reasons, "reasons": reasons,
                    "metrics": {"max_height_error_m": max(held) if held else None}}

Fly it live (the vehicle process and MAVSDK, :func:`scenarios.runner.run_mission`) or headless
(:func:`campaign.flight.fly_mission`, the same vehicle in-process, no sockets)::

    from scenarios.runner import run_mission
    print(run_mission(Climb(seed=0), speedup=None, tlog="climb.tlog"))

    from campaign.flight import fly_mission
    print(fly_mission(Climb(seed=0), load_params()))

To list it in ``heli-sitl scenario``, put the class in :mod:`scenarios.library` and add
``_single(Climb)`` to its ``SCENARIOS`` (``_single`` passes ``seed`` and ``params_path``, and
``--input manual`` sets :attr:`Mission.input`); its test goes in ``tests/scenarios/``.
docs/scenarios.md, "Writing a scenario", says the same with the conventions of the library.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ARM_AT_S", "BAD_EVENTS", "Mission", "MissionIO", "Truth", "bad_events"]

#: Simulated time (s) at which the library's missions ask the vehicle to arm.
ARM_AT_S = 0.2
#: Words of a vehicle STATUSTEXT that fail a flight (hard landing, non-finite state, a blown-up integration, a
#: reset), matched in lower case.
BAD_EVENTS = ("hard landing", "non-finite", "blow", "reset")


def bad_events(texts) -> list[str]:
    """``"t=1.23s text"`` of each ``(t_s, text)`` STATUSTEXT that names one of :data:`BAD_EVENTS`."""
    return [f"t={t:.2f}s {s}" for t, s in texts if any(b in s.lower() for b in BAD_EVENTS)]


@dataclass
class Truth:
    """Noise-free state from SIM_STATE (NED position from its lat/lon/alt about home)."""

    t_s: float
    pos_ned_m: np.ndarray
    euler_rad: np.ndarray
    vel_ned_m_s: np.ndarray


@dataclass
class MissionIO:
    """What a mission may do besides returning sticks: requests that run between frames.

    ``flight`` is the frame loop's flight: anything with a ``pending_actions`` list (the queue of
    ``(kind, args)`` requests the loop runs between two frames, at a fixed simulation time)
    and a ``sending`` flag (:class:`scenarios.runner.Flight`, or the headless loop's).
    Each request's outcome comes back through :meth:`Mission.on_action_done`.
    """

    flight: object

    def arm(self) -> None:
        self.flight.pending_actions.append(("arm", ()))

    def disarm(self) -> None:
        self.flight.pending_actions.append(("disarm", ()))

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET of one vehicle parameter by its MAVLink name (``heli-sitl run --help`` lists them)."""
        self.flight.pending_actions.append(("param", (name, value)))

    def stop_sending(self, stop: bool = True) -> None:
        """Stop (or resume) sending sticks, as a pilot losing the link would."""
        self.flight.sending = not stop


class Mission:
    """Base of scenarios: override :meth:`on_frame` and :meth:`result` (the module docs have an example).

    Attributes
    ----------
    name, description : str
    stand : str
        Stand the vehicle is started on (``free``, ``roll``, ``pitch``, ``yaw``, ``heave``).
    max_sim_s : float
        The scenario fails if it has not finished by this simulation time.
    input : {"rc", "manual"}
        RC_CHANNELS_OVERRIDE through MavlinkDirect, or MANUAL_CONTROL through ManualControl.
    rates : dict
        Message rates (Hz) the started vehicle is given (``--rate``), on top of its defaults.
    seed : int
        The vehicle's seed (tracker noise) and the mission's own, for seeded manoeuvres.
    params : sitl.params.Params or None
        The model the mission plans with; the live loop takes its stick channel map from it
        (None: the shipped parameters).
    """

    name = "mission"
    description = ""
    stand = "free"
    max_sim_s = 120.0
    input = "rc"
    rates: dict = {}

    def __init__(self, seed: int = 0, params=None):
        self.seed = int(seed)
        self.params = params
        self.finished = False
        self.truth: Truth | None = None
        self.statustext: list[tuple[float, str]] = []
        self.landed_state = None
        self.armed = None
        self.failure: str | None = None

    # hooks
    def on_start(self, io: MissionIO) -> None:
        """Before the first frame (after the link is up)."""

    def on_frame(self, t_s: float, pos_ned_m: np.ndarray, euler_rad: np.ndarray, io: MissionIO) -> dict | None:
        """One reading; return sticks (normalised) to send, or None for none."""
        return None

    def on_truth(self, truth: Truth) -> None:
        """Each SIM_STATE (noise-free truth, for judging only: never for flying)."""

    def on_action_done(self, kind: str, error: str | None) -> None:
        """A request of :class:`MissionIO` is done (``error`` None) or failed (the reason): by default, fail."""
        if error:
            self.fail(error)

    def fail(self, reason: str) -> None:
        """End the flight as failed; the first reason is kept."""
        if self.failure is None:
            self.failure = reason
        self.finished = True

    def result(self) -> dict:
        """``{"passed": bool, "metrics": {...}, "reasons": [...]}``."""
        return {"passed": self.failure is None, "metrics": {}, "reasons": [self.failure] if self.failure else []}
