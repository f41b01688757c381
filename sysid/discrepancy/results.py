"""The workflow's typed results, its verdict in words and its JSON document (``discrepancy.json``).

Each stage returns a dataclass: :class:`Evaluation` (one candidate scored on one horizon length),
:class:`CandidateFit`, :class:`Comparison`, :class:`Localisation`, :class:`SparseFit`, :class:`ExcitationReport`
(of :class:`ExcitationEntry`), :class:`BaseModelCheck` (of :class:`BaseModelPass`), :class:`RankingEntry`,
:class:`Unexplained`, and the whole run a :class:`Result`. ``to_dict()`` gives each as the JSON record of
``docs/discrepancy.md`` (same keys, same order); :meth:`Result.to_json` the whole document. The per-channel
statistics (:func:`sysid.discrepancy.statistics.channel_metrics`), the windows, bands and input correlations and
the sparse-regression terms stay plain records keyed by channel or field, as the JSON holds them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from sitl.params import Params
from sysid.discrepancy.candidates import Candidate
from sysid.discrepancy.replay import Prepared

__all__ = ["BaseModelCheck", "BaseModelPass", "CandidateFit", "Comparison", "Evaluation", "ExcitationEntry",
           "ExcitationReport", "HeldOutResiduals", "Localisation", "RankingEntry", "Record", "Result", "SparseFit",
           "Unexplained", "describe", "misspecified_text", "verdict"]


def _empty():
    return np.zeros(0)


class Record:
    """A result whose JSON record is its fields in order (:func:`dataclasses.asdict`)."""

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class HeldOutResiduals:
    """Residuals (measured - replayed) of the model before and after on the held-out horizons, (h, n, 6), and the
    horizons' start times (s): what the report plots."""

    before: np.ndarray
    after: np.ndarray
    t0_s: np.ndarray


@dataclass
class CandidateFit:
    """A candidate's parameters fitted on the training horizons (:func:`sysid.discrepancy.fit.fit_candidate`);
    ``params`` and ``horizon_s`` are set by the long-horizon refit (the model with the refitted values)."""

    theta: np.ndarray
    std: np.ndarray
    std_gauss_newton: np.ndarray | None
    std_sandwich: np.ndarray | None
    train_cost: float
    train_cost_per_obs: float
    params: Params | None = None
    horizon_s: float | None = None
    ground_std_m: float = 0.0              # the standard error of the flight's ground height (m)
    std_fit: np.ndarray | None = None      # the refit's own std, before the ground term
    std_ground: np.ndarray | None = None   # the ground height's share of ``std`` (refine_on_long_horizons)


@dataclass
class Comparison:
    """Per-channel before/after metrics of a model against the base replay on held-out horizons
    (:func:`sysid.discrepancy.scoring.compare_models`)."""

    channels: dict              # {channel: {"before": metrics, "after": metrics}}
    residuals: HeldOutResiduals


