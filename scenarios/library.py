"""The scenarios: what each flies, how it is judged.

Every scenario is a :class:`scenarios.mission.Mission` (the module documents the API with a
worked example) and flies the live vehicle through MAVSDK (:mod:`scenarios.runner`)
with the virtual pilot (:mod:`scenarios.pilot`), whose gains are designed here,
before the flight, from the model's linearisation. Judging uses SIM_STATE (the
vehicle's noise-free truth, a MAVLink message) and STATUSTEXT; the pilot itself
only ever sees ATTITUDE and LOCAL_POSITION_NED.

Time in every scenario is the vehicle's ``time_boot_ms``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from scenarios import flight_plan as fpl
from scenarios import maneuvers as mv
from scenarios import pilot as pl
from scenarios.mission import ARM_AT_S, Mission, MissionIO, Truth, bad_events
from scenarios.runner import run_mission
from sitl.params import load_params
from sitl.sensors import FRAME_S

IDLE = {"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0}
TAKEOFF_AT_S = 0.6

#: Flights that are not identification sessions switch off the streams nobody here
#: reads (IMU, rotor states, RC echo, global position, quaternion): less work per
#: frame for the vehicle and MAVSDK. Their tlogs keep ATTITUDE, LOCAL_POSITION_NED,
#: SIM_STATE, the sticks received, and the 1 Hz status messages.
LEAN_RATES = {"HIGHRES_IMU": 0, "DEBUG_FLOAT_ARRAY": 0, "RC_CHANNELS": 0, "GLOBAL_POSITION_INT": 0,
              "ATTITUDE_QUATERNION": 0}


@functools.lru_cache(maxsize=8)
def _hover_design(params_key):
    params = _params(params_key)
    return pl.design(pl.hover_model(params), pl.Weights.from_params(params))


@functools.lru_cache(maxsize=8)
def _axis_design(params_key, stand):
    params = _params(params_key)
    return pl.design_axis(pl.stand_model(params, stand), stand, weights=pl.Weights.from_params(params))


def _params(params_key):
    return load_params(params_key) if params_key else load_params()


def _verdict(mission, metrics: dict, reasons: list) -> dict:
    """The result of a mission: its own reasons, bad vehicle events, and a runner failure first."""
    reasons = reasons + [f"event: {s}" for s in bad_events(mission.statustext)]
    if mission.failure:
        reasons.insert(0, mission.failure)
    return {"passed": not reasons, "metrics": metrics, "reasons": reasons}


class _PilotedMission(Mission):
    """Arms, flies a :class:`~scenarios.pilot.VirtualPilot`, disarms after landing."""

    params_path = None

    def __init__(self, seed: int = 0, params_path: str | None = None):
        super().__init__(seed=seed)
        self.params_path = params_path
        self.design = _hover_design(params_path)
        self.pilot = pl.VirtualPilot(self.design)
        self.trim_att = np.array([self.design.model.x_trim[self.design.i_eul[0]],
                                  self.design.model.x_trim[self.design.i_eul[1]], 0.0])
        self._armed_requested = False
        self._arm_ok = False
        self._disarm_requested = False
        self.t_takeoff = None
        self.t_hold = None
        self.t_landed = None
        self.samples = []       # (t, pos err vec, att err vec) from truth
        self.psi0 = None

    # flight plan hooks for subclasses
    def plan(self, t: float, io: MissionIO) -> None:
        """Called every frame once the pilot holds; drive the pilot here."""

    def on_frame(self, t, pos, eul, io):
        p = self.pilot
        if not self._armed_requested and t >= ARM_AT_S:
            self._armed_requested = True
            io.arm()
        if self._arm_ok and self.t_takeoff is None and t >= TAKEOFF_AT_S:
            self.t_takeoff = t
            p.takeoff(1.0)
        if self.psi0 is None:
            self.psi0 = float(eul[2])
        if p.phase == "hold" and self.t_hold is None:
            self.t_hold = t
        if self.t_hold is not None and p.phase in ("hold", "land"):
            self.plan(t, io)
        if p.phase == "landed" and self.t_landed is None:
            self.t_landed = t
        if self.t_landed is not None and not self._disarm_requested and t >= self.t_landed + 0.5:
            self._disarm_requested = True
            io.disarm()
        sticks = p.step(t, pos, eul)
        return sticks

    def on_action_done(self, kind, error):
        if error:
            self.fail(error)
        elif kind == "arm":
            self._arm_ok = True
        elif kind == "disarm":
            self.finished = True

    def on_truth(self, tr: Truth):
        sp = self.pilot.setpoint_ned
        if sp is None or self.psi0 is None:
            return
        att = tr.euler_rad - self.trim_att
        att[2] = (tr.euler_rad[2] - self.psi0 + math.pi) % (2 * math.pi) - math.pi
        self.samples.append((tr.t_s, tr.pos_ned_m - sp, att, tr.pos_ned_m.copy()))

    def window(self, t0, t1):
        rows = [(s[1], s[2]) for s in self.samples if t0 <= s[0] < t1]
        if not rows:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])

    def landed_ok(self):
        return self.t_landed is not None and not bad_events(self.statustext)


class Hover(_PilotedMission):
    """Take off to 1 m, hold 30 s within 0.3 m and 5 deg, land."""

    name = "hover"
    rates = LEAN_RATES
    description = ("take off to 1 m, hold for 30 s within 0.3 m (3-D, truth) and 5 deg (roll/pitch about the "
                   "hover trim, yaw about the initial heading), land and disarm")
    max_sim_s = 75.0
    SETTLE_S = 4.0
    HOLD_S = 30.0
    POS_TOL_M = 0.3
    ATT_TOL_DEG = 5.0

    def plan(self, t, io):
        if self.pilot.phase == "hold" and t >= self.t_hold + self.SETTLE_S + self.HOLD_S:
            self.pilot.land()

    def result(self):
        metrics, reasons = {}, []
        if self.t_hold is not None:
            t0 = self.t_hold + self.SETTLE_S
            perr, aerr = self.window(t0, t0 + self.HOLD_S)
            if len(perr):
                n = np.linalg.norm(perr, axis=1)
                a = np.degrees(np.abs(aerr))
                metrics.update(
                    hold_window_s=round(len(perr) * FRAME_S, 2),
                    max_position_error_m=float(n.max()), rms_position_error_m=float(np.sqrt(np.mean(n**2))),
                    max_roll_error_deg=float(a[:, 0].max()), max_pitch_error_deg=float(a[:, 1].max()),
                    max_yaw_error_deg=float(a[:, 2].max()),
                    rms_attitude_error_deg=float(np.sqrt(np.mean(a[:, :2] ** 2))),
                )
                if len(perr) < 0.95 * self.HOLD_S / FRAME_S:
                    reasons.append(f"only {len(perr) * FRAME_S:.1f} s of truth in the 30 s hold window")
                if n.max() > self.POS_TOL_M:
                    reasons.append(f"position error {n.max():.3f} m > {self.POS_TOL_M} m")
                if a.max() > self.ATT_TOL_DEG:
                    reasons.append(f"attitude error {a.max():.2f} deg > {self.ATT_TOL_DEG} deg")
        else:
            reasons.append("never reached the hover set point")
        metrics["takeoff_to_hold_s"] = None if self.t_hold is None or self.t_takeoff is None else round(
            self.t_hold - self.t_takeoff, 3)
        metrics["landed_at_s"] = self.t_landed
        metrics["hover_trim_roll_deg"] = round(math.degrees(self.trim_att[0]), 3)
        if self.t_landed is None:
            reasons.append("did not land")
        return _verdict(self, metrics, reasons)


class SetPoints(_PilotedMission):
    """Take off, fly a 2 m square of set points at 1 m, back to the start, land."""

    name = "setpoints"
    rates = LEAN_RATES
    description = ("take off to 1 m, fly a 2 m square of position set points (forward, right, back, left of the "
                   "start heading; 0.5 m/s, 0.4 m/s^2), land; within 0.3 m of each corner 3 s after the set "
                   "point gets there, within 0.5 m of the moving set point throughout")
    max_sim_s = 60.0
    SIDE_M = 2.0
    ARRIVE_TOL_M = 0.3
    PATH_TOL_M = 0.5
    DWELL_S = 3.0

    def __init__(self, seed=0, params_path=None):
        super().__init__(seed, params_path)
        self.corners = None
        self.leg = 0
        self.t_leg = None
        self.arrivals = []   # (corner, time the set point got there)

    def plan(self, t, io):
        p = self.pilot
        if p.phase != "hold":
            return
        if self.corners is None:
            n0, e0, d0 = p.setpoint_ned
            c, s = math.cos(self.psi0), math.sin(self.psi0)
            L = self.SIDE_M
            pts = [(L, 0.0), (L, L), (0.0, L), (0.0, 0.0)]  # forward, right, back, left (body axes at start)
            self.corners = [np.array([n0 + c * x - s * y, e0 + s * x + c * y, d0]) for x, y in pts]
            self._next(t)
            return
        if self.leg < len(self.corners) and np.allclose(p.setpoint_ned, self.corners[self.leg]):
            if self.t_leg is None:
                self.t_leg = t
                self.arrivals.append((self.leg, t))
            if t >= self.t_leg + self.DWELL_S:
                self.leg += 1
                self._next(t)
        elif self.leg >= len(self.corners):
            p.land()

    def _next(self, t):
        self.t_leg = None
        if self.leg < len(self.corners):
            self.pilot.goto(*self.corners[self.leg], speed_m_s=0.5)

    def result(self):
        metrics, reasons = {}, []
        if not self.corners:
            reasons.append("never reached the hover set point")
        else:
            errs = []
            for leg, t_arr in self.arrivals:
                rows = [s for s in self.samples if t_arr + self.DWELL_S - 0.5 <= s[0] < t_arr + self.DWELL_S]
                if rows:
                    e = float(max(np.linalg.norm(r[3] - self.corners[leg]) for r in rows))
                    errs.append(e)
            metrics["corner_errors_m"] = [round(e, 3) for e in errs]
            if len(errs) < len(self.corners):
                reasons.append(f"reached {len(errs)} of {len(self.corners)} corners")
            elif max(errs) > self.ARRIVE_TOL_M:
                reasons.append(f"corner error {max(errs):.2f} m > {self.ARRIVE_TOL_M} m")
            t0 = self.arrivals[0][1] - self.SIDE_M / 0.5 if self.arrivals else None
            perr, _ = self.window(t0 or 0.0, self.arrivals[-1][1] if self.arrivals else 0.0)
            if len(perr):
                path = float(np.linalg.norm(perr, axis=1).max())
                metrics["max_path_error_m"] = path
                if path > self.PATH_TOL_M:
                    reasons.append(f"path error {path:.2f} m > {self.PATH_TOL_M} m")
        if self.t_landed is None:
            reasons.append("did not land")
        return _verdict(self, metrics, reasons)


class FreeFlight(_PilotedMission):
    """Figs. 14-16: take-off, hover, a 3211 on each axis in turn on top of the pilot, land."""

    name = "free-flight"
    description = ("6-DOF validation flight: take off, hover, a 3211 on roll, pitch, yaw and heave in turn "
                   "(superimposed on the pilot's sticks), land; within 1 m and 20 deg throughout")
    max_sim_s = 80.0
    AXES = ("roll", "pitch", "yaw", "heave")
    GAP_S = 4.0
    POS_TOL_M = 1.0
    ATT_TOL_DEG = 20.0

    def __init__(self, seed=0, params_path=None):
        super().__init__(seed, params_path)
        self.excitations = []

    def plan(self, t, io):
        if not self.excitations:
            t0 = self.t_hold + 3.0
            for axis in self.AXES:
                ex = mv.make(f"3211:{axis}", start_s=t0, duration_s=7.0)
                self.excitations.append(ex)
                t0 = ex.end_s + self.GAP_S
            self.t_done = t0
        off = {a: 0.0 for a in ("roll", "pitch", "yaw", "heave")}
        for ex in self.excitations:
            for k, v in ex(t).items():
                off[k] += v
        self.pilot.set_offsets(off)
        if self.pilot.phase == "hold" and t >= self.t_done:
            self.pilot.set_offsets(None)
            self.pilot.land()

    def result(self):
        metrics, reasons = {}, []
        if self.t_hold is None:
            reasons.append("never reached the hover set point")
        else:
            perr, aerr = self.window(self.t_hold, self.t_done if self.excitations else self.t_hold)
            if len(perr):
                n = np.linalg.norm(perr, axis=1)
                a = np.degrees(np.abs(aerr))
                metrics.update(max_position_error_m=float(n.max()), max_attitude_error_deg=float(a.max()))
                for ex in self.excitations:
                    pe, ae = self.window(ex.start_s, ex.end_s + self.GAP_S)
                    j = {"roll": 0, "pitch": 1, "yaw": 2}.get(ex.axis)
                    if j is not None:
                        metrics[f"{ex.axis}_response_ptp_deg"] = float(np.ptp(np.degrees(ae[:, j])))
                    else:
                        metrics["heave_response_ptp_m"] = float(np.ptp(pe[:, 2]))
                if n.max() > self.POS_TOL_M:
                    reasons.append(f"position error {n.max():.2f} m > {self.POS_TOL_M} m")
                if a.max() > self.ATT_TOL_DEG:
                    reasons.append(f"attitude error {a.max():.1f} deg > {self.ATT_TOL_DEG} deg")
        if self.t_landed is None:
            reasons.append("did not land")
        return _verdict(self, metrics, reasons)


class Failsafe(_PilotedMission):
    """Hover, then stop sending sticks: the override timeout and the failsafe are observed."""

    name = "failsafe"
    rates = LEAN_RATES
    description = ("hover, then the pilot stops sending; expects the vehicle's 'RC override timeout' "
                   "STATUSTEXT after RC_OVERRIDE_TIME (3 s) of simulation time, reports what the failsafe "
                   "sticks did (descent, touchdown) and that control is regained when sending resumes")
    max_sim_s = 40.0
    TIMEOUT_S = 3.0

    def __init__(self, seed=0, params_path=None):
        super().__init__(seed, params_path)
        self.t_stop = None
        self.t_failsafe = None
        self.t_resume = None
        self.t_regained = None
        self._io = None

    def plan(self, t, io):
        if self.t_stop is None and t >= self.t_hold + 3.0:
            self.t_stop = t  # the last sticks go out with this frame
        if self.t_stop is not None and t > self.t_stop and self.t_resume is None:
            io.stop_sending(True)
        if self.t_failsafe is None:
            for ts, s in self.statustext:
                if "override timeout" in s.lower():
                    self.t_failsafe = ts
        if self.t_failsafe is not None and self.t_resume is None and t >= self.t_failsafe + 3.0:
            self.t_resume = t
            io.stop_sending(False)
        if self.t_resume is not None and self.t_regained is None:
            for ts, s in self.statustext:
                if "regained" in s.lower():
                    self.t_regained = ts
        if self.t_regained is not None or (self.t_resume is not None and t > self.t_resume + 2.0):
            self.finished = True

    def result(self):
        metrics, reasons = {}, []
        metrics["last_input_s"] = self.t_stop
        metrics["failsafe_announced_s"] = self.t_failsafe
        metrics["regained_announced_s"] = self.t_regained
        if self.t_stop is None:
            reasons.append("never reached the point of stopping the sticks")
        elif self.t_failsafe is None:
            reasons.append("no 'RC override timeout' STATUSTEXT from the vehicle")
        else:
            delay = self.t_failsafe - self.t_stop
            metrics["timeout_observed_s"] = round(delay, 3)
            if not (self.TIMEOUT_S - 0.001 <= delay <= self.TIMEOUT_S + 0.1):
                reasons.append(f"failsafe after {delay:.3f} s, expected {self.TIMEOUT_S:g} s (+ one frame)")
            perr, aerr = self.window(self.t_failsafe, self.t_resume or self.t_failsafe + 3.0)
            if len(perr):
                metrics["drop_during_failsafe_m"] = float(perr[:, 2].max() - perr[0, 2])
                metrics["max_tilt_during_failsafe_deg"] = float(np.degrees(np.abs(aerr[:, :2])).max())
            metrics["events_after_failsafe"] = [s for ts, s in self.statustext if ts >= self.t_failsafe]
        if self.t_resume is not None and self.t_regained is None:
            reasons.append("no 'RC override regained' STATUSTEXT after sending resumed")
        if self.failure:
            reasons.insert(0, self.failure)
        return {"passed": not reasons, "metrics": metrics, "reasons": reasons}


def _settle_time(ok: np.ndarray, dt: float = FRAME_S):
    """Time from the window start after which ``ok`` holds to the end (None: never)."""
    bad = np.nonzero(~ok)[0]
    if len(bad) == 0:
        return 0.0
    if bad[-1] + 1 < len(ok):
        return float((bad[-1] + 1) * dt)
    return None


class GustFlight(_PilotedMission):
    """Hover, a moment gust through the SIM_DIST_* parameters, recovery measured."""

    name = "gust-one"
    rates = LEAN_RATES
    max_sim_s = 45.0
    GUST = {"SIM_DIST_MX": 0.3, "SIM_DIST_MY": 0.2}
    GUST_S = 0.5
    WINDOW_S = 15.0
    RECOVER_POS_M = 0.15
    RECOVER_ATT_DEG = 3.0

    def __init__(self, seed=0, params_path=None, flybar=True):
        super().__init__(seed, params_path)
        self.flybar = flybar
        self.t_gust = None
        self.t_gust_end = None

    def on_start(self, io):
        if not self.flybar:
            io.set_param("FX_FLYBAR", 0.0)

    def plan(self, t, io):
        if self.t_gust is None and t >= self.t_hold + 6.0:
            self.t_gust = t
            for k, v in self.GUST.items():
                io.set_param(k, v)
        if self.t_gust is not None and self.t_gust_end is None and t >= self.t_gust + self.GUST_S:
            self.t_gust_end = t
            for k in self.GUST:
                io.set_param(k, 0.0)
        if self.t_gust_end is not None and t >= self.t_gust + self.WINDOW_S:
            self.finished = True

    def result(self):
        metrics, reasons = {"flybar": self.flybar}, []
        if self.t_gust is None:
            reasons.append("the gust was never applied")
        else:
            perr, aerr = self.window(self.t_gust, self.t_gust + self.WINDOW_S)
            n = np.linalg.norm(perr, axis=1)
            a = np.degrees(np.abs(aerr[:, :2])).max(axis=1)
            metrics["max_position_error_m"] = float(n.max())
            metrics["max_attitude_error_deg"] = float(a.max())
            metrics["attitude_iae_deg_s"] = float(a.sum() * FRAME_S)
            metrics["attitude_recovery_s"] = _settle_time(a < self.RECOVER_ATT_DEG)
            rec = _settle_time((n < self.RECOVER_POS_M) & (a < self.RECOVER_ATT_DEG))
            metrics["recovery_time_s"] = rec
            if rec is None:
                reasons.append(f"not recovered within {self.WINDOW_S:g} s (bounds {self.RECOVER_POS_M} m, "
                               f"{self.RECOVER_ATT_DEG} deg)")
        return _verdict(self, metrics, reasons)


class StandSession(Mission):
    """The paper's identification session on one stand: hold the axis, excite it ~40 s."""

    max_sim_s = 60.0
    #: peak stick offsets per axis for the stand sessions (larger than in flight: the
    #: stand keeps the helicopter safe, identification wants signal over 2 deg noise)
    AMPLITUDE = {"roll": 0.25, "pitch": 0.25, "yaw": 0.3, "heave": 0.08}
    LIMITS = {"roll": 30.0, "pitch": 30.0, "yaw": 90.0, "heave": 0.4}  # deg, deg, deg, m

    def __init__(self, axis: str, seed: int = 0, params_path: str | None = None):
        super().__init__(seed=seed)
        self.axis = axis
        self.stand = axis
        self.name = f"stand-{axis}"
        self.params_path = params_path
        self.design = _axis_design(params_path, axis)
        self.pilot = pl.StandPilot(self.design)
        self._arm_requested = False
        self._armed_ok = False
        self.t_start = None
        self.schedule = []
        self.samples = []
        self.offsets = []

    @property
    def description(self):
        return (f"identification session on the {self.axis} stand: the stand pilot holds the axis, "
                "then ~40 s of pilot-like excitation (3211, log chirp, random-phase multisine) at 50 Hz; "
                "tlog kept for identification")

    def on_frame(self, t, pos, eul, io):
        if not self._arm_requested and t >= ARM_AT_S:
            self._arm_requested = True
            io.arm()
        if self._armed_ok and self.t_start is None and t >= TAKEOFF_AT_S:
            self.t_start = t
            self.pilot.start()
            t0 = t + self.pilot.ramp_s + 2.0
            amp = self.AMPLITUDE[self.axis]
            rng = np.random.default_rng(self.seed)
            for spec, dur, extra in (("3211", 8.0, {}), ("chirp", 16.0, {"sweep": "log", "f_start_hz": 0.2,
                                                                             "f_end_hz": 4.0}),
                                     ("multisine", 16.0, {"f_min_hz": 0.1, "f_max_hz": 4.0})):
                ex = mv.make(f"{spec}:{self.axis}", amplitude=amp, duration_s=dur, start_s=t0, rng=rng, **extra)
                self.schedule.append(ex)
                t0 = ex.end_s
            self.t_end = t0
        off = {}
        for ex in self.schedule:
            v = ex(t)
            for k, x in v.items():
                off[k] = off.get(k, 0.0) + x
        self.pilot.set_offsets(off)
        if self.schedule:
            self.offsets.append((t, off.get(self.axis, 0.0)))
        if self.schedule and t >= self.t_end + 1.0:
            self.finished = True
        return self.pilot.step(t, pos, eul)

    def on_action_done(self, kind, error):
        if error:
            self.fail(error)
        elif kind == "arm":
            self._armed_ok = True

    def on_truth(self, tr):
        self.samples.append((tr.t_s, tr.pos_ned_m[2], tr.euler_rad.copy()))

    def result(self):
        metrics, reasons = {}, []
        if not self.schedule:
            reasons.append("the session never started")
        else:
            t0, t1 = self.schedule[0].start_s, self.t_end
            rows = [s for s in self.samples if t0 <= s[0] < t1]
            if self.axis == "heave":
                y = np.array([r[1] for r in rows])
                z_trim = self.design.model.x_trim[self.design.measured]
                dev = np.abs(y - z_trim)
                metrics.update(max_height_deviation_m=float(dev.max()), response_rms_m=float(np.std(y)))
                if dev.max() > self.LIMITS["heave"]:
                    reasons.append(f"height left the stand's range: {dev.max():.2f} m from trim")
            else:
                j = ("roll", "pitch", "yaw").index(self.axis)
                y = np.degrees(np.array([r[2][j] for r in rows]))
                y = (y + 180.0) % 360.0 - 180.0
                metrics.update(max_angle_deg=float(np.abs(y).max()), response_rms_deg=float(np.std(y)))
                if np.abs(y).max() > self.LIMITS[self.axis]:
                    reasons.append(f"{self.axis} angle {np.abs(y).max():.1f} deg beyond {self.LIMITS[self.axis]} deg")
                if np.std(y) < 2.0:
                    reasons.append(f"response RMS {np.std(y):.2f} deg is below the tracker's 2 deg noise")
            u = np.array([o[1] for o in self.offsets if t0 <= o[0] < t1])
            # the excitation's span in vehicle time: `heli-sitl identify --window T0,T1` takes it as is
            metrics.update(excitation_s=round(t1 - t0, 2), excitation_rms=float(np.sqrt(np.mean(u**2))),
                           samples=len(rows), excitation_start_s=round(t0, 2), excitation_end_s=round(t1, 2))
            if len(rows) < 0.95 * (t1 - t0) / FRAME_S:
                reasons.append(f"only {len(rows)} truth samples over {t1 - t0:.0f} s")
        return _verdict(self, metrics, reasons)


