"""The ``flight-plan`` scenario: a designed flight (:mod:`control.flightplan`) flown against the live vehicle.

``heli-sitl scenario flight-plan --plan FILE`` flies the plan as every scenario of
:mod:`scenarios.library` flies: through MAVSDK, the virtual pilot sending the sticks
(RC_CHANNELS_OVERRIDE, or MANUAL_CONTROL with ``--input manual``) from the tracker
readings. The pilot is :class:`control.flightplan.PlanPilot`: the plan's legs are its
set points and the multisine its stick offsets, so the vehicle receives the sticks
that :func:`control.flightplan.fly_plan` computes in the simulator, and the tlog is one
``heli-sitl discrepancy`` reads. The plan starts when the arming is acknowledged; at
its ``duration_s`` the pilot lands and disarms.

Judged on SIM_STATE (the truth): pass if every leg was started (at least once), the
helicopter stayed within :data:`MAX_SETPOINT_ERROR_M` of the pilot's set point and
:data:`MAX_TILT_DEG` of level, and it landed and disarmed without a bad event.
"""

from __future__ import annotations

import math

import numpy as np

from control.flightplan import DesignedFlight, PlanPilot, pilot_design_for
from scenarios.mission import ARM_AT_S, Mission, MissionIO, Truth, bad_events
from scenarios.runner import run_mission
from sitl.errors import HeliSitlError
from sitl.params import load_params

NAME = "flight-plan"
DESCRIPTION = ("a designed flight (--plan FILE, from 'heli-sitl discrepancy --propose-flight'): take off, fly its "
               "set-point legs with its multisine stick offsets, land; pass if every leg was flown and the truth "
               "stayed within 1.5 m of the set point and 45 deg of level")
#: Judged limits (truth): distance from the pilot's set point, m, and tilt, deg.
MAX_SETPOINT_ERROR_M = 1.5
MAX_TILT_DEG = 45.0
#: Time allowed after the plan for the landing (at the pilot's 0.3 m/s) and the disarm, s.
LANDING_MARGIN_S = 15.0


class FlightPlanMission(Mission):
    """Fly a :class:`~control.flightplan.DesignedFlight` with :class:`~control.flightplan.PlanPilot`, land, disarm."""

    name = NAME
    description = DESCRIPTION
    rates = {"HIGHRES_IMU": 0, "DEBUG_FLOAT_ARRAY": 0, "GLOBAL_POSITION_INT": 0, "ATTITUDE_QUATERNION": 0}

    def __init__(self, plan: DesignedFlight, seed: int = 0, params_path: str | None = None):
        params = load_params(params_path) if params_path else load_params()
        super().__init__(seed=seed, params=params)
        self.plan = plan
        self.plan_pilot = PlanPilot(plan, pilot_design_for(params))
        self.max_sim_s = ARM_AT_S + plan.duration_s + plan.takeoff_height_m / 0.3 + LANDING_MARGIN_S + max(
            (g.height_m for g in plan.legs), default=0.0) / 0.3
        self._arm_requested = self._arm_ok = self._disarm_requested = False
        self.t_start = self.t_land = self.t_landed = None
        self.samples = []           # (t, |truth - set point| m, tilt deg)

    def on_frame(self, t: float, pos, eul, io: MissionIO):
        if not self._arm_requested and t >= ARM_AT_S:
            self._arm_requested = True
            io.arm()
        if not self._arm_ok:
            return {"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0}
        if self.t_start is None:
            self.t_start = t
        pilot = self.plan_pilot.pilot
        if self.t_land is None and t - self.t_start >= self.plan.duration_s:
            self.t_land = t
            pilot.set_offsets(None)
            pilot.land()
        sticks = self.plan_pilot.step(t, pos, eul)
        if pilot.phase == "landed" and self.t_landed is None:
            self.t_landed = t
        if self.t_landed is not None and not self._disarm_requested and t >= self.t_landed + 0.5:
            self._disarm_requested = True
            io.disarm()
        return sticks

    def on_action_done(self, kind, error):
        if error:
            self.fail(error)
        elif kind == "arm":
            self._arm_ok = True
        elif kind == "disarm":
            self.finished = True

    def on_truth(self, tr: Truth):
        sp = self.plan_pilot.pilot.setpoint_ned
        if sp is None or self.t_start is None or self.t_land is not None:
            return
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(tr.euler_rad[0]) * math.cos(tr.euler_rad[1])))))
        self.samples.append((tr.t_s, float(np.linalg.norm(tr.pos_ned_m - sp)), tilt))

    def result(self) -> dict:
        reasons = []
        if self.failure:
            reasons.append(self.failure)
        reasons += [f"event: {s}" for s in bad_events(self.statustext)]
        legs = len(self.plan.legs)
        flown = self.plan_pilot.leg
        metrics = {"legs": legs, "legs_started": flown, "plan_s": self.plan.duration_s}
        if self.t_start is None:
            reasons.append("the vehicle was never armed: the plan did not start")
        if legs and flown < legs:
            reasons.append(f"only {flown} of the plan's {legs} legs were started in {self.plan.duration_s:g} s")
        if self.samples:
            err = np.array([s[1] for s in self.samples])
            tilt = np.array([s[2] for s in self.samples])
            metrics.update(max_setpoint_error_m=float(err.max()), rms_setpoint_error_m=float(np.sqrt(np.mean(err**2))),
                           max_tilt_deg=float(tilt.max()))
            if err.max() > MAX_SETPOINT_ERROR_M:
                reasons.append(f"the helicopter strayed {err.max():.2f} m from the set point "
                               f"(limit {MAX_SETPOINT_ERROR_M:g} m)")
            if tilt.max() > MAX_TILT_DEG:
                reasons.append(f"tilt {tilt.max():.1f} deg beyond {MAX_TILT_DEG:g} deg")
        elif self.t_start is not None:
            reasons.append("no SIM_STATE during the plan: nothing to judge")
        if self.t_start is not None and self.t_landed is None:
            reasons.append("did not land after the plan")
        return {"passed": not reasons, "metrics": metrics, "reasons": reasons}


def run(seed: int = 0, speedup=None, tlog=None, connect=None, params_path=None, input_kind=None, plan_path=None,
        plan: DesignedFlight | None = None, **kw) -> dict:
    """Fly the plan (a :class:`DesignedFlight`, or the file ``plan_path``) against a started or given vehicle."""
    if plan is None:
        if not plan_path:
            raise HeliSitlError("the flight-plan scenario needs --plan FILE (a designed flight, JSON)")
        plan = DesignedFlight.load(plan_path)
    mission = FlightPlanMission(plan, seed=seed, params_path=params_path)
    if input_kind:
        if input_kind not in ("rc", "manual"):
            raise HeliSitlError(f"input must be 'rc' or 'manual', got {input_kind!r}")
        mission.input = input_kind
    return run_mission(mission, connect=connect, speedup=speedup, tlog=tlog, params_path=params_path, **kw)
