"""Physics-only speed: simulated seconds per wall-clock second, single vehicle."""

from __future__ import annotations

import time

from sitl.params import load_params
from sitl.simulator import Simulator
from sitl.trim import trim_hover


def realtime_factor(fidelity: str, sim_seconds: float = 60.0) -> dict:
    params = load_params()
    trim = trim_hover(params)
    sim = Simulator(params, fidelity=fidelity)
    sim.reset(state=trim.state)
    sim.set_commands(trim.commands)
    sim.armed = True
    sim.step(0.1)  # compile / warm the numba cache
    best = 0.0
    for _ in range(3):
        sim.reset(state=trim.state)
        sim.set_commands(trim.commands)
        t0 = time.perf_counter()
        sim.step(sim_seconds)
        wall = time.perf_counter() - t0
        best = max(best, sim_seconds / wall)
    return {"realtime_factor": best, "dt_s": sim.dt_s, "sim_seconds": sim_seconds,
            "target": 5000.0 if fidelity == "averaged" else 500.0}


def _averaged(quick: bool = False) -> dict:
    return realtime_factor("averaged", 10.0 if quick else 100.0)


def _blade(quick: bool = False) -> dict:
    return realtime_factor("blade", 2.0 if quick else 20.0)


BENCHMARKS = {"averaged": _averaged, "blade": _blade}
