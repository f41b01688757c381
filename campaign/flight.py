"""One campaign flight: a scenario or a manoeuvre, headless or through MAVSDK, with wind.

Headless scenarios
------------------
:func:`fly_mission` flies a scenario's :class:`~scenarios.runner.Mission` against the
in-process :class:`~mavlink_bridge.vehicle.Vehicle`, with no sockets: the mission's
sticks, arm/disarm commands and PARAM_SETs go through the vehicle's own receive path
(as :func:`mavlink_bridge.headless.simulate` injects them), so the tlog has the form of
a live flight's. The frame loop is the lockstep one of :class:`scenarios.runner.Flight`
without the round trip: the reading of frame ``t`` (the tracker, as ATTITUDE and
LOCAL_POSITION_NED carry it) goes to ``on_frame``, its sticks are handed to the
vehicle, blocking requests run, then the vehicle advances 20 ms. Judging uses the
vehicle's truth (what SIM_STATE carries); STATUSTEXTs are collected from the
vehicle's broadcast, stamped with the end of the frame they were sent in, as the
MAVSDK runner stamps them.

Wind and gusts
--------------
The model has no wind input. A wind of speed ``V`` (from ``from_deg``) is applied as
the quasi-steady fuselage drag of the air moving past a hovering helicopter,
``F_i = 0.5 rho CdA_i |V_i| V_i`` per body axis with the model's own drag areas
(``effects.fuselage_drag.CdA_*_m2``; zero when that effect is off), held through the
vehicle's SIM_DIST_FX/FY parameters (body frame; the pilot holds the initial heading,
north, within a few degrees, so body x ~ north). The rotor's response to the relative
wind (flapping back, thrust change) is not modelled. A gust adds its own wind for
``gust.duration_s``: in the gust scenario at the scenario's gust time, together with
its moment gust (scaled by ``gust.moment_scale``); in other flights at ``gust.start_s``.

Batch manoeuvres
----------------
:func:`fly_maneuvers_batch` flies several manoeuvre rows with the built-in pilot
together: one :class:`~sitl.simulator.Simulator` per row for its state, sensors and
sticks, all stepped as one :class:`sitl.batch.Fleet` (one compiled call per 20 ms
frame). Each row's result depends only on its own parameters and seed, never on
the other rows of its batch (the tests check a batch against each row alone).
"""

from __future__ import annotations

import math
import os
import tempfile
import time

import numpy as np

from scenarios import library as lib
from scenarios.runner import FRAME_MS, Mission, MissionIO, Truth, pwm_from_sticks, run_mission
from sitl.errors import HeliSitlError
from sitl.params import load_params
from sitl.sensors import Measurement
from sitl.sticks import channel_map, pwm_to_sticks

FRAME_US = FRAME_MS * 1000
#: How the vehicle's STATUSTEXT reports a blow-up: the simulator's event, and its own non-finite guard.
BLOWUP_TEXT = "physics diverged"
BLOWUP_TEXT_VEHICLE = "physics produced non-finite state"


# ---------------------------------------------------------------------------
# Wind as a body force
# ---------------------------------------------------------------------------

def wind_force_B(params, speed_m_s: float, from_deg: float) -> tuple[float, float, float]:
    """Drag force (N, body frame at zero heading) of a horizontal wind on a hovering helicopter.

    Parameters
    ----------
    params : sitl.params.Params
        For the air density and the drag areas (zero if fuselage drag is off).
    speed_m_s : float
        Wind speed, m/s.
    from_deg : float
        Direction the wind blows from, deg clockwise from north.
    """
    if speed_m_s == 0.0 or not params["effects.fuselage_drag.enabled"]:
        return (0.0, 0.0, 0.0)
    rho = params["body.rho_kg_m3"]
    a = math.radians(from_deg)
    vx, vy = -speed_m_s * math.cos(a), -speed_m_s * math.sin(a)   # air velocity, toward from_deg + 180
    fx = 0.5 * rho * params["effects.fuselage_drag.CdA_x_m2"] * abs(vx) * vx
    fy = 0.5 * rho * params["effects.fuselage_drag.CdA_y_m2"] * abs(vy) * vy
    return (fx, fy, 0.0)


