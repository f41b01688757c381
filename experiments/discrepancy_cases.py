"""Hidden-effect cases for the discrepancy workflow's tests, benchmark and documentation.

A case is a synthetic flight of the simulator with one (or more) effects switched on
at a strength drawn from a realistic range, and the model given to the workflow with
those effects switched off. :func:`run_case` is a module-level function of one
picklable argument so that seeds can go through any ``concurrent.futures``-style
executor (``executor.map(run_case, specs)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.params import load_params

#: Realistic ranges of the hidden effects' parameters (uniform draws). Sources:
#: the parameter file's values and their stated uncertainty (docs/discrepancy.md).
RANGES = {
    "ground_effect": {"strength": (0.6, 1.4)},
    "tail_gyro": {"K_g_Nms_per_rad": (0.25, 0.6)},
    "motor_torque": {"K_m_Nm_per_deg": (0.12, 0.24)},
    "hinge_offset": {"l_r_m": (0.005, 0.02)},          # sign drawn as well
    "tail_side_force": {},
    "flybar": {},
    "fuselage_drag": {"CdA_x_m2": (0.012, 0.03), "CdA_y_m2": (0.036, 0.09), "CdA_z_m2": (0.048, 0.12)},
    "servo_delay": {"tau_s": (0.02, 0.06)},
    "collective_compliance": {"K5_per_s": (20.0, 35.0), "K6_per_s2": (4000.0, 8000.0)},
}

#: The load flight: 120 s of the hover tour at 3x multisine and the collective multisine doubled again (peak 0.24
#: stick, 2.9 deg of blade pitch, 0.1-8 Hz). Fast collective changes load the governor faster than its 50 ms speed
#: loop follows, and drive the collective servo above its bandwidth, where a second-order servo and a first-order
#: lag part (docs/discrepancy.md, "Detection power").
LOAD_FLIGHT = {"duration_s": 120.0, "excitation": 3.0, "tour": "hover", "axis_scale": (("heave", 2.0),)}
#: Flights that make each effect observable (docs/discrepancy.md, "Excitation"): duration,
#: multisine scale and set-point tour. The default 30 s hover tour suffices for the others.
FLIGHTS = {
    "servo_delay": LOAD_FLIGHT,
    "fuselage_drag": {"duration_s": 60.0, "excitation": 1.0, "tour": "fast"},
    "collective_compliance": {"duration_s": 120.0, "excitation": 3.0, "tour": "hover"},
    "rotor_speed": LOAD_FLIGHT,
    "servo_dynamics": LOAD_FLIGHT,
}

#: The channel each effect mainly acts on (what the >= 50 % criterion is checked on).
EXPECTED_CHANNELS = {
    "ground_effect": ("heave",),
    "tail_gyro": ("yaw", "x", "y"),
    "motor_torque": ("yaw", "y", "roll"),
    "hinge_offset": ("pitch",),
    "tail_side_force": ("y", "roll"),
    "flybar": ("roll", "pitch"),
    "fuselage_drag": ("x", "y", "heave"),
    "servo_delay": ("roll", "pitch", "yaw", "heave"),
    "collective_compliance": ("heave",),
    "rotor_speed": ("yaw", "heave"),
    "servo_dynamics": ("roll", "pitch", "yaw", "heave"),
}


@dataclass(frozen=True)
class CaseSpec:
    effects: tuple = ()            # hidden effects (on in the truth, off in the model)
    seed: int = 0
    duration_s: float = 30.0
    max_effects: int = 1
    disturbance: str | None = None  # "pitch_moment_from_forward_speed" (outside the library)
    disturbance_gain: float = 0.1
    excitation: float = 1.0         # multisine scale (servo_delay needs 3)
    tour: str = "hover"             # "fast" for the fuselage drag
    axis_scale: tuple = ()          # (axis, factor) pairs: one axis's multisine scaled further (heave for the governor)
    f_max_hz: float = 8.0           # top of the multisine band
    options: tuple = ()             # (name, value) pairs for sysid.discrepancy.Options
    truth_values: tuple = ()        # (dotted name, value) pairs set in the truth after the draw (e.g. the axes
                                    # of a servo delay, a fixed strength)


def draw_truth(effects, seed):
    """True parameter values of the hidden effects, drawn from :data:`RANGES`."""
    rng = np.random.default_rng(10_000 + seed)
    values = {}
    for eff in effects:
        for k, (lo, hi) in RANGES.get(eff, {}).items():
            v = float(rng.uniform(lo, hi))
            if eff == "hinge_offset":
                v *= float(rng.choice([-1.0, 1.0]))
            values[f"effects.{eff}.{k}"] = v
    return values


def make_case(spec: CaseSpec):
    """(FlightData, model Params, truth values) of a case."""
    from experiments.discrepancy_flights import fly  # start-up time: numba, scipy

    p = load_params()
    truth_vals = draw_truth(spec.effects, spec.seed)
    upd = {f"effects.{e}.enabled": True for e in spec.effects}
    truth_vals.update(dict(spec.truth_values))
    upd.update(truth_vals)
    truth = p.with_values(upd)
    model = p.with_values({f"effects.{e}.enabled": False for e in spec.effects})
    dist = None
    if spec.disturbance == "pitch_moment_from_forward_speed":
        dist = _PitchFromSpeed(spec.disturbance_gain)
    elif spec.disturbance is not None:
        raise ValueError(f"unknown disturbance {spec.disturbance!r}")
    data = fly(truth, duration_s=spec.duration_s, seed=spec.seed, disturbance=dist, excitation=spec.excitation,
               tour=spec.tour, axis_scale=spec.axis_scale, f_max_hz=spec.f_max_hz)
    return data, model, truth_vals


class _PitchFromSpeed:
    """Pitch moment -k u_B (N m, u_B forward body speed): an effect outside the library."""

    def __init__(self, k):
        self.k = float(k)

    def __call__(self, truth):
        from sysid.discrepancy import inertial_to_body

        e = truth.euler_rad
        vb = inertial_to_body(np.array([e[0]]), np.array([e[1]]), np.array([e[2]]), truth.vel_I_m_s[None, :])[0]
        return (0.0, -self.k * vb[0], 0.0), (0.0, 0.0, 0.0)


def _main_channel(channels) -> str:
    """Channel with the largest fall of the excess mean square (noise units), as the workflow ranks them."""
    def red(c):
        b, a = channels[c]["before"], channels[c]["after"]
        return (b["excess_rms"] ** 2 - a["excess_rms"] ** 2) / max(b["noise_rms"] ** 2, 1e-300)
    return max(channels, key=red)


def _by_parameter(cand, values):
    """{dotted parameter name: value} of a candidate's per-parameter array (None stays None)."""
    # strict=False: the arrays of a candidate whose fit failed are empty (an empty dict, not an error)
    return None if values is None else {k: float(v) for k, v in zip(cand.parameters, values, strict=False)}