@dataclass
class Evaluation:
    """One candidate fitted and scored on one horizon length (:func:`sysid.discrepancy.scoring.evaluate_candidate`).

    A failed fit has ``error`` and no ``theta``; a fit that diverges on the held-out horizons has ``error``,
    ``theta`` and ``params``. A candidate the screening left out (``screened``) has its predicted score, z,
    parameters and channel z, and is not significant. The workflow sets the fields below ``residuals`` on the effect
    it names.
    """

    candidate: Candidate
    significant: bool = False
    score: float = -math.inf
    theta: np.ndarray = field(default_factory=_empty)
    std: np.ndarray = field(default_factory=_empty)
    t: float | None = None
    std_gauss_newton: np.ndarray | None = None
    std_sandwich: np.ndarray | None = None
    std_ground: np.ndarray | None = None   # the ground height's share of ``std`` (long-horizon refit)
    channel_z: dict | None = None          # {channel: held-out z of the gain on that channel}
    parameters_null: bool = False
    worse_channels: list = field(default_factory=list)
    t_required: float | None = None
    main_channel: str | None = None
    explained: float | None = None
    channels: dict = field(default_factory=dict)   # {channel: {"before": metrics, "after": metrics}}, held out
    params: Params | None = None           # the model with the candidate at its fitted values
    lost_horizons: int | None = None
    error: str | None = None
    residuals: HeldOutResiduals | None = None
    horizon_s: float | None = None         # the pass that named it
    fit_horizon_s: float | None = None     # the horizons its parameters were (re)fitted on
    pass_fit: dict | None = None           # the pass's own fit before the long-horizon refit
    channels_pass: dict | None = None      # the pass's channels before the report on long horizons
    report_horizon_s: float | None = None
    screened: bool = False                 # not fitted in full: score, t, theta, channel_z are the screening's
                                           # prediction (:func:`sysid.discrepancy.screen.screened_entry`)

    # zip(..., strict=False) over theta / std below: a candidate whose fit failed has them empty (and a screened
    # one an empty std), so its dicts are empty rather than an error
    def ranking_entry(self, horizon_s: float) -> RankingEntry:
        return RankingEntry(self.candidate.label, horizon_s, self.score, self.t, self.explained, self.main_channel,
                            self.significant, self.parameters_null, self.worse_channels,
                            {k: float(v) for k, v in zip(self.candidate.parameters, self.theta, strict=False)})

    def to_dict(self) -> dict:
        """The record of a named effect in ``discrepancy.json`` (``named_effects``)."""
        c = self.candidate
        pars = {k: float(v) for k, v in zip(c.parameters, self.theta, strict=False)}
        pars.update({k: v for k, v in c.fixed})
        unc = {k: float(s) for k, s in zip(c.parameters, self.std, strict=False)}
        grd = (dict.fromkeys(c.parameters) if self.std_ground is None
               else {k: float(g) for k, g in zip(c.parameters, self.std_ground, strict=False)})
        return {"name": c.name, "parameters": pars, "uncertainty": unc, "uncertainty_ground": grd, "score": self.score,
                "t": self.t, "horizon_s": self.horizon_s,
                "fit_horizon_s": self.fit_horizon_s if self.fit_horizon_s is not None else self.horizon_s,
                "main_channel": self.main_channel, "explained": self.explained,
                "description": describe(self), "channels": _clean(self.channels)}


@dataclass
class RankingEntry(Record):
    """One candidate's scores in one pass (``ranking`` of ``discrepancy.json``)."""

    candidate: str
    horizon_s: float
    score: float
    t: float | None
    explained: float | None
    main_channel: str | None
    significant: bool
    parameters_null: bool
    worse_channels: list
    parameters: dict


@dataclass
class Localisation:
    """Step 2 (:func:`sysid.discrepancy.localise.localise`): the residual per channel, window and band, its
    correlation with the sticks, and the channels flagged."""

    channels: dict             # {channel: metrics}
    windows: dict              # {channel: [{"t_start_s", "t_end_s", "excess_rms"}, ...]}
    bands: dict                # {channel: {"lo-hi Hz": power / noise floor}}
    input_correlation: dict    # {channel: {stick: {"max_abs_correlation", "lag_frames", "independent"}}}
    flagged: list
    horizons: int
    horizon_s: float
    attitude_only: bool = False
    unmeasured_channels: list | None = None

    def to_dict(self) -> dict:
        out = {"channels": self.channels, "windows": self.windows, "bands": self.bands,
               "input_correlation": self.input_correlation, "flagged": self.flagged, "horizons": self.horizons,
               "horizon_s": self.horizon_s}
        if self.attitude_only:
            out["attitude_only"] = True
            out["unmeasured_channels"] = self.unmeasured_channels
        return out


@dataclass
class SparseFit:
    """The sparse regression of the residual over the term library
    (:func:`sysid.discrepancy.terms.sparse_regression`)."""

    terms: list                # [{"channel", "acceleration", "variable", "coefficient", "units", "t"}, ...]
    equations: list
    heldout_rss_reduction: float
    top_correlations: list


