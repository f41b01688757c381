"""Campaign specs: what to fly, what to disperse, and the run plan the seed fixes.

A spec is one TOML file (docs/campaigns.md has the full format)::

    [campaign]
    name = "gust"
    runs = 200
    seed = 1
    mode = "headless"            # or "mavlink": the real vehicle process and MAVSDK

    [flight]
    scenario = "gust"            # a scenario, or: maneuver = "3211:roll", pilot = "hover"

    [effects]
    flybar = true                # effects on or off for every run

    [wind]
    speed_m_s = 0.0              # steady wind, from from_deg (deg, clockwise from north)
    [gust]
    speed_m_s = 0.0              # a gust of wind for duration_s, at the scenario's gust time

    [dispersions]
    "body.I_xx_kg_m2" = { dist = "uniform", low = 0.8, high = 1.2, relative = true }
    "gust.speed_m_s"  = { dist = "uniform", low = 0.0, high = 3.0 }

    [record]
    tlog = false
    analysis = "none"            # or "identify", "discrepancy" (needs tlog = true)

Dispersions name a dotted model parameter (:data:`sitl.params.SPECS`) or one of the
campaign's own numbers (:data:`SETTINGS`). Distributions: ``normal`` (``mean``,
``sd``), ``uniform`` (``low``, ``high``), ``loguniform`` (``low``, ``high`` > 0) and
``list`` (``values``, drawn with equal probability); ``relative = true`` makes the
draw a factor on the nominal value.

The plan
--------
Row ``i`` draws each dispersed parameter from its own generator,
``numpy.random.default_rng([seed, i, crc32(name)])``, so a row depends only on the
seed, its index and that parameter's distribution (adding a dispersion does not
change the others' draws), and its run seed (sensor noise, multisine phases) is
``SeedSequence([seed, i]).generate_state(1)[0]``. There is no other randomness.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sitl.errors import HeliSitlError

#: Execution modes of a run.
MODES = ("headless", "mavlink")
#: Analyses of a run's tlog.
ANALYSES = ("none", "identify", "discrepancy")
#: Distributions of a dispersion and the keys each takes.
DISTRIBUTIONS = {"normal": ("mean", "sd"), "uniform": ("low", "high"), "loguniform": ("low", "high"),
                 "list": ("values",)}
#: The campaign's own settings (defaults), dispersible like model parameters.
SETTINGS = {
    "wind.speed_m_s": 0.0,        # steady wind speed, m/s
    "wind.from_deg": 0.0,         # direction the wind blows from, deg clockwise from north
    "gust.speed_m_s": 0.0,        # wind gust speed, m/s (on top of the steady wind)
    "gust.from_deg": 90.0,        # gust direction, deg clockwise from north (90: from the east, a side gust)
    "gust.duration_s": 0.5,       # how long the gust blows, s
    "gust.start_s": 10.0,         # gust start (manoeuvre flights; the gust scenario uses its own time), s
    "gust.moment_scale": 1.0,     # factor on the gust scenario's moment gust (SIM_DIST_MX/MY)
}
#: Physics of manoeuvre flights: ``vehicle`` (the headless MAVLink vehicle, can write a tlog)
#: or ``batch`` (:mod:`sitl.batch`, many helicopters per call; no tlog).
PHYSICS = ("auto", "vehicle", "batch")


class SpecError(HeliSitlError):
    """The campaign spec is malformed; the message names the key."""


@dataclass(frozen=True)
class Dispersion:
    """One dispersed parameter: ``name``, ``dist`` and its arguments."""

    name: str
    dist: str
    args: dict
    relative: bool = False

    def draw(self, rng: np.random.Generator, nominal):
        """One sample (a factor times ``nominal`` when ``relative``)."""
        a = self.args
        if self.dist == "normal":
            v = float(rng.normal(a["mean"], a["sd"]))
        elif self.dist == "uniform":
            v = float(rng.uniform(a["low"], a["high"]))
        elif self.dist == "loguniform":
            v = float(math.exp(rng.uniform(math.log(a["low"]), math.log(a["high"]))))
        else:
            v = a["values"][int(rng.integers(len(a["values"])))]
        if self.relative:
            v = float(v) * float(nominal)
        return v


@dataclass(frozen=True)
class Spec:
    """A validated campaign spec (see the module docs)."""

    name: str
    runs: int
    seed: int
    mode: str
    scenario: str | None
    maneuver: str | None
    pilot: str
    stand: str
    duration_s: float | None
    amplitude: float | None
    physics: str
    batch_size: int
    params_file: str | None
    effects: dict
    settings: dict
    dispersions: tuple
    tlog: bool
    analysis: str
    text: str = field(repr=False)

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()

    def with_runs(self, runs: int) -> "Spec":
        """The same spec with another number of runs (the plan's first rows do not change)."""
        if runs < 1:
            raise SpecError(f"runs must be >= 1, got {runs}")
        return replace(self, runs=int(runs))

    def uses_batch_physics(self) -> bool:
        """Whether manoeuvre flights go through :mod:`sitl.batch` (no tlog, built-in pilot, headless)."""
        if self.maneuver is None and self.scenario is not None:
            return False
        if self.physics == "batch":
            return True
        return self.physics == "auto" and self.mode == "headless" and not self.tlog and self.pilot == "hover"


def _table(doc, key, where="spec") -> dict:
    v = doc.get(key, {})
    if not isinstance(v, dict):
        raise SpecError(f"{where}: [{key}] must be a table")
    return v


def _unknown(table: dict, allowed, where: str) -> None:
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise SpecError(f"{where}: unknown key(s) {', '.join(extra)}; allowed: {', '.join(sorted(allowed))}")


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SpecError(f"{where} must be a finite number, got {v!r}")
    return float(v)


def _dispersion(name: str, raw, nominal) -> Dispersion:
    where = f"dispersion {name!r}"
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: must be a table like {{ dist = \"uniform\", low = 0, high = 1 }}")
    dist = raw.get("dist")
    if dist not in DISTRIBUTIONS:
        raise SpecError(f"{where}: dist must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    keys = DISTRIBUTIONS[dist]
    _unknown(raw, ("dist", "relative", *keys), where)
    missing = [k for k in keys if k not in raw]
    if missing:
        raise SpecError(f"{where}: {dist} needs {', '.join(missing)}")
    relative = raw.get("relative", False)
    if not isinstance(relative, bool):
        raise SpecError(f"{where}: relative must be true or false")
    args = {}
    if dist == "list":
        vals = raw["values"]
        if not isinstance(vals, list) or not vals:
            raise SpecError(f"{where}: values must be a non-empty list")
        args["values"] = list(vals)
        if relative and not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            raise SpecError(f"{where}: relative list values must be numbers")
    else:
        for k in keys:
            args[k] = _number(raw[k], f"{where}: {k}")
        if dist == "normal" and args["sd"] < 0:
            raise SpecError(f"{where}: sd must be >= 0, got {args['sd']:g}")
        if dist in ("uniform", "loguniform") and not args["low"] <= args["high"]:
            raise SpecError(f"{where}: low ({args['low']:g}) must not exceed high ({args['high']:g})")
        if dist == "loguniform" and args["low"] <= 0:
            raise SpecError(f"{where}: loguniform needs low > 0, got {args['low']:g}")
    if relative and (isinstance(nominal, bool) or not isinstance(nominal, (int, float))):
        raise SpecError(f"{where}: relative = true needs a numeric parameter, {name} is {nominal!r}")
    return Dispersion(name, dist, args, relative)


def parse_spec(text: str, where: str = "spec", base_dir: str | Path | None = None) -> Spec:
    """Validate the TOML ``text`` of a campaign spec; :class:`SpecError` names the problem."""
    from scenarios import maneuvers as mv
    from scenarios.headless import PILOTS
    from sitl.layout import STANDS
    from sitl.params import EFFECTS, SPECS, load_params

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{where}: not valid TOML: {exc}") from None
    _unknown(doc, ("campaign", "flight", "effects", "wind", "gust", "dispersions", "record"), where)
    camp = _table(doc, "campaign", where)
    _unknown(camp, ("name", "runs", "seed", "mode"), f"{where} [campaign]")
    runs = camp.get("runs", 1)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise SpecError(f"{where}: campaign.runs must be a whole number >= 1, got {runs!r}")
    seed = camp.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f"{where}: campaign.seed must be a whole number >= 0, got {seed!r}")
    mode = camp.get("mode", "headless")
    if mode not in MODES:
        raise SpecError(f"{where}: campaign.mode must be one of {', '.join(MODES)}, got {mode!r}")

    fl = _table(doc, "flight", where)
    _unknown(fl, ("scenario", "maneuver", "pilot", "stand", "duration_s", "amplitude", "physics", "batch_size",
                  "params"), f"{where} [flight]")
    scenario, maneuver = fl.get("scenario"), fl.get("maneuver")
    from campaign.flight import SCENARIOS  # start-up time: numba, scipy

    if (scenario is None) == (maneuver is None) and not (scenario is None and fl.get("pilot")):
        raise SpecError(f"{where}: [flight] needs exactly one of scenario = NAME or maneuver = \"NAME[:axis]\" "
                        "(with pilot)")
    if scenario is not None and scenario not in SCENARIOS:
        raise SpecError(f"{where}: unknown scenario {scenario!r}; choose from {', '.join(SCENARIOS)}")
    if maneuver is not None:
        try:
            mv.parse_spec(maneuver)
        except HeliSitlError as exc:
            raise SpecError(f"{where}: flight.maneuver: {exc}") from None
    pilot = fl.get("pilot", "hover")
    if pilot not in PILOTS:
        raise SpecError(f"{where}: flight.pilot must be one of {', '.join(PILOTS)}, got {pilot!r}")
    stand = fl.get("stand", "free")
    if stand not in STANDS:
        raise SpecError(f"{where}: flight.stand must be one of {', '.join(STANDS)}, got {stand!r}")
    duration = fl.get("duration_s")
    if duration is not None:
        duration = _number(duration, f"{where}: flight.duration_s")
        if duration <= 0:
            raise SpecError(f"{where}: flight.duration_s must be > 0")
    amplitude = fl.get("amplitude")
    if amplitude is not None:
        amplitude = _number(amplitude, f"{where}: flight.amplitude")
        if not 0 < amplitude <= 1:
            raise SpecError(f"{where}: flight.amplitude must be in (0, 1] (the manoeuvre's peak, normalised "
                            f"stick), got {amplitude:g}")
        if maneuver is None:
            raise SpecError(f"{where}: flight.amplitude is a manoeuvre's peak: it needs maneuver = "
                            "\"NAME[:axis]\"")
    physics = fl.get("physics", "auto")
    if physics not in PHYSICS:
        raise SpecError(f"{where}: flight.physics must be one of {', '.join(PHYSICS)}, got {physics!r}")
    batch_size = fl.get("batch_size", 16)
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise SpecError(f"{where}: flight.batch_size must be a whole number >= 1")
    params_file = fl.get("params")
    if params_file is not None:
        p = Path(params_file)
        if not p.is_absolute() and base_dir is not None:
            p = Path(base_dir) / p
        params_file = str(p)
    try:
        nominal = load_params(params_file) if params_file else load_params()
    except HeliSitlError as exc:
        raise SpecError(f"{where}: flight.params: {exc}") from None

    eff = _table(doc, "effects", where)
    for k, v in eff.items():
        if k not in EFFECTS:
            raise SpecError(f"{where}: unknown effect {k!r} in [effects]; known: {', '.join(EFFECTS)}")
        if not isinstance(v, bool):
            raise SpecError(f"{where}: effects.{k} must be true or false, got {v!r}")

    settings = dict(SETTINGS)
    for sec in ("wind", "gust"):
        tab = _table(doc, sec, where)
        allowed = [k.split(".", 1)[1] for k in SETTINGS if k.startswith(sec + ".")]
        _unknown(tab, allowed, f"{where} [{sec}]")
        for k, v in tab.items():
            settings[f"{sec}.{k}"] = _number(v, f"{where}: {sec}.{k}")
    for k in ("wind.speed_m_s", "gust.speed_m_s", "gust.duration_s", "gust.start_s"):
        if settings[k] < 0:
            raise SpecError(f"{where}: {k} must be >= 0, got {settings[k]:g}")

    disp = []
    for name, raw in _table(doc, "dispersions", where).items():
        if name in SETTINGS:
            nom = settings[name]
        elif name in SPECS:
            nom = nominal[name]
        else:
            raise SpecError(f"{where}: unknown parameter {name!r} in [dispersions] (a model parameter such as "
                            f"body.I_xx_kg_m2, see `heli-sitl effects`, or one of {', '.join(SETTINGS)})")
        disp.append(_dispersion(name, raw, nom))
    disp.sort(key=lambda d: d.name)

    rec = _table(doc, "record", where)
    _unknown(rec, ("tlog", "analysis"), f"{where} [record]")
    tlog = rec.get("tlog", False)
    if not isinstance(tlog, bool):
        raise SpecError(f"{where}: record.tlog must be true or false")
    analysis = rec.get("analysis", "none")
    if analysis not in ANALYSES:
        raise SpecError(f"{where}: record.analysis must be one of {', '.join(ANALYSES)}, got {analysis!r}")
    if analysis != "none" and not tlog:
        raise SpecError(f"{where}: record.analysis = {analysis!r} analyses the run's tlog: set record.tlog = true")
    if physics == "batch" and (tlog or mode != "headless" or maneuver is None):
        raise SpecError(f"{where}: flight.physics = \"batch\" flies headless manoeuvres without a tlog")
    spec = Spec(name=str(camp.get("name", Path(where).stem)), runs=runs, seed=seed, mode=mode, scenario=scenario,
                maneuver=maneuver, pilot=pilot, stand=stand, duration_s=duration, amplitude=amplitude,
                physics=physics, batch_size=batch_size, params_file=params_file, effects=dict(eff), settings=settings,
                dispersions=tuple(disp), tlog=tlog, analysis=analysis, text=text)
    for d in disp:
        _check_support(d, settings[d.name] if d.name in SETTINGS else nominal[d.name], where)
    return spec


def _check_support(d: Dispersion, nominal, where: str) -> None:
    """Reject a bounded distribution whose values fall outside the parameter's range.

    A normal distribution is unbounded: a draw outside the range makes that run an
    error row (recorded, the campaign goes on), not a spec error.
    """
    from sitl.params import SPECS, coerce_value

    if d.dist == "normal":
        return
    ends = d.args["values"] if d.dist == "list" else [d.args["low"], d.args["high"]]
    for v in ends:
        x = float(v) * float(nominal) if d.relative else v
        if d.name in SETTINGS:
            if d.name != "wind.from_deg" and d.name != "gust.from_deg" and not float(x) >= 0:
                raise SpecError(f"{where}: dispersion {d.name!r} reaches {x:g}, but {d.name} must be >= 0")
            continue
        try:
            coerce_value(SPECS[d.name], x)
        except HeliSitlError as exc:
            raise SpecError(f"{where}: dispersion {d.name!r} ({d.dist}) reaches {x!r}: {exc}") from None


def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(f"cannot read campaign spec {str(path)!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise SpecError(f"campaign spec {str(path)!r} is not UTF-8 text") from None
    return parse_spec(text, where=str(path), base_dir=path.parent)


def run_seed(seed: int, row: int) -> int:
    """The run seed of ``row`` (sensor noise, multisine phases): 32 bits of ``SeedSequence([seed, row])``."""
    return int(np.random.SeedSequence([int(seed), int(row)]).generate_state(1)[0])


def plan(spec: Spec) -> list[dict]:
    """The run plan: per row ``{"run": i, "seed": s, "params": {name: value}}`` (see the module docs)."""
    from sitl.params import SPECS, load_params

    nominal = None
    rows = []
    for i in range(spec.runs):
        sampled = {}
        for d in spec.dispersions:
            if d.name in SETTINGS:
                nom = spec.settings[d.name]
            else:
                if nominal is None:
                    nominal = load_params(spec.params_file) if spec.params_file else load_params()
                nom = nominal[d.name] if d.name in SPECS else None
            rng = np.random.default_rng([spec.seed, i, zlib.crc32(d.name.encode())])
            sampled[d.name] = d.draw(rng, nom)
        rows.append({"run": i, "seed": run_seed(spec.seed, i), "params": sampled})
    return rows


def model_params(spec: Spec, row: dict, nominal=None):
    """The :class:`sitl.params.Params` of one row: nominal file, ``[effects]``, then the row's draws.

    Raises :class:`SpecError` naming the parameter when a draw is outside its range.
    """
    from sitl.params import load_params

    if nominal is None:
        nominal = load_params(spec.params_file) if spec.params_file else load_params()
    updates = {f"effects.{k}.enabled": v for k, v in spec.effects.items()}
    updates.update({k: v for k, v in row["params"].items() if k not in SETTINGS})
    try:
        return nominal.with_values(updates, source="campaign dispersion")
    except HeliSitlError as exc:
        raise SpecError(f"run {row['run']}: {exc} (check the dispersion's range)") from None


def settings_of(spec: Spec, row: dict) -> dict:
    """The campaign settings (:data:`SETTINGS`) of one row."""
    out = dict(spec.settings)
    out.update({k: float(v) for k, v in row["params"].items() if k in SETTINGS})
    for k in ("wind.speed_m_s", "gust.speed_m_s", "gust.duration_s", "gust.start_s"):
        if not out[k] >= 0:
            raise SpecError(f"run {row['run']}: {k} = {out[k]:g} is negative (check the dispersion's range)")
    return out
