"""The flight a log lacked: designed flights proposed for the effects it could not show (issue 26, item 1).

The excitation report (:func:`~sysid.discrepancy.excitation.excitation_report`) says, per candidate, the smallest
strength the flight could have shown (``s_min``, a fraction of the file's strength, with 95 % power). Where that
is above :data:`TARGET_STRENGTH`, :func:`propose_flight` searches a small family of designed flights
(:class:`control.flightplan.DesignedFlight`) for the cheapest one whose *predicted* ``s_min`` is at or below it:

* predicted = the plan flown in simulation on the model the workflow ends with (``Result.params_out``: the given
  model with what was named; never a truth, which the proposer does not know), with the tracker noise set to the
  log's measured noise floor (the final model's held-out residual, as the report measures it), then prepared,
  replayed and reported exactly as the workflow does on a log (:func:`~sysid.discrepancy.replay.prepare`,
  :func:`~sysid.discrepancy.replay.replay`, :func:`~sysid.discrepancy.excitation.excitation_report`, the
  workflow's options);
* the family (:func:`ladder`): per kind of excitation the effect needs (:data:`KIND`) four plans in order of cost
  (:func:`plan_cost`: shorter first, then gentler), 30-180 s: fast straight legs (5-8 m/s, 25-40 m) for the drag
  and the wind; a hold over the take-off point with the 1x multisine for the tracker bias; a collective-heavy
  multisine up to 15 Hz for the collective compliance; 3-4x multisine sticks with the collective doubled again for
  the servos and the governor; 2-3x on the hover tour for the rest; all within the plan's limits
  (:mod:`control.flightplan`);
* at most :data:`MAX_PLANS` plans flown per effect; every plan flown is kept, and an effect takes a plan already
  flown for another effect when it reaches the target there and costs no more than its own next one; an effect
  alone on its plan then moves to another chosen plan that serves it too (fewer flights); an effect of a kind in
  :data:`OWN_LADDER` (the hover) takes only its own ladder's plans;
* an effect that no plan brings to the target gets the plan with the lowest ``s_min`` it saw, marked not reached.

:data:`TARGET_STRENGTH` is 0.5: a proposed flight must show the effect at half the file's strength (the low end of
the realistic ranges of ``experiments.discrepancy_cases.RANGES``) in 95 % of the noise draws; at the file's
strength that is a margin of 2. An effect is proposed for when the log's ``s_min`` is above that target (the
one-axis servo-delay variants excepted: the all-axes delay's flight serves them), and so is each member of a
look-alike pair the workflow could not tell apart (``Result.lookalikes`` not decided), on the model before the
naming, where the report's nearest-candidate bound is the pair's separation.

Files (:func:`write_proposals`, the command's ``--propose-flight FILE``): one plan per distinct flight, ``FILE``,
then ``FILE-2``, ``FILE-3``... (:func:`plan_paths`), each with its human summary ``FILE.txt`` (:func:`summary`).
docs/discrepancy.md, "Designed flights: missed, proposed, flown, named", has the measured loop.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from control.flightplan import DesignedFlight, Excitation, Leg, describe, fly_plan
from sitl.errors import HeliSitlError
from sysid.discrepancy.candidates import EXCITED_BY, candidates, split_variants
from sysid.discrepancy.data import DiscrepancyError, FlightData
from sysid.discrepancy.excitation import excitation_report, flight_excitation, flight_phrase
from sysid.discrepancy.replay import prepare, replay, sampled_mask, subset
from sysid.discrepancy.statistics import heldout_noise_floor

__all__ = ["KIND", "MAX_PLANS", "OWN_LADDER", "Proposal", "TARGET_STRENGTH", "check_plan_path", "ladder",
           "log_noise_floor", "plan_cost", "plan_paths", "predict", "propose_flight", "summary", "write_proposals"]

#: A proposed flight must show the effect at this fraction of the file's strength (95 % power, as ``s_min``).
TARGET_STRENGTH = 0.5
#: At most this many plans flown (in simulation) per effect.
MAX_PLANS = 5
#: The manoeuvre module's default multisine peaks per axis (``scenarios.maneuvers.DEFAULT_AMPLITUDE``, which this
#: layer may not import): the experiments' "1x".
BASE_AMPLITUDE = {"roll": 0.08, "pitch": 0.08, "yaw": 0.15, "heave": 0.04}
#: The hover tour (``experiments.discrepancy_flights.TOUR``): (hold s, north m, east m, skid height m, speed m/s).
HOVER_TOUR = ((3.0, 0.0, 0.0, 0.6, 0.6), (3.0, 4.0, 0.0, 0.6, 1.2), (3.0, 4.0, 0.0, 0.35, 0.6),
              (3.0, 0.0, 0.0, 0.35, 1.2), (3.0, 0.0, 3.0, 1.2, 1.2), (3.0, 0.0, 0.0, 0.4, 1.2),
              (3.0, -3.0, 0.0, 0.9, 1.2), (3.0, 0.0, -3.0, 0.4, 1.2), (3.0, 0.0, 0.0, 0.8, 1.2))
#: What each effect needs from a flight: "speed" (fast straight legs), "compliance" (fast collective), "load"
#: (fast stick motion on every axis), "hover" (a long hold over one point), "tour" (the hover tour with stronger
#: sticks). Effects not listed: "tour".
KIND = {"fuselage_drag": "speed", "wind": "speed", "collective_compliance": "compliance", "servo_delay": "load",
        "servo_dynamics": "load", "rotor_speed": "load", "sensor_bias": "hover"}
#: Kinds whose effects take only plans of their own ladder, never one flown for another effect: the tracker bias
#: is predicted as well on the fast legs as on the hover (s_min 0.36 and 0.43 in 120 s, docs seed 7300), but
#: named there on 6 of the 10 docs seeds against 10 of 10 (docs/discrepancy.md, "Designed flights").
OWN_LADDER = ("hover",)
#: Take-off and cruise skid height of the plans, m.
HEIGHT_M = 0.8


def _amplitude(scale: float, heave: float = 1.0) -> dict:
    a = {ax: round(scale * v, 4) for ax, v in BASE_AMPLITUDE.items()}
    a["heave"] = round(a["heave"] * heave, 4)
    return a


def _tour_plan(duration_s: float, scale: float, heave: float = 1.0, f_max_hz: float = 8.0, seed: int = 0):
    legs = tuple(Leg(*g) for g in HOVER_TOUR)
    return DesignedFlight(duration_s, 0.6, legs, True, Excitation(_amplitude(scale, heave), f_max_hz=f_max_hz,
                                                                  seed=seed))


def _speed_plan(duration_s: float, speed_m_s: float, leg_m: float, seed: int = 0):
    """Straight legs of ``leg_m`` north and back and 0.6 of it east and back at ``speed_m_s`` (0.8 of it east), a
    2 s hold at each end, the 1x multisine on top; repeated."""
    h = HEIGHT_M
    side, v_side = round(0.6 * leg_m, 1), round(0.8 * speed_m_s, 1)
    legs = (Leg(2.0, leg_m, 0.0, h, speed_m_s), Leg(2.0, 0.0, 0.0, h, speed_m_s),
            Leg(2.0, 0.0, side, h, v_side), Leg(2.0, 0.0, 0.0, h, v_side),
            Leg(2.0, -leg_m, 0.0, h, speed_m_s), Leg(2.0, 0.0, 0.0, h, speed_m_s),
            Leg(2.0, 0.0, -side, h, v_side), Leg(2.0, 0.0, 0.0, h, v_side))
    return DesignedFlight(duration_s, h, legs, True, Excitation(_amplitude(1.0), seed=seed))


def _hover_plan(duration_s: float, seed: int = 0):
    """A hold over the take-off point at :data:`HEIGHT_M` (no legs), the 1x multisine on top."""
    return DesignedFlight(duration_s, HEIGHT_M, (), True, Excitation(_amplitude(1.0), seed=seed))


def ladder(kind: str, seed: int = 0) -> list:
    """The plans tried for an effect of ``kind`` (:data:`KIND`), cheapest first."""
    if kind == "hover":
        return [_hover_plan(d, seed) for d in (60.0, 90.0, 120.0, 180.0)]
    if kind == "speed":
        return [_speed_plan(60.0, 5.0, 25.0, seed), _speed_plan(90.0, 6.0, 30.0, seed),
                _speed_plan(120.0, 8.0, 40.0, seed), _speed_plan(180.0, 8.0, 40.0, seed)]
    if kind == "compliance":
        return [_tour_plan(30.0, 3.0, 2.0, 15.0, seed), _tour_plan(60.0, 3.0, 2.0, 15.0, seed),
                _tour_plan(120.0, 3.0, 2.0, 15.0, seed), _tour_plan(180.0, 3.0, 2.0, 15.0, seed)]
    if kind == "load":
        return [_tour_plan(60.0, 4.0, 2.0, 8.0, seed), _tour_plan(120.0, 3.0, 2.0, 8.0, seed),
                _tour_plan(120.0, 4.0, 2.0, 8.0, seed), _tour_plan(180.0, 4.0, 2.0, 8.0, seed)]
    return [_tour_plan(60.0, 2.0, 1.0, 8.0, seed), _tour_plan(120.0, 2.0, 1.0, 8.0, seed),
            _tour_plan(120.0, 3.0, 1.0, 8.0, seed), _tour_plan(180.0, 3.0, 1.0, 8.0, seed)]


def plan_cost(plan: DesignedFlight) -> tuple:
    """Shorter, then gentler (the largest multisine peak over the 1x one, the fastest leg)."""
    amp = max((plan.excitation.amplitude_of(ax) / BASE_AMPLITUDE[ax] for ax in BASE_AMPLITUDE), default=0.0)
    speed = max((g.speed_m_s for g in plan.legs), default=0.0)
    return (float(plan.duration_s), round(amp, 3), float(speed))


def _key(plan: DesignedFlight) -> str:
    d = plan.to_dict()
    return repr((d["duration_s"], d["takeoff_height_m"], d["legs"], d["excitation"], d["repeat_legs"]))


def log_noise_floor(res) -> tuple:
    """(position m, attitude deg): the log's measured noise floor, the mean over the channels of the final model's
    held-out residual (:func:`~sysid.discrepancy.statistics.heldout_noise_floor`, as the excitation report weighs
    it); the model's tracker noise for a channel the log does not measure."""
    prep, base = res.replays[-1]
    te = subset(np.flatnonzero(~prep.train & base.ok), prep.options.max_eval_horizons)
    p = res.params_out
    pos, att = float(p["sensors.position_noise_m"]), float(p["sensors.attitude_noise_deg"])
    if te.size < 3:
        return pos, att
    fl = heldout_noise_floor(prep, base.residual(prep)[te], sampled_mask(prep, te))
    if np.all(np.isfinite(fl[:3])):
        pos = float(np.mean(fl[:3]))
    if np.all(np.isfinite(fl[3:])):
        att = math.degrees(float(np.mean(fl[3:])))
    return pos, att


