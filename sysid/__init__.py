"""Layer 5: offline work on flight logs: the paper's identification (section 4), the gray-box fit and
the discrepancy workflow. Reads logs only through :mod:`flightlog`; replays with :mod:`sitl`.

>>> from sysid import identify_log, discrepancy_run, FlightData     # doctest: +SKIP
>>> result = identify_log("flight.bin", axis="roll")                 # doctest: +SKIP
>>> result.axes["roll"].parameters["body.I_xx_kg_m2"].value          # doctest: +SKIP
"""

from __future__ import annotations

import importlib

_PUBLIC = {
    "identify_log": "sysid.identify", "apply_models": "sysid.identify", "LogError": "sysid.identify",
    "Identification": "sysid.result", "AxisResult": "sysid.result", "Parameter": "sysid.result",
    "IdentificationError": "sysid.arx", "GrayBoxFit": "sysid.graybox",
    "FlightData": "sysid.discrepancy.data", "from_log": "sysid.discrepancy.data",
    "DiscrepancyError": "sysid.discrepancy.data",
}
#: ``sysid.discrepancy_run``: :func:`sysid.discrepancy.run` (the workflow on a :class:`FlightData`).
_ALIASES = {"discrepancy_run": ("sysid.discrepancy", "run")}

__all__ = sorted([*_PUBLIC, *_ALIASES])


def __getattr__(name):
    if name in _ALIASES:
        mod, attr = _ALIASES[name]
    elif name in _PUBLIC:
        mod, attr = _PUBLIC[name], name
    else:
        raise AttributeError(f"module 'sysid' has no attribute {name!r}")
    value = getattr(importlib.import_module(mod), attr)
    globals()[name] = value
    return value