def _add(a, b):
    return tuple(x + y for x, y in zip(a, b, strict=True))


class Weather:
    """Steady wind plus one gust, for missions: SIM_DIST_F* requests at the right times."""

    def __init__(self, params, settings: dict):
        s = settings
        self.steady = wind_force_B(params, s["wind.speed_m_s"], s["wind.from_deg"])
        self.gust = wind_force_B(params, s["gust.speed_m_s"], s["gust.from_deg"])
        self.gust_s = s["gust.duration_s"]
        self.start_s = s["gust.start_s"]
        self.moment_scale = s["gust.moment_scale"]

    @staticmethod
    def request(io, force) -> None:
        for k, v in zip(("SIM_DIST_FX", "SIM_DIST_FY", "SIM_DIST_FZ"), force, strict=True):
            io.set_param(k, float(v))


def _weathered(cls):
    """A subclass of mission ``cls`` that flies in the campaign's wind (steady from the start, one gust)."""

    class Weathered(cls):
        def __init__(self, *args, weather: Weather | None = None, **kw):
            super().__init__(*args, **kw)
            self.weather = weather
            self._gust_on = None

        def on_start(self, io):
            super().on_start(io)
            if self.weather is not None and any(self.weather.steady):
                self.weather.request(io, self.weather.steady)

        def on_frame(self, t, pos, eul, io):
            w = self.weather
            if w is not None and any(w.gust) and not isinstance(self, lib.GustFlight):
                if self._gust_on is None and t >= w.start_s:
                    self._gust_on = t
                    w.request(io, _add(w.steady, w.gust))
                elif self._gust_on is not None and self._gust_on >= 0 and t >= self._gust_on + w.gust_s:
                    self._gust_on = -1.0
                    w.request(io, w.steady)
            return super().on_frame(t, pos, eul, io)

    Weathered.__name__ = f"Campaign{cls.__name__}"
    return Weathered


class CampaignGust(_weathered(lib.GustFlight)):
    """The gust scenario's flight (flybar as the parameters say) with the campaign's wind gust.

    At the scenario's gust time the moment gust (scaled by ``gust.moment_scale``) and the
    wind gust's drag force are applied together for ``gust.duration_s``.
    """

    def __init__(self, seed=0, params_path=None, weather: Weather | None = None):
        super().__init__(seed, params_path, flybar=True, weather=weather)
        w = weather
        if w is not None:
            self.GUST = {k: v * w.moment_scale for k, v in lib.GustFlight.GUST.items()}
            self.GUST_S = w.gust_s

    def plan(self, t, io):
        w = self.weather
        if w is None or not any(w.gust):
            return super().plan(t, io)
        started, ended = self.t_gust, self.t_gust_end
        super().plan(t, io)
        if started is None and self.t_gust is not None:
            w.request(io, _add(w.steady, w.gust))
        if ended is None and self.t_gust_end is not None:
            w.request(io, w.steady)


#: Scenarios a campaign can fly: name -> mission class taking (seed, params_path, weather=).
SCENARIOS = {
    "gust": CampaignGust,
    "hover": _weathered(lib.Hover),
    "setpoints": _weathered(lib.SetPoints),
    "free-flight": _weathered(lib.FreeFlight),
}


def make_mission(scenario: str, seed: int, params, settings: dict):
    """The mission of ``scenario`` for one run: pilot designed on the nominal model, flying in the wind.

    The pilot's design is the shipped model's (the controller under test is fixed); the
    dispersed airframe is what it flies (``params`` goes to the vehicle, not here),
    except that the wind force uses the run's own air density and drag areas.
    """
    try:
        cls = SCENARIOS[scenario]
    except KeyError:
        raise HeliSitlError(f"unknown campaign scenario {scenario!r}; choose from {', '.join(SCENARIOS)}") from None
    return cls(seed=seed, params_path=None, weather=Weather(params, settings))