def predict(model, plan: DesignedFlight, noise: tuple, options=None, seed: int = 0, executor=None,
            meta=None, attitude_only: bool = False) -> tuple:
    """(excitation report, flight excitation) of ``plan`` flown on ``model`` with the tracker noise ``noise``
    (position m, attitude deg) and reported as the workflow reports a log. ``meta``: the log's FlightData meta
    entries carried over (an estimator's floor); ``attitude_only``: the position left out, as the log has none."""
    sim = model.with_values({"sensors.position_noise_m": noise[0], "sensors.attitude_noise_deg": noise[1]})
    f = fly_plan(sim, plan, seed=seed)
    data = FlightData(f["t_s"], f["sticks"], None if attitude_only else f["pos_I_m"], f["euler_rad"], f["armed"],
                      meta={"source": "sysid.discrepancy.propose.predict", **(meta or {})})
    prep = prepare(data, model, options)
    base = replay(prep, model, executor=executor)
    return excitation_report(prep, base, model, executor), flight_excitation(prep)


@dataclass
class Proposal:
    """A designed flight proposed for one effect, with what it is predicted to show."""

    candidate: str              # the excitation report's label
    name: str                   # the effect
    plan: DesignedFlight
    strength_min: float         # predicted s_min on the plan (fraction of the file's strength)
    strength_min_log: float     # s_min on the log
    parameters: dict            # the strength parameters at the file's values
    minimum: dict               # ... at the predicted s_min: the smallest values the plan would show
    reached: bool               # strength_min <= the target
    reason: str
    plans_flown: int
    file: str | None = None     # where the plan was written (the command)
    flight: dict = field(default_factory=dict)   # what the plan does (flight_excitation of its simulation)

    def to_dict(self) -> dict:
        return {"candidate": self.candidate, "name": self.name, "file": self.file,
                "strength_min": _finite(self.strength_min), "strength_min_log": _finite(self.strength_min_log),
                "target": TARGET_STRENGTH, "reached": self.reached, "parameters": self.parameters,
                "minimum": {k: _finite(v) for k, v in self.minimum.items()}, "reason": self.reason,
                "plans_flown": self.plans_flown, "duration_s": self.plan.duration_s, "flight": self.flight}