@dataclass
class Unexplained(Record):
    """A channel still flagged after the last named effect, with its sparse-regression terms."""

    channel: str
    excess_rms: float
    noise_rms: float
    whiteness_p: float
    sparse_terms: list
    equations: list


@dataclass
class ExcitationEntry:
    """One candidate of the excitation report: the smallest strength the flight could have detected."""

    candidate: str             # the label
    name: str
    parameters: dict           # the strength parameters at the file's values
    gain_norm: float | None = None
    z_at_file_strength: float | None = None
    strength_min: float | None = None
    detectable_at_file_strength: bool | None = None
    minimum: dict | None = None
    text: str | None = None
    error: str | None = None
    limited_by: str | None = None   # the bound that set strength_min (docs/discrepancy.md, "Excitation report")
    nearest: str | None = None      # the candidate hardest to tell it from
    noise_spread: float | None = None  # the held-out z's noise along the effect over white noise's (>= 1;
                                       # excitation._spread)

    def to_dict(self) -> dict:
        out = {"candidate": self.candidate, "name": self.name, "parameters": self.parameters}
        if self.error is not None:
            out.update({"gain_norm": self.gain_norm, "strength_min": self.strength_min, "error": self.error})
        else:
            out.update({"gain_norm": self.gain_norm, "z_at_file_strength": self.z_at_file_strength,
                        "strength_min": self.strength_min,
                        "detectable_at_file_strength": self.detectable_at_file_strength, "minimum": self.minimum,
                        "limited_by": self.limited_by, "nearest": self.nearest, "noise_spread": self.noise_spread,
                        "text": self.text})
        return out


@dataclass
class ExcitationReport:
    """What this flight could have shown (:func:`sysid.discrepancy.excitation.excitation_report`); ``error`` when
    the report could not be made."""

    horizons: int = 0
    flight: dict = field(default_factory=dict)
    effects: list = field(default_factory=list)   # [ExcitationEntry]
    text: list = field(default_factory=list)
    definition: str = ""
    error: str | None = None

    def to_dict(self) -> dict:
        effects = [e.to_dict() for e in self.effects]
        if self.error is not None:
            return {"error": self.error, "effects": effects, "text": self.text}
        return {"horizons": self.horizons, "flight": self.flight, "effects": effects, "text": self.text,
                "definition": self.definition}


@dataclass
class BaseModelPass(Record):
    """The mis-specification statistic of the given model on one horizon length
    (:func:`sysid.discrepancy.workflow.base_model_check`)."""

    horizon_s: float
    statistic: float
    base_statistic: float
    channels: dict             # {attitude channel: base excess / noise floor}
    remaining: dict            # {attitude channel: the lowest gap the base model or a candidate leaves}
    worst_channel: str
    reduction: float
    best_candidate: str | None
    best_candidate_statistic: float | None
    named_here: bool


@dataclass
class BaseModelCheck(BaseModelPass):
    """The deciding pass of the check, its threshold and verdict, and every pass."""

    threshold: float = 1.0
    misspecified: bool = False
    passes: list = field(default_factory=list)    # [BaseModelPass]
    definition: str = ""