# ---------------------------------------------------------------------------
# Headless missions
# ---------------------------------------------------------------------------

class _TextLink:
    """A pseudo-link on the vehicle that keeps the STATUSTEXTs it broadcasts (chunks joined)."""

    streaming = True
    mav = None

    def __init__(self):
        self.texts: list[tuple[float, str]] = []
        self.now_s = 0.0
        self._last_id = 0

    def send_msg(self, msg) -> None:
        if msg.get_type() != "STATUSTEXT":
            return
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", "replace")
        text = text.rstrip("\x00")
        sid = int(getattr(msg, "id", 0) or 0)
        if sid and sid == self._last_id and self.texts:
            self.texts[-1] = (self.texts[-1][0], self.texts[-1][1] + text)
        else:
            self.texts.append((self.now_s, text))
        self._last_id = sid


class _HeadlessFlight:
    """What :class:`scenarios.runner.MissionIO` needs of a flight: the action queue and the send flag."""

    def __init__(self):
        self.pending_actions: list = []
        self.sending = True


def fly_mission(mission, params, *, tlog=None, fidelity: str = "averaged", first_frame_us: int | None = None) -> dict:
    """Fly ``mission`` headless against an in-process vehicle of ``params`` (see the module docs).

    Returns
    -------
    dict
        ``scenario, seed, passed, metrics, reasons, sim_time_s, wall_s, frames, tlog``.
    """
    from pymavlink.dialects.v20 import common as M  # start-up time

    from mavlink_bridge.headless import GCS_COMPID, GCS_SYSID, inject  # start-up time: pymavlink
    from mavlink_bridge.tlog import TlogWriter
    from mavlink_bridge.vehicle import Vehicle  # start-up time: pymavlink

    t0 = time.perf_counter()
    writer = TlogWriter(tlog, flush_interval_s=5.0) if tlog else None
    vehicle = Vehicle(params, fidelity=fidelity, stand=mission.stand, seed=mission.seed, tlog=writer,
                      rates_hz=mission.rates)
    texts = _TextLink()
    vehicle.links.append(texts)
    gcs = M.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    chan = channel_map(params)
    flight = _HeadlessFlight()
    io = MissionIO(flight)
    frames = 0

    def command(arm: bool) -> None:
        inject(vehicle, gcs, M.MAVLink_command_long_message(vehicle.sysid, vehicle.compid,
                                                             M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                             1 if arm else 0, 0, 0, 0, 0, 0, 0))

    def do_actions() -> None:
        actions, flight.pending_actions = flight.pending_actions, []
        for kind, args in actions:
            err = None
            if kind in ("arm", "disarm"):
                command(kind == "arm")
                if vehicle.sim.armed != (kind == "arm"):
                    err = f"{kind} refused by the vehicle"
            elif kind == "param":
                name, value = args
                before = vehicle.counters["param_rejected"]
                inject(vehicle, gcs, M.MAVLink_param_set_message(vehicle.sysid, vehicle.compid, name.encode(),
                                                                  float(value), M.MAV_PARAM_TYPE_REAL32))
                if vehicle.counters["param_rejected"] != before:
                    err = f"set parameter {name} failed: rejected by the vehicle"
            mission.on_action_done(kind, err)

    try:
        mission.on_start(io)
        do_actions()
        # the MAVSDK runner's first frame is the first granted one (t = 20 ms); a mission that
        # returns PWM flies as `heli-sitl simulate` does, from t = 0
        returns_pwm = getattr(mission, "returns_pwm", False)
        if first_frame_us is None:
            first_frame_us = 0 if returns_pwm else FRAME_US
        texts.now_s = first_frame_us / 1e6
        if first_frame_us:
            vehicle.advance_to(first_frame_us)
        while not mission.finished:
            tel = vehicle.telemetry()
            t = round(vehicle.time_us / 1000.0) / 1000.0
            texts.now_s = t + FRAME_MS / 1000.0
            mission.statustext = texts.texts
            tr = tel.truth
            mission.on_truth(Truth(t, tr.pos_I_m.copy(), tr.euler_rad.copy(), tr.vel_I_m_s.copy()))
            if t > mission.max_sim_s:
                mission.fail(f"not finished by simulation time {mission.max_sim_s:g} s")
                break
            meas = tel.measurement
            sticks = mission.on_frame(t, np.asarray(meas.pos_I_m, float), np.asarray(meas.euler_rad, float), io)
            frames += 1
            if sticks is not None and flight.sending:
                pwm = sticks if returns_pwm else pwm_from_sticks(sticks, chan)
                chans = [65535] * 8 + [0] * 10
                for ch, us in pwm.items():
                    chans[int(ch) - 1] = int(round(us))
                inject(vehicle, gcs, M.MAVLink_rc_channels_override_message(vehicle.sysid, vehicle.compid,
                                                                             *chans))
            if mission.finished:
                break
            do_actions()
            if mission.finished:
                break
            vehicle.advance_to(vehicle.time_us + FRAME_US)
        mission.statustext = texts.texts
        mission.counters = dict(vehicle.counters)
        res = mission.result()
    finally:
        vehicle.close()
    return {"scenario": mission.name, "seed": mission.seed, "passed": bool(res["passed"]),
            "metrics": res.get("metrics", {}), "reasons": list(res.get("reasons", [])),
            "sim_time_s": vehicle.time_s, "wall_s": time.perf_counter() - t0, "frames": frames,
            "tlog": str(tlog) if tlog else None}