def _finite(v):
    return float(v) if v is not None and math.isfinite(v) else None


def _needs(entry, target: float) -> bool:
    return entry.error is None and entry.strength_min is not None and entry.strength_min > target


def _plan_words(plan: DesignedFlight) -> str:
    ex = plan.excitation
    speed = max((g.speed_m_s for g in plan.legs), default=0.0)
    leg = max((math.hypot(g.north_m, g.east_m) for g in plan.legs), default=0.0)
    cyc = ex.amplitude_of("roll") / BASE_AMPLITUDE["roll"]
    col = ex.amplitude_of("heave") / BASE_AMPLITUDE["heave"]
    sticks = f"{cyc:g}x multisine sticks" + (f" (collective {col:g}x)" if abs(col - cyc) > 1e-9 else "")
    where = f"legs up to {leg:.0f} m at {speed:g} m/s" if leg > 0.0 else "a hover over the take-off point"
    return f"{plan.duration_s:g} s, {where}, {sticks} {ex.f_min_hz:g}-{ex.f_max_hz:g} Hz"


def _reason(entry, s_plan: float, plan, fx_log: dict, fx_plan: dict, reached: bool, target: float) -> str:
    kind = EXCITED_BY.get(entry.name, "")
    before = flight_phrase(kind, fx_log, most="up to")
    after = flight_phrase(kind, fx_plan, most="up to")
    head = f"{entry.candidate}: " + (f"{before} here" if before else "not shown here")
    head += f" (would need {entry.strength_min:.2g}x the file's strength"
    head += ", to be told from " + entry.nearest + ")" if entry.limited_by == "nearest candidate" else ")"
    body = f"; this flight ({_plan_words(plan)}" + (f", {after}" if after else "") + ")"
    if entry.parameters:
        mins = " and ".join(f"{k.rsplit('.', 1)[1]} > {s_plan * v:.2g}" for k, v in entry.parameters.items())
        nom = ", ".join(f"{v:.2g}" for v in entry.parameters.values())
        tail = f": predicted {mins} would show (file's {nom})"
    else:
        tail = f": predicted to show at {s_plan:.2g}x the file's effect"
    if not reached:
        tail += f"; the best of the plans tried, short of the target {target:g}x"
    return head + body + tail


