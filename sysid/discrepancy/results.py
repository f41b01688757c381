"""The workflow's result, its verdict in words and its JSON document (``discrepancy.json``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl.params import Params
from sysid.discrepancy.candidates import Candidate
from sysid.discrepancy.replay import Prepared

__all__ = ["Result", "describe", "misspecified_text", "verdict"]


@dataclass
class Result:
    named: list            # evaluate_candidate dicts of the named effects, in order
    unexplained: list      # flagged channels / sparse regression after the last named effect
    localisation: dict     # of the given model
    final_localisation: dict
    ranking: list          # per step: candidate scores
    params_out: Params
    sparse: dict | None
    prep: Prepared
    replays: list = field(default_factory=list)
    base_model: dict | None = None   # the mis-specification check of the given model (:func:`base_model_check`)
    excitation: dict | None = None   # what this flight could have shown (:func:`excitation_report`)

    def to_json(self, params_out_path=None) -> dict:
        named = []
        for ev in self.named:
            c = ev["candidate"]
            pars = {k: float(v) for k, v in zip(c.parameters, ev["theta"])}
            pars.update({k: v for k, v in c.fixed})
            unc = {k: float(s) for k, s in zip(c.parameters, ev["std"])}
            named.append({"name": c.name, "parameters": pars, "uncertainty": unc, "score": ev["score"],
                          "t": ev["t"], "horizon_s": ev.get("horizon_s"),
                          "fit_horizon_s": ev.get("fit_horizon_s", ev.get("horizon_s")),
                          "main_channel": ev["main_channel"], "explained": ev["explained"],
                          "description": describe(ev), "channels": _clean(ev["channels"])})
        return {"named_effects": named, "unexplained": _clean(self.unexplained),
                "params_out": None if params_out_path is None else str(params_out_path),
                "verdict": verdict(self),
                "ranking": _clean(self.ranking), "localisation": _clean(self.localisation),
                "final_localisation": _clean(self.final_localisation), "base_model": _clean(self.base_model),
                "attitude_only": bool(self.prep.attitude_only), "excitation": _clean(self.excitation)}


def describe(ev) -> str:
    """``ground effect: strength = 1.08 +- 0.03`` (physical names, units from the key)."""
    c = ev["candidate"]
    parts = [f"{k.rsplit('.', 1)[1]} = {v:.4g} +- {s:.2g}" for k, v, s in zip(c.parameters, ev["theta"], ev["std"])]
    parts += [f"{k.rsplit('.', 1)[1]} = {v}" for k, v in c.fixed]
    return f"{c.name.replace('_', ' ')}: " + (", ".join(parts) if parts else "on")


def verdict(res: Result) -> str:
    tail = (" (attitude-only replay: the log has no position)" if getattr(res.prep, "attitude_only", False) else "")
    bm = res.base_model
    if bm and bm.get("misspecified"):
        return misspecified_text(bm) + tail
    if not res.named and not res.unexplained:
        return "no significant discrepancy" + tail
    parts = [describe(ev) for ev in res.named]
    if res.unexplained:
        parts.append("unexplained residual in " + ", ".join(u["channel"] for u in res.unexplained))
    return "; ".join(parts) + tail


def misspecified_text(bm: dict) -> str:
    """The plain-words verdict of a mis-specified base model (which channels, by how much)."""
    far = [c for c, v in bm["channels"].items() if v is not None and v > bm["threshold"]]
    chans = ", ".join(f"{c} {bm['channels'][c]:.1f}x" for c in far) or "attitude"
    best = bm.get("best_candidate")
    closes = (f"; the best library effect for {bm['worst_channel']} ({best}) still leaves "
              f"{bm['best_candidate_statistic']:.1f}x" if best and bm.get("best_candidate_statistic") is not None
              else f"; no library effect reduces {bm.get('worst_channel', 'it')}")
    return (f"the base model is mis-specified: on {bm['horizon_s']:g} s horizons its attitude error beyond the "
            f"tracker noise is {chans} the noise floor (statistic {bm['statistic']:.2f}, threshold "
            f"{bm['threshold']:g}){closes}; no effect named: the mass, inertias or rotor of the parameter file do not "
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
