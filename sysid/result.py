"""The typed result of identification (:func:`sysid.identify.identify_log`).

:class:`Identification` holds the log's axes (:class:`AxisResult`), each with its physical parameters
(:class:`Parameter`: value, std and status, estimated or withheld with the reason) and its sessions
(:class:`Session`, Table 2's sections of the record). ``to_dict()`` is the JSON document that
``heli-sitl identify --json`` prints (docs/identification.md), key for key and in the same order; the parts
that have no attribute of their own (the transfer functions, the frequency check, the validation, the data
report) are in :attr:`AxisResult.record`, the axis's JSON record with the private signals kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["AxisResult", "ESTIMATED", "Identification", "Parameter", "Session", "Signals", "WITHHELD", "public"]

#: A parameter's status.
ESTIMATED = "estimated"
WITHHELD = "withheld"


def public(result):
    """Drop the private (``_``-prefixed) entries and make numbers plain, so the result is JSON-serialisable
    (non-finite floats become None)."""
    if isinstance(result, dict):
        return {k: public(v) for k, v in result.items() if not str(k).startswith("_")}
    if isinstance(result, (list, tuple)):
        return [public(v) for v in result]
    if isinstance(result, (np.floating, np.integer)):
        return result.item()
    if isinstance(result, np.ndarray):
        return result.tolist()
    if isinstance(result, float) and not math.isfinite(result):
        return None
    return result


def _finite(x) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


@dataclass(frozen=True)
class Parameter:
    """One identified quantity (a dotted parameter name of :mod:`sitl.params`, or an axis's coefficient such as
    ``roll.K``). ``value`` and ``std`` are None when withheld (``reason`` says why) and ``std`` is None when it is
    undetermined (``std_source`` ``"undetermined"``); ``std_source`` is ``"covariance"`` (one session) or
    ``"sessions"`` (their spread, Table 2)."""

    name: str
    value: float | None
    std: float | None
    std_source: str
    status: str
    reason: str | None = None

    @property
    def estimated(self) -> bool:
        return self.status == ESTIMATED

    @classmethod
    def from_record(cls, name: str, e: dict) -> Parameter:
        if e.get("withheld"):
            return cls(name, None, None, e.get("std_source", ""), WITHHELD, e.get("reason"))
        value = e.get("value", e.get("mean"))
        return cls(name, _finite(value), _finite(e.get("std")), e.get("std_source", ""), ESTIMATED)


@dataclass(frozen=True)
class Signals:
    """A session's signals on the 50 Hz grid (kept with ``keep_signals=True``): time (s), the input, the measured
    output and the constrained model's and the paper's ARX simulation of it (the output's unit of the fit: rad,
    rad/s or m)."""

    t_s: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_fit: np.ndarray
    y_arx: np.ndarray


@dataclass(frozen=True)
class Session:
    """One section of the record (``sessions=N`` splits it, Table 2; ``index`` counts the sections fitted, idle ones
    skipped): its span (vehicle time, s), the RMS errors of the constrained model and of the paper's H(z) (the
    output's unit), the fit (%) and the parameters fitted on it alone (value and std by name)."""

    index: int
    t_s: tuple
    rms_error: float
    rms_error_arx: float
    fit_percent: float
    values: dict
    std: dict
    signals: Signals | None = None


@dataclass
class AxisResult:
    """One axis identified (roll, pitch, yaw or heave)."""

    axis: str
    parameters: dict            # {name: Parameter}
    sessions: list              # [Session]
    rms_error: float | None
    rms_error_unit: str
    fit_percent: float | None
    delay_samples: int
    output_excitation: float
    best_model: str | None      # the model that predicts the held-out stretch best (None: none does)
    warnings: list = field(default_factory=list)
    record: dict = field(default_factory=dict, repr=False)

    @property
    def withheld(self) -> dict:
        """``{name: reason}`` of the parameters withheld."""
        return {n: p.reason for n, p in self.parameters.items() if not p.estimated}

    def value(self, name: str) -> float | None:
        """The value of parameter ``name`` (None when withheld); a KeyError names the parameters there are."""
        try:
            return self.parameters[name].value
        except KeyError:
            raise KeyError(f"{self.axis}: no parameter {name!r}; there are {', '.join(self.parameters)}") from None

    def to_dict(self) -> dict:
        """The axis's JSON record (``identify --json``'s ``axes.<axis>``)."""
        return public(self.record)

    @classmethod
    def from_record(cls, axis: str, rec: dict) -> AxisResult:
        sessions = []
        signals = rec.get("_sessions") or []
        for i, s in enumerate(rec.get("sessions", [])):
            raw = signals[i] if i < len(signals) else {}
            sig = (Signals(raw["_t"], raw["_u"], raw["_y"], raw["_y_fit"], raw["_y_arx"]) if "_t" in raw else None)
            sessions.append(Session(i + 1, tuple(s["t_s"]), s["rms_error"], s["rms_error_arx"], s["fit_percent"],
                                    dict(s["parameters"]),
                                    dict(s["parameters_std"]), sig))
        best = rec.get("best_model") or {}
        return cls(axis=axis, parameters={n: Parameter.from_record(n, e) for n, e in rec["parameters"].items()},
                   sessions=sessions, rms_error=_finite(rec.get("rms_error")),
                   rms_error_unit=rec.get("rms_error_unit", ""), fit_percent=_finite(rec.get("fit_percent")),
                   delay_samples=int(rec.get("delay_samples", 0)),
                   output_excitation=float(rec.get("output_excitation", float("nan"))),
                   best_model=best.get("name"), warnings=list(rec.get("warnings", [])), record=rec)


@dataclass
class Identification:
    """A log identified: its axes by name, what the log is (:func:`flightlog.capability.assess`) and, when the
    window was chosen from the log (ArduPilot SYSTEMID), that window and why."""

    axes: dict                  # {axis: AxisResult}
    assessment: dict
    window: dict | None = None

    def __getitem__(self, axis: str) -> AxisResult:
        try:
            return self.axes[axis]
        except KeyError:
            raise KeyError(f"no axis {axis!r} identified; there are {', '.join(self.axes) or 'none'}") from None

    @classmethod
    def from_dict(cls, doc: dict) -> Identification:
        """The result back from its JSON document (``identify --json``; signals are not in it)."""
        return cls(axes={ax: AxisResult.from_record(ax, r) for ax, r in doc["axes"].items()},
                   assessment=doc.get("assessment") or {}, window=doc.get("window"))

    def to_dict(self) -> dict:
        """The JSON document of ``heli-sitl identify --json`` (without its ``log`` key, which the CLI adds)."""
        out = {"axes": {ax: r.to_dict() for ax, r in self.axes.items()}, "assessment": public(self.assessment)}
        if self.window is not None:
            out["window"] = public(self.window)
        return out