def _jobs(res, model, effects, target) -> list:
    """(model tag, model, the log's entry, look-alike text or None) per effect to propose for: the report's entries
    above ``target`` on the final model; and both members of each look-alike pair the workflow could not tell
    apart, on the model before the naming (where neither is on), whatever their ``s_min`` (the proposal must
    separate them: each at or below ``target`` with the nearest-candidate bound)."""
    first, _ = split_variants(candidates(model))
    heads = {c.label for c in first}
    jobs = [("final", model, e, None) for e in res.excitation.effects
            if e.candidate in heads and _needs(e, target) and (effects is None or e.name in effects)]
    labels = [ev.candidate.label for ev in res.named]
    for pair in res.lookalikes:
        if pair.decided or pair.names[0] not in labels:
            continue
        k = labels.index(pair.names[0])
        prep_k, base_k = res.replays[k]
        rep = excitation_report(prep_k, base_k, prep_k.params)
        for e in rep.effects:
            if e.candidate in pair.names and e.error is None and (effects is None or e.name in effects):
                jobs = [j for j in jobs if j[2].candidate != e.candidate]
                jobs.append((f"before {pair.names[0]}", prep_k.params, e, pair.text))
    return jobs


def propose_flight(res, data: FlightData, params=None, *, target: float = TARGET_STRENGTH,
                   max_plans: int = MAX_PLANS, seed: int = 0, effects=None, executor=None, progress=None) -> list:
    """Designed flights for the effects the flight of ``res`` (:func:`~sysid.discrepancy.workflow.run` on ``data``)
    could not show down to ``target`` x the file's strength, or could not tell from a look-alike
    (``res.lookalikes`` not decided); returns a list of :class:`Proposal` (one per effect; effects served by one
    plan share it, ``plan`` equal).

    ``params``: the model to fly the plans on (default ``res.params_out``, the given model with what the workflow
    named; a look-alike pair's on the model before its naming); ``seed``: the simulated tracker noise's and the
    plans' multisine phases; ``effects``: only these effect names (default: every one); ``executor``: the
    replays'. Nothing is written here.
    """
    say = progress or (lambda s: None)
    exc = res.excitation
    if exc is None or exc.error is not None:
        return []
    jobs = _jobs(res, params if params is not None else res.params_out, effects, target)
    if not jobs:
        return []
    noise = log_noise_floor(res)
    opt = res.prep.options
    meta = {k: data.meta[k] for k in ("estimator_floor",) if k in data.meta}
    flown = {}   # (model tag, plan key) -> (plan, {label: ExcitationEntry} or None, flight excitation)

    def fly(tag, model, plan):
        k = (tag, _key(plan))
        if k not in flown:
            try:
                rep, fx = predict(model, plan, noise, opt, seed, executor, meta, bool(res.prep.attitude_only))
                flown[k] = (plan, {e.candidate: e for e in rep.effects if e.error is None}, fx)
            except (HeliSitlError, FloatingPointError, np.linalg.LinAlgError) as err:
                say(f"plan of {plan.duration_s:g} s not usable: {err}")
                flown[k] = (plan, None, {})
        return k

    def s_of(k, label):
        entries = flown[k][1]
        e = entries.get(label) if entries else None
        return e.strength_min if e is not None and e.strength_min is not None else math.inf

    picks = []   # per job: [the flown key chosen, plans flown for it]
    own = []     # per job: the plan keys it may take (None: any flown plan; OWN_LADDER: its ladder's)
    for tag, model, entry, _ in jobs:
        label = entry.candidate
        kind = KIND.get(entry.name, "tour")
        plans = ladder(kind, seed)[:max_plans]
        mine_only = {(tag, _key(p)) for p in plans} if kind in OWN_LADDER else None
        own.append(mine_only)
        chosen, n_flown = None, 0
        for plan in plans:
            # a plan flown already (for another effect) that reaches the target and costs no more than this one
            done = sorted((k for k in flown if k[0] == tag and s_of(k, label) <= target
                           and (mine_only is None or k in mine_only)
                           and plan_cost(flown[k][0]) <= plan_cost(plan)), key=lambda k: plan_cost(flown[k][0]))
            if done:
                chosen = done[0]
                break
            n_flown += int((tag, _key(plan)) not in flown)
            k = fly(tag, model, plan)
            say(f"{label}: {_plan_words(plan)}: predicted s_min {s_of(k, label):.3g}")
            if s_of(k, label) <= target:
                chosen = k
                break
        if chosen is None:
            mine = [k for k in flown if k[0] == tag and (mine_only is None or k in mine_only)]
            chosen = min(mine, key=lambda k: (s_of(k, label), plan_cost(flown[k][0])))
        picks.append([chosen, n_flown])
    # fewer flights: an effect whose plan serves it alone moves to another chosen plan that reaches its target too
    for i in sorted(range(len(jobs)), key=lambda i: plan_cost(flown[picks[i][0]][0])):
        k_i, label = picks[i][0], jobs[i][2].candidate
        if s_of(k_i, label) > target or sum(pk[0] == k_i for pk in picks) > 1:
            continue
        others = sorted({pk[0] for pk in picks if pk[0] != k_i and pk[0][0] == k_i[0] and s_of(pk[0], label) <= target
                         and (own[i] is None or pk[0] in own[i])}, key=lambda k: plan_cost(flown[k][0]))
        if others:
            picks[i][0] = others[0]
    out = []
    for (_, _, entry, pair_text), (chosen, n_flown) in zip(jobs, picks, strict=True):
        label = entry.candidate
        plan, _, fx = flown[chosen]
        s = s_of(chosen, label)
        reached = s <= target
        minimum = {k: (s * v if math.isfinite(s) else None) for k, v in entry.parameters.items()}
        reason = _reason(entry, s, plan, exc.flight, fx, reached, target)
        if pair_text:
            reason = f"look-alike ({pair_text}); " + reason
        out.append(Proposal(label, entry.name, plan, s, entry.strength_min, dict(entry.parameters), minimum,
                            reached, reason, n_flown, flight=fx))
    # one plan per distinct flight, carrying every effect it serves and their predictions
    by_plan = {}
    for p in out:
        by_plan.setdefault(_key(p.plan), []).append(p)
    for ps in by_plan.values():
        predicted = {p.candidate: {"strength_min": _finite(p.strength_min), "parameters": p.minimum,
                                   "strength_min_log": _finite(p.strength_min_log), "target": target,
                                   "reached": p.reached, "reason": p.reason}
                     for p in ps}
        names = tuple(dict.fromkeys(p.name for p in ps))
        plan = replace(ps[0].plan, effects=names, predicted=predicted,
                       purpose=f"reveal {', '.join(names)} down to {target:g}x the file's strength "
                               "(heli-sitl discrepancy --propose-flight)")
        for p in ps:
            p.plan = plan
    return out