# ---------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    run: object  # callable(seed, speedup, tlog, connect, params_path) -> result dict


def _with_input(mission, input_kind):
    if input_kind:
        if input_kind not in ("rc", "manual"):
            raise ValueError(f"input must be 'rc' or 'manual', got {input_kind!r}")
        mission.input = input_kind
    return mission


def _single(cls):
    def run(seed=0, speedup=None, tlog=None, connect=None, params_path=None, input_kind=None, **kw):
        return run_mission(_with_input(cls(seed=seed, params_path=params_path), input_kind), connect=connect,
                           speedup=speedup, tlog=tlog, params_path=params_path, **kw)

    return Scenario(cls.name, cls.description, run)


def _stand(axis):
    def run(seed=0, speedup=None, tlog=None, connect=None, params_path=None, input_kind=None, **kw):
        return run_mission(_with_input(StandSession(axis, seed=seed, params_path=params_path), input_kind),
                           connect=connect, speedup=speedup, tlog=tlog, params_path=params_path, **kw)

    return Scenario(f"stand-{axis}", StandSession(axis).description, run)


def _gust():
    def run(seed=0, speedup=None, tlog=None, connect=None, params_path=None, input_kind=None, **kw):
        results = {}
        for flybar in (True, False):
            path = None
            if tlog:
                root, ext = (tlog[:-5], ".tlog") if tlog.endswith(".tlog") else (tlog, "")
                path = f"{root}-{'flybar' if flybar else 'noflybar'}{ext}"
            if connect and not flybar:
                results[flybar] = {"passed": False, "metrics": {}, "reasons": [
                    "the flybar-off flight needs a fresh vehicle; not run with --connect"]}
                continue
            results[flybar] = run_mission(_with_input(GustFlight(seed=seed, params_path=params_path, flybar=flybar),
                                                      input_kind),
                                          connect=connect, speedup=speedup, tlog=path, params_path=params_path, **kw)
        on, off = results[True], results[False]
        metrics = {"flybar_on": on["metrics"], "flybar_off": off["metrics"]}
        reasons = [f"flybar on: {r}" for r in on["reasons"]] + [f"flybar off: {r}" for r in off["reasons"]]
        m_on, m_off = on["metrics"], off["metrics"]
        keys = ("max_attitude_error_deg", "attitude_iae_deg_s")
        missing = [f"{which} {k}" for which, m in (("flybar on", m_on), ("flybar off", m_off)) for k in keys
                   if not isinstance(m.get(k), (int, float))]
        if missing:  # a flight that ended early has no recovery to compare: say so, do not pass
            reasons.append("cannot compare the recoveries with and without the flybar: no " + ", ".join(missing))
        else:
            worse = m_off[keys[0]] > m_on[keys[0]] and m_off[keys[1]] > m_on[keys[1]]
            metrics["flybar_off_worse"] = bool(worse)
            if not worse:
                reasons.append("without the flybar the recovery was not worse (attitude excursion and "
                               "integrated attitude error) than with it")
        out = {"scenario": "gust", "seed": seed, "passed": on["passed"] and off["passed"] and not reasons,
               "metrics": metrics, "reasons": reasons,
               "sim_time_s": on.get("sim_time_s", 0) + off.get("sim_time_s", 0),
               "sim_elapsed_s": on.get("sim_elapsed_s", 0) + off.get("sim_elapsed_s", 0),
               "wall_s": on.get("wall_s", 0) + off.get("wall_s", 0),
               "tlog": [r.get("tlog") for r in (on, off)]}
        out["speedup_achieved"] = out["sim_elapsed_s"] / out["wall_s"] if out["wall_s"] else None
        return out

    return Scenario("gust", "hover, a 0.5 s roll/pitch moment gust (SIM_DIST_MX/MY); flown twice, with the "
                            "flybar and with FX_FLYBAR=0; both must recover (0.15 m, 3 deg within 15 s), the "
                            "flybar-less one worse (larger attitude excursion and integrated attitude error)", run)


SCENARIOS = {s.name: s for s in (
    _single(Hover),
    _single(SetPoints),
    _stand("roll"), _stand("pitch"), _stand("yaw"), _stand("heave"),
    _single(FreeFlight),
    _single(Failsafe),
    _gust(),
    Scenario(fpl.NAME, fpl.DESCRIPTION, fpl.run),
)}