def fly_mission_mavlink(mission, params, *, tlog=None, speedup=None) -> dict:
    """Fly ``mission`` end to end: the real vehicle process (lockstep) and MAVSDK
    (:func:`scenarios.runner.run_mission`).

    The run's parameters go to the vehicle as a temporary parameter file.
    """
    if getattr(mission, "returns_pwm", False):
        # the MAVSDK runner takes normalised sticks and maps them to PWM itself
        mission.returns_pwm = False
    fd, path = tempfile.mkstemp(prefix="heli-campaign-", suffix=".toml")
    os.close(fd)
    try:
        params.to_toml(path)
        return run_mission(mission, speedup=speedup, tlog=str(tlog) if tlog else None, params_path=path)
    finally:
        os.unlink(path)


# ---------------------------------------------------------------------------
# Manoeuvres with the built-in pilot
# ---------------------------------------------------------------------------

class _Recorder:
    """Metrics of a manoeuvre flight from the truth at each frame."""

    def __init__(self, cg_height_m: float):
        self.cg_height_m = cg_height_m
        self.max_tilt = 0.0
        self.max_height = 0.0
        self.max_speed = 0.0
        self.max_drift = 0.0
        self.home = None

    def add(self, pos_I_m, euler_rad, vel_I_m_s) -> None:
        """One truth sample: NED position (m), Euler angles (rad), NED velocity (m/s)."""
        if self.home is None:
            self.home = np.asarray(pos_I_m, float).copy()
        self.max_tilt = max(self.max_tilt, abs(float(euler_rad[0])), abs(float(euler_rad[1])))
        self.max_height = max(self.max_height, float(-pos_I_m[2] - self.cg_height_m))
        self.max_speed = max(self.max_speed, float(np.linalg.norm(vel_I_m_s)))
        self.max_drift = max(self.max_drift, float(math.hypot(pos_I_m[0] - self.home[0], pos_I_m[1] - self.home[1])))

    def metrics(self) -> dict:
        return {"max_tilt_deg": math.degrees(self.max_tilt), "max_height_m": self.max_height,
                "max_speed_m_s": self.max_speed, "max_drift_m": self.max_drift}