# ------------------------------------------------------------------------------
# Files (the command's --propose-flight FILE)
# ------------------------------------------------------------------------------

def plan_paths(path, n: int) -> list:
    """Where ``n`` distinct plans go: ``FILE`` for the first, then ``FILE`` with ``-2``, ``-3``... before its
    suffix (``plan.json``, ``plan-2.json``); each with its summary ``FILE.txt`` beside (:func:`summary`)."""
    p = Path(path)
    return [p] + [p.with_name(f"{p.stem}-{i}{p.suffix}") for i in range(2, n + 1)]


def check_plan_path(path, inputs=()) -> None:
    """Raise DiscrepancyError (one line) unless a plan can be written at ``path`` (before the analysis): not a
    directory, not an input, its directory existing and writable."""
    p = Path(path)
    if p.is_dir():
        raise DiscrepancyError(f"--propose-flight {p}: is a directory; give a file name (e.g. {p / 'plan.json'})")
    protected = {os.path.realpath(str(q)) for q in inputs if q is not None}
    if os.path.realpath(str(p)) in protected:
        raise DiscrepancyError(f"--propose-flight {p}: is an input file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise DiscrepancyError(f"--propose-flight {p}: no such directory {parent}")
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".write_check_")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise DiscrepancyError(f"--propose-flight {p}: cannot write in {parent} ({exc.strerror or exc})") from None


def summary(plan: DesignedFlight, proposals: list) -> str:
    """The human-readable summary written beside a plan: :func:`control.flightplan.describe` and, per effect, why."""
    lines = [describe(plan).rstrip("\n"), "", "Why this flight:"]
    lines += [f"   - {p.reason}" for p in proposals]
    return "\n".join(lines) + "\n"


def write_proposals(proposals: list, path) -> list:
    """Write each distinct plan of ``proposals`` (:func:`plan_paths`) and its summary ``FILE.txt``; sets each
    proposal's ``file``; returns the plan paths written."""
    by_plan = {}
    for p in proposals:
        by_plan.setdefault(_key(p.plan), []).append(p)
    written = []
    for target, ps in zip(plan_paths(path, len(by_plan)), by_plan.values(), strict=True):
        try:
            ps[0].plan.save(target)
            Path(str(target) + ".txt").write_text(summary(ps[0].plan, ps), encoding="utf-8")
        except OSError as exc:
            raise DiscrepancyError(f"--propose-flight {target}: cannot write it ({exc.strerror or exc})") from None
        for p in ps:
            p.file = str(target)
        written.append(str(target))
    return written