def run_case(spec: CaseSpec) -> dict:
    """Run the workflow on a case; a small picklable summary."""
    from sysid import discrepancy as D

    data, model, truth_vals = make_case(spec)
    res = D.run(data, model, max_effects=spec.max_effects, options=D.Options(**dict(spec.options)))
    named = []
    for ev in res.named:
        c = ev.candidate
        mc = _main_channel(ev.channels)
        b = ev.channels[mc]["before"]
        a = ev.channels[mc]["after"]
        drops = {}
        for ch, ba in ev.channels.items():
            eb, ea = ba["before"]["excess_rms"], ba["after"]["excess_rms"]
            drops[ch] = 1.0 - ea / eb if eb > 0 else 0.0
        named.append({"name": c.name, "label": c.label, "main_channel": mc,
                      "parameters": _by_parameter(c, ev.theta),
                      "std": _by_parameter(c, ev.std),
                      "std_gauss_newton": _by_parameter(c, ev.std_gauss_newton),
                      "std_sandwich": _by_parameter(c, ev.std_sandwich),
                      "channels": ev.channels,
                      "excess_before": b["excess_rms"], "excess_after": a["excess_rms"],
                      "rms_before": b["rms"], "rms_after": a["rms"], "drops": drops,
                      "score": ev.score, "t": ev.t})
    return {"spec": spec, "truth": truth_vals, "named": named,
            "flagged": list(res.final_localisation.flagged),
            "unexplained": [u.channel for u in res.unexplained],
            "sparse_terms": res.sparse.terms if res.sparse is not None else [],
            "verdict": D.verdict(res),
            "ranking": [{k: getattr(e, k) for k in ("candidate", "score", "t", "explained", "main_channel",
                                                    "parameters")}
                        for e in (res.ranking[0] if res.ranking else [])]}


