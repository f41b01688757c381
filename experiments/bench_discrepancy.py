"""Benchmark of the discrepancy workflow: a 10-minute 50 Hz tlog, every candidate.

The log is made once (headless vehicle, virtual pilot, the default model as the
truth) and cached in the temporary directory; the model handed to the workflow has
the four effects of ``HIDDEN`` switched off, so with the file's own off effects and the
one-axis variants there are thirteen candidates. Timed: reading the tlog, the replay and the candidate
search with ``max_effects = 3`` on a 2-thread executor. Target: <= 60 s.
"""

from __future__ import annotations

import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

#: Effects on in the truth (the default file) and off in the model handed to the workflow; with the
#: file's own off effects that makes thirteen candidates (docs/discrepancy.md, "Speed").
HIDDEN = ("ground_effect", "tail_gyro", "fuselage_drag", "tail_side_force")


def _log(minutes: float) -> Path:
    from experiments.discrepancy_flights import fly_tlog  # start-up time: numba, scipy
    from sitl.params import load_params

    path = Path(tempfile.gettempdir()) / f"heli_sitl_discrepancy_bench_{minutes:g}min.tlog"
    if not path.exists() or path.stat().st_size == 0:
        tmp = path.with_suffix(".part")
        fly_tlog(tmp, load_params(), duration_s=60.0 * minutes, seed=2026)
        tmp.replace(path)
    return path


def bench_discrepancy_10min(quick: bool = False) -> dict:
    from sitl.params import load_params
    from sysid import discrepancy as D
    from sysid.discrepancy.data import from_log

    minutes = 2.0 if quick else 10.0
    t0 = time.perf_counter()
    path = _log(minutes)
    t_make = time.perf_counter() - t0
    p = load_params()
    model = p.with_values({f"effects.{e}.enabled": False for e in HIDDEN})
    t1 = time.perf_counter()
    c1 = time.process_time()
    data = from_log(path, model)
    with ThreadPoolExecutor(max_workers=2) as ex:
        res = D.run(data, model, max_effects=3, executor=ex)
    wall = time.perf_counter() - t1
    cpu = time.process_time() - c1
    return {"log_minutes": minutes, "frames": data.n, "candidates": len(D.candidates(model)),
            "named": [ev.candidate.label for ev in res.named], "wall_s": wall, "cpu_s": cpu, "target_s": 60.0,
            "within_target": bool(wall <= 60.0), "log_generation_s": t_make}


BENCHMARKS = {"discrepancy_10min": bench_discrepancy_10min}
