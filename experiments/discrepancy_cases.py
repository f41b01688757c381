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

#: Flights that make each effect observable (docs/discrepancy.md, "Excitation"): duration,
#: multisine scale and set-point tour. The default 30 s hover tour suffices for the others.
FLIGHTS = {
    "servo_delay": {"duration_s": 120.0, "excitation": 3.0, "tour": "hover"},
    "fuselage_drag": {"duration_s": 60.0, "excitation": 1.0, "tour": "fast"},
    "collective_compliance": {"duration_s": 120.0, "excitation": 3.0, "tour": "hover"},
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
    options: tuple = ()             # (name, value) pairs for sysid.discrepancy.Options


def draw_truth(effects, seed):
    """True parameter values of the hidden effects, drawn from :data:`RANGES`."""
    rng = np.random.default_rng(10_000 + seed)
    values = {}
    for eff in effects:
        for k, (lo, hi) in RANGES[eff].items():
            v = float(rng.uniform(lo, hi))
            if eff == "hinge_offset":
                v *= float(rng.choice([-1.0, 1.0]))
            values[f"effects.{eff}.{k}"] = v
    return values


def make_case(spec: CaseSpec):
    """(FlightData, model Params, truth values) of a case."""
    from experiments.discrepancy_flights import fly

    p = load_params()
    truth_vals = draw_truth(spec.effects, spec.seed)
    upd = {f"effects.{e}.enabled": True for e in spec.effects}
    upd.update(truth_vals)
    truth = p.with_values(upd)
    model = p.with_values({f"effects.{e}.enabled": False for e in spec.effects})
    dist = None
    if spec.disturbance == "pitch_moment_from_forward_speed":
        dist = _PitchFromSpeed(spec.disturbance_gain)
    elif spec.disturbance is not None:
        raise ValueError(f"unknown disturbance {spec.disturbance!r}")
    data = fly(truth, duration_s=spec.duration_s, seed=spec.seed, disturbance=dist, excitation=spec.excitation,
               tour=spec.tour)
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


def run_case(spec: CaseSpec) -> dict:
    """Run the workflow on a case; a small picklable summary."""
    from sysid import discrepancy as D

    data, model, truth_vals = make_case(spec)
    res = D.run(data, model, max_effects=spec.max_effects, options=D.Options(**dict(spec.options)))
    named = []
    for ev in res.named:
        c = ev["candidate"]
        mc = _main_channel(ev["channels"])
        b = ev["channels"][mc]["before"]
        a = ev["channels"][mc]["after"]
        drops = {}
        for ch, ba in ev["channels"].items():
            eb, ea = ba["before"]["excess_rms"], ba["after"]["excess_rms"]
            drops[ch] = 1.0 - ea / eb if eb > 0 else 0.0
        named.append({"name": c.name, "label": c.label, "main_channel": mc,
                      "parameters": {k: float(v) for k, v in zip(c.parameters, ev["theta"])},
                      "std": {k: float(s) for k, s in zip(c.parameters, ev["std"])},
                      "channels": ev["channels"],
                      "excess_before": b["excess_rms"], "excess_after": a["excess_rms"],
                      "rms_before": b["rms"], "rms_after": a["rms"], "drops": drops,
                      "score": ev["score"], "t": ev["t"]})
    return {"spec": spec, "truth": truth_vals, "named": named,
            "flagged": list(res.final_localisation["flagged"]),
            "unexplained": [u["channel"] for u in res.unexplained],
            "sparse_terms": (res.sparse or {}).get("terms", []),
            "verdict": D.verdict(res),
            "ranking": [{k: e[k] for k in ("candidate", "score", "t", "explained", "main_channel", "parameters")}
                        for e in (res.ranking[0] if res.ranking else [])]}