# --------------------------------------------------------------------------
# Detection power (scripts/detection_power.py): every library effect and the data edits no single library
# effect of the all-axes kind produces, at multiples of a realistic strength
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class PowerEffect:
    """A hidden effect of the detection-power grid at 1x strength."""

    effect: str | None              # the effect switched on in the truth (off in the model); None: control
    values: tuple = ()              # (dotted name, 1x value) set in the truth
    scaled: tuple = ()              # dotted names multiplied by the strength factor (empty: 1x only)
    expected: tuple = ()            # candidate labels that count as the correct naming (empty: none exists)
    flight: tuple = ()              # CaseSpec fields of the designed flight (duration_s, excitation, tour, axis_scale)
    powers: tuple = ()              # (dotted name, p): that scaled value goes as strength**p (default p = 1), e.g.
    #                                 a bandwidth as 1/strength: a stronger servo effect is a slower servo


def _fx(effect, **kw):
    return tuple((f"effects.{effect}.{k}", v) for k, v in kw.items())


_NO_GUSTS = _fx("wind", sigma_u_m_s=0.0, sigma_v_m_s=0.0, sigma_w_m_s=0.0)
_SERVO_DYN_OFF = _fx("servo_dynamics", cyclic_rate_max_m_s=10.0, collective_rate_max_deg_s=5000.0,
                     tail_rate_max_deg_s=5000.0, cyclic_bandwidth_hz=50.0, collective_bandwidth_hz=50.0,
                     tail_bandwidth_hz=50.0)
_SERVO_BANDWIDTHS = tuple(f"effects.servo_dynamics.{a}_bandwidth_hz" for a in ("cyclic", "collective", "tail"))
#: 1x: the middle of :data:`RANGES` for the paper's effects, the parameter file's values for the new ones.
POWER_EFFECTS = {
    "none": PowerEffect(None),
    "ground_effect": PowerEffect("ground_effect", _fx("ground_effect", strength=1.0),
                                 ("effects.ground_effect.strength",), ("ground_effect",)),
    "tail_gyro": PowerEffect("tail_gyro", _fx("tail_gyro", K_g_Nms_per_rad=0.4),
                             ("effects.tail_gyro.K_g_Nms_per_rad",), ("tail_gyro",)),
    "motor_torque": PowerEffect("motor_torque", _fx("motor_torque", K_m_Nm_per_deg=0.18),
                                ("effects.motor_torque.K_m_Nm_per_deg",), ("motor_torque",)),
    "hinge_offset": PowerEffect("hinge_offset", _fx("hinge_offset", l_r_m=0.0125), ("effects.hinge_offset.l_r_m",),
                                ("hinge_offset",)),
    "tail_side_force": PowerEffect("tail_side_force", (), (), ("tail_side_force",)),
    "flybar": PowerEffect("flybar", (), (), ("flybar (model=quasi_steady)", "flybar (model=first_harmonic)")),
    "fuselage_drag": PowerEffect("fuselage_drag", _fx("fuselage_drag", CdA_x_m2=0.021, CdA_y_m2=0.063, CdA_z_m2=0.084),
                                 tuple(f"effects.fuselage_drag.CdA_{a}_m2" for a in "xyz"), ("fuselage_drag",),
                                 (("duration_s", 60.0), ("tour", "fast"))),
    "servo_delay": PowerEffect("servo_delay", _fx("servo_delay", tau_s=0.04), ("effects.servo_delay.tau_s",),
                               ("servo_delay (axes=all)",), tuple(FLIGHTS["servo_delay"].items())),
    # strength: the linkage's softness; K6 (stiffness, rad/s^2 per rad) as 1/strength, K5 as 1/sqrt(strength) (the
    # damping ratio K5 / (2 sqrt(K6)) kept): 2x is a linkage of half the stiffness, natural frequency / sqrt(2)
    "collective_compliance": PowerEffect("collective_compliance",
                                         _fx("collective_compliance", K5_per_s=27.5, K6_per_s2=6000.0),
                                         ("effects.collective_compliance.K5_per_s",
                                          "effects.collective_compliance.K6_per_s2"),
                                         ("collective_compliance",), (("duration_s", 120.0), ("excitation", 3.0)),
                                         (("effects.collective_compliance.K5_per_s", -0.5),
                                          ("effects.collective_compliance.K6_per_s2", -1.0))),
    # the file's governor and servos (the values fitted are recorded, so that the table has their errors);
    # strength: the governor gain as 1/strength (2x: twice the speed droop under load; the set speed tied so that
    # the hover speed stays the file's, as the candidate ties it: sysid.discrepancy.candidates.TIED_PARAMETERS)
    "rotor_speed": PowerEffect("rotor_speed", _fx("rotor_speed", governor_gain_Nm_s_per_rad=0.3),
                               ("effects.rotor_speed.governor_gain_Nm_s_per_rad",), ("rotor_speed",),
                               tuple(FLIGHTS["rotor_speed"].items()),
                               (("effects.rotor_speed.governor_gain_Nm_s_per_rad", -1.0),)),
    "wind": PowerEffect("wind", _fx("wind", north_m_s=3.0) + _NO_GUSTS, ("effects.wind.north_m_s",), ("wind",)),
    # strength: the servos' slowness; each bandwidth as 1/strength
    "servo_dynamics": PowerEffect("servo_dynamics", _fx("servo_dynamics", cyclic_bandwidth_hz=5.0,
                                                        collective_bandwidth_hz=5.0, tail_bandwidth_hz=8.0),
                                  _SERVO_BANDWIDTHS, ("servo_dynamics",), tuple(FLIGHTS["servo_dynamics"].items()),
                                  tuple((k, -1.0) for k in _SERVO_BANDWIDTHS)),
    # edits of the data that the all-axes effects of the library do not produce
    "edit:cyclic_delay": PowerEffect("servo_delay", _fx("servo_delay", tau_s=0.08, axes="cyclic"),
                                     ("effects.servo_delay.tau_s",), ("servo_delay (axes=cyclic)",)),
    # strength: the rate limit and the lag's bandwidth as 1/strength (2x: half the rate, 1.5 Hz)
    "edit:rate_limit": PowerEffect("servo_dynamics", _SERVO_DYN_OFF + _fx("servo_dynamics", cyclic_rate_max_m_s=0.02),
                                   ("effects.servo_dynamics.cyclic_rate_max_m_s",), ("servo_dynamics",), (),
                                   (("effects.servo_dynamics.cyclic_rate_max_m_s", -1.0),)),
    "edit:lag_3hz": PowerEffect("servo_dynamics", _SERVO_DYN_OFF + _fx("servo_dynamics", cyclic_bandwidth_hz=3.0),
                                ("effects.servo_dynamics.cyclic_bandwidth_hz",),
                                ("servo_dynamics", "servo_delay (axes=cyclic)"),
                                (), (("effects.servo_dynamics.cyclic_bandwidth_hz", -1.0),)),
    "edit:gusty_wind": PowerEffect("wind", _fx("wind", north_m_s=3.0), ("effects.wind.north_m_s",), ("wind",)),
    # the file's Dryden gusts without a steady wind (issue 26: at 2x, named a steady wind of -2.2 m/s); the workflow
    # names them "turbulence" (sysid.discrepancy.turbulence), the wind's stochastic part
    "edit:turbulence": PowerEffect("wind", _fx("wind", north_m_s=0.0, east_m_s=0.0, sigma_u_m_s=0.6, sigma_v_m_s=0.6,
                                               sigma_w_m_s=0.3),
                                   tuple(f"effects.wind.sigma_{a}_m_s" for a in "uvw"), ("turbulence",)),
    "edit:tracker_bias": PowerEffect("sensor_bias", _fx("sensor_bias", roll_bias_deg=1.0, pitch_bias_deg=-1.0,
                                                        yaw_bias_deg=2.0, offset_north_m=0.02, offset_down_m=-0.05),
                                     tuple(f"effects.sensor_bias.{k}" for k in ("roll_bias_deg", "pitch_bias_deg",
                                                                                "yaw_bias_deg", "offset_north_m",
                                                                                "offset_down_m")),
                                     ("sensor_bias",)),
}


