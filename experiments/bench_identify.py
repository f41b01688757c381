"""Benchmarks of the identification (``heli-sitl bench``).

``identify_40s``: the whole pipeline (tlog read, resampling, pre-filter, ARX,
d2c, both simplifications, physical parameters) on a 40 s roll-stand tlog;
target < 1 s. ``identify_heave_40s``: the same on a 40 s heave-stand tlog, which
adds the joint height-and-acceleration fit of the compliance pair (no target of
its own in the issue; reported against the same 1 s). ``identify_10x10min``: ten
sessions of a 10-minute yaw-stand tlog; target < 10 s. The tlogs are flown once per process by the real vehicle
(:mod:`experiments.stands`) and are not part of the timing.
"""

from __future__ import annotations

import os
import tempfile
import time

_CACHE: dict = {}


def _tlog(axis: str, duration_s: float) -> str:
    key = (axis, duration_s)
    if key not in _CACHE:
        from experiments.stands import fly_stand, quasi_steady
        from sitl.params import load_params

        path = os.path.join(tempfile.mkdtemp(prefix="heli_sitl_bench_"), f"{axis}_{int(duration_s)}s.tlog")
        fly_stand(path, quasi_steady(load_params()), axis, duration_s=duration_s, seed=1)
        _CACHE[key] = path
    return _CACHE[key]


def _run(axis: str, duration_s: float, sessions: int, repeats: int) -> dict:
    from sysid.identify import identify_log  # start-up time: scipy

    path = _tlog(axis, duration_s)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = identify_log(path, axis=axis, sessions=sessions)
        times.append(time.perf_counter() - t0)
    r = res.axes[axis]
    return {"seconds": min(times), "seconds_median": sorted(times)[len(times) // 2], "log_s": duration_s,
            "sessions": sessions, "axis": axis, "rms_error": r.rms_error, "fit_percent": r.fit_percent}


def identify_40s(quick: bool = False) -> dict:
    out = _run("roll", 40.0, 1, 1 if quick else 3)
    out["target_s"] = 1.0
    return out


def identify_heave_40s(quick: bool = False) -> dict:
    out = _run("heave", 40.0, 1, 1 if quick else 3)
    out["target_s"] = 1.0
    return out


def identify_10x10min(quick: bool = False) -> dict:
    out = _run("yaw", 60.0 if quick else 600.0, 10, 1)
    out["target_s"] = 10.0 if not quick else 1.0
    return out


BENCHMARKS = {"identify_40s": identify_40s, "identify_heave_40s": identify_heave_40s,
              "identify_10x10min": identify_10x10min}
