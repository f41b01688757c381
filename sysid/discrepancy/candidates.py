"""The candidates: every effect switched off in the parameters, and the tables that say how each is fitted,
tried and reported. A new discrepancy candidate is a new effect of :mod:`sitl.params` (it appears here by itself);
its special cases are entries in these tables."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from sitl.errors import HeliSitlError
from sitl.params import SPECS, Params, derived
from sysid.discrepancy.options import Options

__all__ = ["Candidate", "EXCITED_BY", "FITTED_PARAMETERS", "FIT_LOWER", "NOT_CANDIDATES", "PER_FLIGHT_STARTS",
           "SAME_MECHANISM", "STRENGTH_PARAMETERS", "TIED_PARAMETERS", "VARIANTS", "candidates", "params_for",
           "split_variants", "start_points", "variants_to_try"]


@dataclass(frozen=True)
class Candidate:
    """An effect that is off in the parameters: its name, fitted parameters, fixed settings."""

    name: str
    parameters: tuple        # dotted names of the continuous parameters to fit
    fixed: tuple = ()        # (dotted name, value) set as given (e.g. the flybar model)

    @property
    def label(self) -> str:
        fx = ", ".join(f"{k.rsplit('.', 1)[1]}={v}" for k, v in self.fixed)
        return self.name + (f" ({fx})" if fx else "")


#: Effects that are no candidate: what they change is not in the replayed outputs (the IMU streams), or it is
#: on the measurement side, which the replay of the rigid body does not model (docs/discrepancy.md, "Candidates").
NOT_CANDIDATES = {
    "vibration": "acts on the IMU streams only; the workflow replays the tracker position and attitude",
}
#: Effects fitted on a subset of their parameters (the rest kept at the file's values): the steady wind is a
#: per-flight horizontal vector; its turbulence is a random process that a deterministic replay cannot fit, and a
#: vertical wind in the hover is indistinguishable from a thrust error (it absorbed a 20 % smaller rotor).
FITTED_PARAMETERS = {
    "wind": ("effects.wind.north_m_s", "effects.wind.east_m_s"),
    # a misaligned tracker: its roll and pitch bias tilt the readings against the thrust the model needs; a yaw
    # bias and a position offset are constant shifts that every horizon's fitted initial states absorb
    "sensor_bias": ("effects.sensor_bias.roll_bias_deg", "effects.sensor_bias.pitch_bias_deg"),
    # the governor's stiffness (the speed change per unit of load torque, 1/K_gov) is what collective changes show;
    # its set speed follows it (TIED_PARAMETERS), the inertia, motor lag and torque limit stay at the file's values
    "rotor_speed": ("effects.rotor_speed.governor_gain_Nm_s_per_rad",),
    # a second-order servo per axis at the file's damping; the rate limits stay at the file's values: behind a 5 Hz
    # servo (peak speed 0.46 omega_n x the step) they bind only for steps beyond 7 mm of cyclic or 7 deg of collective
    # (docs/discrepancy.md, section 3), which no flight of a hover shows
    "servo_dynamics": ("effects.servo_dynamics.cyclic_bandwidth_hz", "effects.servo_dynamics.collective_bandwidth_hz",
                       "effects.servo_dynamics.tail_bandwidth_hz"),
}


#: Candidates whose values in the file are no prior for a flight: the steady wind is the flight's own, anything from
#: calm to a breeze, and the file's 3 m/s is only where it is when switched on. Their screening and their fit start
#: from the file's values and from these multiples of them, and go on from the start that fits the training
#: horizons better. From 3 m/s alone, a 0.75 m/s wind in a hover ended in a local minimum (north -0.27, east
#: -1.21 m/s), and on 2 s horizons the screening's linear step from 3 m/s predicted a loss, so no fit was made.
PER_FLIGHT_STARTS = {"wind": (0.25,)}


def start_points(cand: "Candidate", theta0) -> list:
    """The parameter vectors a candidate's screening and fit start from: ``theta0`` (the file's values), then the
    :data:`PER_FLIGHT_STARTS` multiples of it (unclipped)."""
    return [theta0] + [theta0 * f for f in PER_FLIGHT_STARTS.get(cand.name, ())]


def candidates(params: Params) -> list[Candidate]:
    """Every effect of the ``[effects]`` table that is off, with its physical parameters
    (except :data:`NOT_CANDIDATES`; :data:`FITTED_PARAMETERS` restricts the fitted ones)."""
    out = []
    for name in params.effect_names():
        if params.effect_enabled(name) or name in NOT_CANDIDATES:
            continue
        pars = params.effect_parameters(name)
        cont = tuple(k for k, v in pars.items() if SPECS[k].kind == "float"
                     and (name not in FITTED_PARAMETERS or k in FITTED_PARAMETERS[name]))
        choices = [(k, SPECS[k].kind[7:].split("|")) for k in pars if SPECS[k].kind.startswith("choice:")]
        if choices:
            (key, opts), = choices[:1]
            for o in opts:
                out.append(Candidate(name, cont, ((key, o),)))
        else:
            out.append(Candidate(name, cont))
    return out


#: Effects whose choice variants are one mechanism at two fidelities (the flybar's quasi-steady and first-harmonic
#: models): naming either names the effect, so the excitation report does not ask a flight to tell them apart.
SAME_MECHANISM = ("flybar",)


#: Candidates tried only when their family's first member shows something: the one-axis servo delays after the
#: all-axes one (a delay on some servos also shows, in part, as a delay on all four). Saves three fits per pass.
VARIANTS = {"servo_delay": ("effects.servo_delay.axes", "all")}


def split_variants(cands: list) -> tuple[list, list]:
    """(candidates to try first, variants tried only when their family's first member shows something)."""
    first, variants = [], []
    for c in cands:
        fam = VARIANTS.get(c.name)
        (variants if fam and dict(c.fixed).get(fam[0]) != fam[1] else first).append(c)
    return first, variants


def variants_to_try(evs: list, variants: list, opt: Options) -> list:
    """The variants whose family's first member improved some held-out channel by ``opt.variant_gate_z``: a delay
    on the cyclic alone improves roll and pitch under the all-axes lag even where heave gets worse."""
    shown = {e.candidate.name for e in evs if max((e.channel_z or {}).values(), default=0.0) > opt.variant_gate_z}
    return [c for c in variants if c.name in shown]


def params_for(params: Params, cand: Candidate, theta) -> Params:
    upd = {f"effects.{cand.name}.enabled": True}
    upd.update(dict(cand.fixed))
    upd.update({k: float(v) for k, v in zip(cand.parameters, theta, strict=True)})
    if cand.name in TIED_PARAMETERS:
        upd.update(TIED_PARAMETERS[cand.name](params, upd))
    return params.with_values(upd, source="fitted by heli-sitl discrepancy")


@functools.lru_cache(maxsize=8)
def _hover_collective_deg(params: Params) -> float:
    from sitl.trim import trim_hover  # start-up time: numba, scipy

    return float(trim_hover(params).commands[2])


def _governor_setpoint_tied(params: Params, upd: dict) -> dict:
    """The rotor_speed candidate's set speed: the one at which the fitted governor gain holds the hover rotor speed
    of the file's governor (:func:`sitl.governor.setpoint_for_hover_speed`), so that the candidate changes how the
    speed responds to load, not the hover trim (which the file's thrust and the fitted initial states take up)."""
    from sitl.governor import governor_equilibrium, setpoint_for_hover_speed  # start-up time: numba, scipy

    key = "effects.rotor_speed.governor_gain_Nm_s_per_rad"
    if key not in upd:
        return {}
    try:
        d_o = _hover_collective_deg(params.with_values({"effects.rotor_speed.enabled": False}))
    except HeliSitlError:
        return {}
    Om0 = derived(params)["Omega_rad_s"]
    K_m = params["effects.motor_torque.K_m_Nm_per_deg"]
    Om_hover, _ = governor_equilibrium(d_o, Om0, params["effects.rotor_speed.setpoint_rpm"] * 2 * math.pi / 60,
                                       params[key], params["effects.rotor_speed.torque_max_Nm"], K_m)
    Om_set = setpoint_for_hover_speed(Om_hover, d_o, Om0, upd[key], K_m)
    return {"effects.rotor_speed.setpoint_rpm": Om_set * 60 / (2 * math.pi)}


#: Parameters that follow a candidate's fitted ones (a function (model params, update) -> more updates).
TIED_PARAMETERS = {"rotor_speed": _governor_setpoint_tied}


#: Lower limits of fitted time constants above the schema's: the replay's RK4 step (sim.dt_averaged_s, 5 ms)
#: is unstable for a first-order lag below 1.8 ms, and a lag under a quarter of the 20 ms frame does not show
#: (a servo_delay fitted on a flight without one ran to the schema's 1 ms and diverged on every held-out horizon).
FIT_LOWER = {"effects.servo_delay.tau_s": 0.005, "effects.rotor_speed.governor_tau_s": 0.005}


#: The flight variable that mainly excites each effect (for the plain-words excitation report).
EXCITED_BY = {
    "fuselage_drag": "speed", "wind": "speed", "ground_effect": "height", "tail_gyro": "yaw_rate",
    "motor_torque": "collective", "servo_delay": "stick_rate", "servo_dynamics": "stick_rate",
    "collective_compliance": "collective_rate", "hinge_offset": "cyclic", "flybar": "cyclic",
    "tail_side_force": "yaw_rate", "rotor_speed": "collective_rate",
}


#: The strength parameters of effects where the rule "null at zero" does not pick them: the servo delay's time
#: constant (its lower bound is 1 ms); none for the rotor speed and the servo dynamics (a governor, a rate limit and
#: a bandwidth are no strengths: they are reported switched on at the file's values).
STRENGTH_PARAMETERS = {
    "servo_delay": ("effects.servo_delay.tau_s",),
    "rotor_speed": (),
    "servo_dynamics": (),
}
