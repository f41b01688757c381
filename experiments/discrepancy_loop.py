"""The designed-flight loop of the discrepancy workflow (issue 26, item 2): missed, proposed, flown, named.

A hidden effect is flown on the default 30 s hover tour, where the workflow misses it; the workflow's proposer
(:func:`sysid.discrepancy.propose.propose_flight`, which knows only the model and the log's noise floor) designs a
flight; that flight is flown with the SAME truth (:func:`control.flightplan.fly_plan`), and the workflow runs on
it again. :func:`run_loop` is a module-level function of one picklable argument (``(case, seed)``), so that seeds go
through any ``concurrent.futures``-style executor. The tests (``tests/experiments/test_discrepancy_loop.py``) and
the docs figure (``scripts/designed_flights.py``) use it on disjoint seeds.
"""

from __future__ import annotations

from dataclasses import replace

from sitl.params import load_params

#: The loop's cases: (POWER_EFFECTS name, strength, the candidate label that names it, or a tuple of labels that
#: each name it). Collective compliance and fuselage drag at the file's strength, servo delay, governor and tracker
#: bias at half of it (issue 26), the servo dynamics, a negative control; then the library's other effects at
#: the file's strength (the default flight names most of them; a miss gets its proposal like the others).
LOOP_CASES = {
    "collective_compliance": ("collective_compliance", 1.0, "collective_compliance"),
    "fuselage_drag": ("fuselage_drag", 1.0, "fuselage_drag"),
    "servo_delay": ("servo_delay", 0.5, "servo_delay (axes=all)"),
    "rotor_speed": ("rotor_speed", 0.5, "rotor_speed"),
    "sensor_bias": ("edit:tracker_bias", 0.5, "sensor_bias"),
    "servo_dynamics": ("servo_dynamics", 1.0, "servo_dynamics"),   # the look-alike of servo_delay
    "none": ("none", 1.0, None),
    "ground_effect": ("ground_effect", 1.0, "ground_effect"),
    "tail_gyro": ("tail_gyro", 1.0, "tail_gyro"),
    "motor_torque": ("motor_torque", 1.0, "motor_torque"),
    "hinge_offset": ("hinge_offset", 1.0, "hinge_offset"),
    "tail_side_force": ("tail_side_force", 1.0, "tail_side_force"),
    "flybar": ("flybar", 1.0, ("flybar (model=quasi_steady)", "flybar (model=first_harmonic)")),
    "wind": ("wind", 1.0, "wind"),
    "cyclic_delay": ("edit:cyclic_delay", 1.0, "servo_delay (axes=cyclic)"),
}


def case_labels(case: str) -> tuple:
    """The candidate labels that name a loop case's hidden effect (empty for the negative control)."""
    label = LOOP_CASES[case][2]
    return () if label is None else (label,) if isinstance(label, str) else tuple(label)


def loop_spec(case: str, seed: int, strength: float | None = None):
    """The CaseSpec of the default flight of a loop case: the detection-power cell's truth (at the case's strength,
    or ``strength``), on the 30 s hover tour."""
    from experiments.discrepancy_cases import power_spec

    name, s_case, _ = LOOP_CASES[case]
    return replace(power_spec(name, s_case if strength is None else strength, seed, "hold"), tour="hover",
                   duration_s=30.0)


def truth_params(spec):
    """The true parameters of a case (as :func:`experiments.discrepancy_cases.make_case` builds them)."""
    from experiments.discrepancy_cases import draw_truth

    vals = draw_truth(spec.effects, spec.seed)
    vals.update(dict(spec.truth_values))
    upd = {f"effects.{e}.enabled": True for e in spec.effects}
    upd.update(vals)
    return load_params().with_values(upd), vals