def power_spec(name: str, strength: float, seed: int, design: str) -> CaseSpec:
    """The CaseSpec of one cell of the detection-power grid. ``design``: "designed" (the effect's designed
    flight, :data:`FLIGHTS`), or "hold" (30 s plain hover with the multisine sticks)."""
    pe = POWER_EFFECTS[name]
    powers = dict(pe.powers)
    vals = tuple((k, v * strength ** powers.get(k, 1.0) if k in pe.scaled else v) for k, v in dict(pe.values).items())
    if pe.effect == "rotor_speed" and strength != 1.0:
        from sysid.discrepancy.candidates import TIED_PARAMETERS

        vals += tuple(TIED_PARAMETERS["rotor_speed"](load_params(), dict(vals)).items())
    flight = dict(pe.flight) if design == "designed" else {"tour": "hold"}
    return CaseSpec((pe.effect,) if pe.effect else (), seed=seed, truth_values=vals, **flight)


def run_power_case(job) -> dict:
    """One cell of the detection-power grid: ``(name, strength, seed, design)`` -> summary (picklable)."""
    from sysid import discrepancy as D

    name, strength, seed, design = job
    pe = POWER_EFFECTS[name]
    spec = power_spec(name, strength, seed, design)
    data, model, truth_vals = make_case(spec)
    res = D.run(data, model, max_effects=1)
    turb = res.turbulence if res.turbulence is not None and res.turbulence.named else None
    labels = [ev.candidate.label for ev in res.named] + (["turbulence"] if turb is not None else [])
    out = {"name": name, "strength": strength, "seed": seed, "design": design, "named": labels,
           "verdict": D.verdict(res), "unexplained": [u.channel for u in res.unexplained],
           "correct": bool(labels) and labels[0] in pe.expected, "false": bool(labels) and labels[0] not in pe.expected,
           "parameters": [], "predicted": None}
    if labels and labels[0] == "turbulence" and labels[0] in pe.expected:   # the gusts alone: their intensities
        from sysid.discrepancy.turbulence import INTENSITIES  # start-up time: numba, scipy

        for k, v, s in zip(INTENSITIES, turb.theta, turb.std, strict=True):
            if k in truth_vals:
                t = truth_vals[k]
                out["parameters"].append({"name": k, "truth": t, "value": float(v), "std": float(s),
                                          "error": float(v - t), "z": float((v - t) / s) if s > 0 else None})
    elif labels and labels[0] in pe.expected:
        ev = res.named[0]
        gn, sw = _by_parameter(ev.candidate, ev.std_gauss_newton), _by_parameter(ev.candidate, ev.std_sandwich)
        gr = _by_parameter(ev.candidate, ev.std_ground)
        for k, v, s in zip(ev.candidate.parameters, ev.theta, ev.std, strict=False):  # empty when the fit failed
            if k in truth_vals and isinstance(truth_vals[k], float):
                t = truth_vals[k]
                out["parameters"].append({"name": k, "truth": t, "value": float(v), "std": float(s),
                                          "std_gauss_newton": gn and gn[k], "std_sandwich": sw and sw[k],
                                          "std_ground": gr and gr[k],
                                          "error": float(v - t), "z": float((v - t) / s) if s > 0 else None})
        # "unexplained" on a channel that is fine after the naming: its held-out excess beyond the noise within
        # the flagging ratio (the workflow's own test for "nothing to flag"; issue 13: motor_torque named, and
        # "unexplained residual in roll, pitch, yaw, heave, x, y"); and, as before, on a channel whose excess fell
        ratio = D.Options().flag_excess_ratio
        fine = [c for c, ba in ev.channels.items()
                if ba["after"]["excess_rms"] <= ratio * ba["after"]["noise_rms"]]
        out["unexplained_on_fixed"] = sorted(set(fine) & set(out["unexplained"]))
        reduced = [c for c, ba in ev.channels.items() if ba["after"]["excess_rms"] < ba["before"]["excess_rms"]]
        out["unexplained_on_reduced"] = sorted(set(reduced) & set(out["unexplained"]))
    out["predicted"] = power_prediction(job, (data, model, truth_vals), res.replays[0])
    return out