@dataclass
class Result:
    """The whole workflow on one flight (:func:`sysid.discrepancy.workflow.run`)."""

    named: list            # [Evaluation] of the named effects, in order
    unexplained: list      # [Unexplained]: flagged channels / sparse regression after the last named effect
    localisation: Localisation     # of the given model
    final_localisation: Localisation
    ranking: list          # per step: [RankingEntry]
    params_out: Params
    sparse: SparseFit | None
    prep: Prepared
    replays: list = field(default_factory=list)
    base_model: BaseModelCheck | None = None   # the mis-specification check of the given model
    excitation: ExcitationReport | None = None   # what this flight could have shown
    lookalikes: list = field(default_factory=list)   # [lookalike.Lookalike]: pairs within the score's noise
    proposals: list | None = None   # [propose.Proposal as dict]: designed flights (--propose-flight only)
    turbulence: object | None = None   # turbulence.TurbulenceFit of the final model (None: not tried)

    def to_json(self, params_out_path=None) -> dict:
        return {"named_effects": [ev.to_dict() for ev in self.named],
                "unexplained": _clean([u.to_dict() for u in self.unexplained]),
                "params_out": None if params_out_path is None else str(params_out_path),
                "verdict": verdict(self),
                "ranking": _clean([[e.to_dict() for e in step] for step in self.ranking]),
                "localisation": _clean(self.localisation.to_dict()),
                "final_localisation": _clean(self.final_localisation.to_dict()),
                "base_model": _clean(self.base_model.to_dict() if self.base_model is not None else None),
                "attitude_only": bool(self.prep.attitude_only),
                "excitation": _clean(self.excitation.to_dict() if self.excitation is not None else None),
                "lookalikes": _clean([r.to_dict() for r in self.lookalikes]),
                "turbulence": _clean(self.turbulence.to_dict() if self.turbulence is not None else None),
                **({} if self.proposals is None else {"proposals": _clean(self.proposals)})}


def describe(ev) -> str:
    """``ground effect: strength = 1.08 +- 0.03`` (physical names, units from the key)."""
    c = ev.candidate
    parts = [f"{k.rsplit('.', 1)[1]} = {v:.4g} +- {s:.2g}"
             for k, v, s in zip(c.parameters, ev.theta, ev.std, strict=True)]
    parts += [f"{k.rsplit('.', 1)[1]} = {v}" for k, v in c.fixed]
    return f"{c.name.replace('_', ' ')}: " + (", ".join(parts) if parts else "on")


def verdict(res: Result) -> str:
    tail = (" (attitude-only replay: the log has no position)" if getattr(res.prep, "attitude_only", False) else "")
    bm = res.base_model
    if bm and bm.misspecified:
        return misspecified_text(bm) + tail
    turb = res.turbulence if res.turbulence is not None and res.turbulence.named else None
    if not res.named and not res.unexplained and turb is None:
        return "no significant discrepancy" + tail
    # a named effect that look-alikes within the noise of its score could not be told from: all, with their fits
    declared = {}
    for r in res.lookalikes:
        if not r.decided:
            declared.setdefault(r.names[0], []).append(r)

    def part(ev):
        rs = declared.get(ev.candidate.label)
        if not rs:
            return describe(ev)
        return rs[0].text + "".join(f"; nor can it be told from {r.names[1]}: {r.fits[1]['description']} (score "
                                    f"{r.scores[1]:.4g})" for r in rs[1:])

    parts = [part(ev) for ev in res.named]
    parts += [turb.description()] if turb is not None else []
    if res.unexplained:
        parts.append("unexplained residual in " + ", ".join(u.channel for u in res.unexplained))
    return "; ".join(parts) + tail


def misspecified_text(bm: BaseModelCheck) -> str:
    """The plain-words verdict of a mis-specified base model (which channels, by how much)."""
    far = [c for c, v in bm.channels.items() if v is not None and v > bm.threshold]
    chans = ", ".join(f"{c} {bm.channels[c]:.1f}x" for c in far) or "attitude"
    best = bm.best_candidate
    closes = (f"; the best library effect for {bm.worst_channel} ({best}) still leaves "
              f"{bm.best_candidate_statistic:.1f}x" if best and bm.best_candidate_statistic is not None
              else f"; no library effect reduces {bm.worst_channel}")
    return (f"the base model is mis-specified: on {bm.horizon_s:g} s horizons its attitude error beyond the "
            f"tracker noise is {chans} the noise floor (statistic {bm.statistic:.2f}, threshold "
            f"{bm.threshold:g}){closes}; no effect named: the mass, inertias or rotor of the parameter file do not "
            "describe this helicopter (identify them first, e.g. heli-sitl identify)")


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, Candidate):
        return obj.label
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, Params):
        return None
    return obj