def true_strength(case: str, model, truth_vals, strength: float | None = None) -> float:
    """The hidden effect's strength in the excitation report's units (a fraction of the model file's): the cell's
    strength where it scales a slowness or softness (PowerEffect.powers), else truth / file of its first scaled
    parameter (the servo delay at half strength: tau 0.02 s of the file's 0.03 s, 0.67)."""
    from experiments.discrepancy_cases import POWER_EFFECTS

    name, s_case, _ = LOOP_CASES[case]
    strength = s_case if strength is None else strength
    pe = POWER_EFFECTS[name]
    if pe.powers or not pe.scaled:
        return float(strength)
    k = pe.scaled[0]
    return float(abs(truth_vals[k] / model[k]))


def _named(res, labels, truth_vals) -> dict:
    """The first named effect, whether it is one of ``labels`` (nothing, for none), and the z of its fitted values
    against the truth."""
    if not res.named:
        return {"named": None, "correct": not labels, "z": {}, "values": {}, "std": {}}
    ev = res.named[0]
    # strict=False: a failed fit's arrays are empty
    vals = {k: float(v) for k, v in zip(ev.candidate.parameters, ev.theta, strict=False)}
    std = {k: float(v) for k, v in zip(ev.candidate.parameters, ev.std, strict=False)}
    z = {k: (vals[k] - truth_vals[k]) / std[k] for k in vals
         if k in truth_vals and isinstance(truth_vals[k], float) and std.get(k)}
    return {"named": ev.candidate.label, "correct": ev.candidate.label in labels, "z": z, "values": vals, "std": std}


def _entry(report, labels) -> float | None:
    """An excitation report's s_min of the first of ``labels`` it has (None: no report, or none of them)."""
    return next((e.strength_min for e in (report.effects if report is not None else []) if e.candidate in labels),
                None)


def run_loop(job) -> dict:
    """``(case, seed)`` or ``(case, seed, strength)`` -> the loop's summary (picklable): the default flight's naming
    and s_min, the proposals, and the proposed flight's naming, z and s_min. ``strength``: the hidden effect's, in
    the detection-power grid's units (default: the case's)."""
    from control.flightplan import fly_plan
    from experiments.discrepancy_cases import make_case
    from sysid import discrepancy as D
    from sysid.discrepancy.propose import propose_flight

    case, seed = job[:2]
    _, strength, label = LOOP_CASES[case]
    labels = case_labels(case)
    strength = float(job[2]) if len(job) > 2 else strength
    spec = loop_spec(case, seed, strength)
    data0, model, truth_vals = make_case(spec)
    truth, _ = truth_params(spec)
    res0 = D.run(data0, model, max_effects=1)
    props = propose_flight(res0, data0, seed=seed, effects=(spec.effects[0],) if labels else None)
    out = {"case": case, "seed": seed, "strength": strength, "s_true": true_strength(case, model, truth_vals, strength),
           "label": label, "truth": truth_vals,
           # the report of res0 is on its final model
           "before": {**_named(res0, labels, truth_vals), "strength_min": _entry(res0.excitation, labels)},
           "proposals": [p.to_dict() for p in props], "after": None}
    mine = [p for p in props if p.candidate in labels] if labels else props[:1]
    if not mine:
        return out
    plan = mine[0].plan
    f = fly_plan(truth, plan, seed=seed + 1)
    data1 = D.FlightData(f["t_s"], f["sticks"], f["pos_I_m"], f["euler_rad"], f["armed"],
                         meta={"source": "experiments.discrepancy_loop", "seed": seed + 1})
    res1 = D.run(data1, model, max_effects=1)
    # the s_min of the proposed flight on the given model (the report of res1 is on the final model, which holds
    # the effect once named): the first pass, as power_prediction takes it
    prep1, base1 = res1.replays[0]
    rep1 = D.excitation_report(prep1, base1, model)
    out["after"] = {**_named(res1, labels, truth_vals), "strength_min": _entry(rep1, labels),
                    "predicted_strength_min": mine[0].strength_min, "duration_s": plan.duration_s,
                    "verdict": D.verdict(res1)}
    return out