def maneuver_verdict(provider, metrics: dict, events: dict, stand: str) -> tuple[bool, list]:
    """A manoeuvre flight passes when nothing blew up or landed hard and the pilot landed (free flight)."""
    reasons = []
    if events.get("blowups"):
        reasons.append(f"physics blew up {events['blowups']} time(s)")
    if events.get("hard_landings"):
        reasons.append(f"{events['hard_landings']} hard landing(s)")
    phase = getattr(provider.pilot, "phase", None) if provider.pilot is not None else None
    metrics["final_phase"] = phase
    if provider.pilot_kind == "hover" and stand == "free" and phase != "landed":
        reasons.append(f"the pilot did not land (final phase {phase})")
    return not reasons, reasons


class ManeuverFlight(Mission):
    """A manoeuvre with the built-in pilot as a mission, so the vehicle path is :func:`fly_mission`.

    Its :meth:`on_frame` returns PWM (``returns_pwm``), exactly what the pilot provider
    hands :func:`mavlink_bridge.headless.simulate`; it arms at t = 0 and flies
    ``duration_s``. Flown through MAVSDK (:func:`fly_mission_mavlink` clears
    ``returns_pwm``) it returns the same PWM as normalised sticks, which the runner maps
    back with the same :func:`sitl.sticks.stick_to_pwm`; the vehicle then receives the
    same whole microseconds. Blow-ups are the vehicle's counter in-process, and its
    blow-up STATUSTEXTs through MAVSDK (the one report a client gets). ``amplitude`` is the
    manoeuvre's peak in normalised stick (default: :data:`scenarios.maneuvers.DEFAULT_AMPLITUDE`).
    """

    returns_pwm = True
    name = "maneuver"

    def __init__(self, seed=0, params_path=None, *, params, maneuver, pilot, stand, duration_s=None,
                 amplitude=None):
        from scenarios.headless import PilotProvider, default_duration_s

        super().__init__(seed=seed)
        self.stand = stand
        self.duration_s = duration_s if duration_s is not None else default_duration_s(maneuver, pilot, stand)
        self.max_sim_s = self.duration_s + 1.0
        self.provider = PilotProvider(_nominal(params), pilot=pilot, maneuver=maneuver, stand=stand, seed=seed,
                                      amplitude=amplitude)
        # its truth is the vehicle's as reported (SIM_STATE, Vehicle.telemetry): from the resting CG in free flight
        self.rec = _Recorder(0.0 if stand == "free" else params["ground.cg_height_landed_m"])
        self.counters = None
        self._channel_params = params

    def on_start(self, io):
        io.arm()

    def on_truth(self, tr):
        self.rec.add(tr.pos_ned_m, tr.euler_rad, tr.vel_ned_m_s)

    def on_frame(self, t, pos, eul, io):
        if t >= self.duration_s - 1e-9:
            self.finished = True
            return None
        pwm = self.provider(_Tel(t, Measurement(t, pos, eul)))
        if self.returns_pwm:
            return pwm
        return pwm_to_sticks(pwm, self._channel_params)

    def result(self):
        metrics = self.rec.metrics()
        texts = [s.lower() for _, s in self.statustext]
        if self.counters is not None:
            blowups = int(self.counters.get("blowups", 0))
        else:
            blowups = sum(BLOWUP_TEXT in s or BLOWUP_TEXT_VEHICLE in s for s in texts)
        events = {"blowups": blowups, "hard_landings": sum("hard landing" in s for s in texts)}
        passed, reasons = maneuver_verdict(self.provider, metrics, events, self.stand)
        metrics.update(events)
        return {"passed": passed, "metrics": metrics, "reasons": reasons}


CampaignManeuver = _weathered(ManeuverFlight)


def _nominal(params):
    """The parameters the pilot is designed on: the run's parameter file as loaded, before dispersions."""
    path = params.path
    return load_params(path) if path and not str(path).startswith("<") else load_params()