def power_prediction(job, case=None, first=None) -> dict | None:
    """What the excitation report of the given model predicts for the hidden effect of one grid cell at its true
    strength: ``{"candidate", "strength_min", "s_true", "shows"}`` (None without an entry for it). ``case``: the
    cell's ``make_case`` (made here when not given); ``first``: the workflow's first pass, (prep, base) of the
    given model, on which the workflow's own report is made (prepared and replayed here when not given: the
    report does not feed the naming, so it can be renewed without the workflow,
    ``scripts/detection_power.py --renew-predictions``)."""
    from sysid import discrepancy as D

    name, strength, seed, design = job
    pe = POWER_EFFECTS[name]
    data, model, truth_vals = case if case is not None else make_case(power_spec(name, strength, seed, design))
    if first is None:
        prep0 = D.prepare(data, model)
        first = (prep0, D.replay(prep0, model))
    rep = D.excitation_report(*first, model)
    for e in rep.effects:
        if e.candidate in pe.expected and e.strength_min is not None:
            keys = [k for k in e.parameters if k in truth_vals and model[k]]
            if pe.powers and not name.startswith("edit:"):
                # the report's strength scales the effect's output change at its file values: the cell's strength
                # (an edit is not the candidate at another strength: its truth/model ratio, below)
                s_true = strength
            else:
                s_true = (truth_vals[keys[0]] / model[keys[0]]) if keys else 1.0
            return {"candidate": e.candidate, "strength_min": e.strength_min,
                    "s_true": float(abs(s_true)), "shows": bool(abs(s_true) >= e.strength_min)}
    return None
