"""Layer 1: the flight model of Kim and Tilbury's flybar helicopter, pure and deterministic.

>>> import sitl
>>> sim = sitl.Simulator(stand="roll")            # or sitl.Simulator("my.toml", stand="roll")
>>> events = sim.step(1.0)
>>> round(sim.time_s, 6)
1.0

The public names are loaded on first use, so importing one module of the package (``sitl.sticks``
from the log layer, say) does not compile the physics kernels.
"""

from __future__ import annotations

import importlib

_PUBLIC = {
    "Simulator": "sitl.simulator", "Truth": "sitl.simulator", "Event": "sitl.simulator",
    "Params": "sitl.params", "load_params": "sitl.params",
    "HeliSitlError": "sitl.errors", "ParamError": "sitl.errors", "SimulationError": "sitl.errors",
    "trim_hover": "sitl.trim", "siso_transfer_functions": "sitl.linearize",
    "FRAME_S": "sitl.sensors", "FRAME_US": "sitl.sensors",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name):
    mod = _PUBLIC.get(name)
    if mod is None:
        raise AttributeError(f"module 'sitl' has no attribute {name!r}")
    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