class _Tel:
    """The part of :class:`mavlink_bridge.vehicle.Telemetry` a :class:`PilotProvider` reads."""

    __slots__ = ("time_s", "measurement", "truth", "armed", "pwm_us")

    def __init__(self, time_s, measurement):
        self.time_s = time_s
        self.measurement = measurement
        self.truth = None
        self.armed = True
        self.pwm_us = {}


def fly_maneuvers_batch(rows: list, *, maneuver, pilot, stand, duration_s=None, amplitude=None) -> list:
    """Fly several manoeuvre rows with the built-in pilot on batch physics (see the module docs).

    Parameters
    ----------
    rows : list of (params, seed, settings)
        One helicopter each: its :class:`~sitl.params.Params`, run seed and campaign settings.
    maneuver, pilot, stand : str
    duration_s : float, optional
        Default: :func:`scenarios.headless.default_duration_s`.
    amplitude : float, optional
        The manoeuvre's peak, normalised stick; default the axis's
        :data:`scenarios.maneuvers.DEFAULT_AMPLITUDE`.

    Returns
    -------
    list of dict
        Per row ``passed, metrics, reasons, sim_time_s, wall_s`` (``wall_s``: the batch's wall
        time shared equally).
    """
    from scenarios.headless import PilotProvider, default_duration_s
    from sitl.batch import Fleet
    from sitl.simulator import Simulator

    if duration_s is None:
        duration_s = default_duration_s(maneuver, pilot, stand)
    t0 = time.perf_counter()
    sims, providers, recs, weathers, chans, events = [], [], [], [], [], []
    for params, seed, settings in rows:
        sim = Simulator(params, stand=stand, seed=seed)
        sim.armed = True
        sims.append(sim)
        providers.append(PilotProvider(_nominal(params), pilot=pilot, maneuver=maneuver, stand=stand, seed=seed,
                                       amplitude=amplitude))
        recs.append(_Recorder(params["ground.cg_height_landed_m"]))
        w = Weather(params, settings)
        weathers.append(w)
        sim.set_disturbance(force_B_N=w.steady)
        chans.append(list(channel_map(params).values()))
        events.append({"blowups": 0, "hard_landings": 0})
    n_frames = int(round(duration_s * 1000.0 / FRAME_MS))
    fleet = Fleet(sims)
    for k in range(n_frames):
        t = k * FRAME_MS / 1000.0
        for i, sim in enumerate(sims):
            w = weathers[i]
            if any(w.gust) and w.start_s <= t < w.start_s + w.gust_s:
                sim.set_disturbance(force_B_N=_add(w.steady, w.gust))
            elif any(w.gust) and t >= w.start_s + w.gust_s:
                sim.set_disturbance(force_B_N=w.steady)
            tr = sim.truth()
            recs[i].add(tr.pos_I_m, tr.euler_rad, tr.vel_I_m_s)
            pwm = providers[i](_Tel(t, sim.measure()))
            # the vehicle receives whole microseconds (RC_CHANNELS_OVERRIDE)
            sim.set_pwm({c: int(round(pwm[c])) for c in chans[i] if c in pwm})
        for i, evs in enumerate(fleet.step(FRAME_MS / 1000.0)):
            for ev in evs:
                if ev.kind == "blowup":
                    events[i]["blowups"] += 1
                elif ev.kind == "hard_landing":
                    events[i]["hard_landings"] += 1
    for i, sim in enumerate(sims):   # the final instant, as the vehicle path sees it
        tr = sim.truth()
        recs[i].add(tr.pos_I_m, tr.euler_rad, tr.vel_I_m_s)
    wall = (time.perf_counter() - t0) / max(1, len(rows))
    out = []
    for i, sim in enumerate(sims):
        metrics = recs[i].metrics()
        passed, reasons = maneuver_verdict(providers[i], metrics, events[i], stand)
        metrics.update(events[i])
        out.append({"passed": passed, "metrics": metrics, "reasons": reasons, "sim_time_s": sim.time_s,
                    "wall_s": wall, "tlog": None})
    return out
