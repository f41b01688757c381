"""Campaign benchmarks: engine throughput and scaling, per-run overhead, batch physics.

Registered in ``heli-sitl bench`` (:mod:`heli_sitl.bench`). Figures, never assertions:
the machine may be shared, so each ratio is measured within one call.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

GUST_SPEC = """
[campaign]
name = "bench-gust"
runs = {runs}
seed = 1
[flight]
scenario = "gust"
[dispersions]
"body.I_xx_kg_m2" = {{ dist = "uniform", low = 0.8, high = 1.2, relative = true }}
"gust.speed_m_s" = {{ dist = "uniform", low = 0.0, high = 3.0 }}
"""


def _campaign(workers: int, runs: int) -> dict:
    from campaign.engine import open_client, run_campaign
    from campaign.spec import parse_spec

    import pyarrow.parquet as pq

    client, cluster = open_client(workers=workers, dashboard=False)
    try:
        client.wait_for_workers(workers, timeout=120)
        with tempfile.TemporaryDirectory() as d:
            # warm every worker (imports, numba cache, pilot design) before timing
            run_campaign(parse_spec(GUST_SPEC.format(runs=workers)), Path(d) / "warm", client=client, progress=False)
            t0 = time.perf_counter()
            rep = run_campaign(parse_spec(GUST_SPEC.format(runs=runs)), Path(d) / "run", client=client,
                               progress=False)
            wall = time.perf_counter() - t0
            t = pq.read_table(rep["table"])
            compute = sum(t.column("wall_s").to_pylist())
            sim = sum(t.column("sim_time_s").to_pylist())
    finally:
        client.close()
        cluster.close()
    return {"wall_s": wall, "runs_per_s": runs / wall, "compute_s": compute, "sim_s": sim}


def _throughput(quick: bool = False) -> dict:
    runs = 4 if quick else 16
    one = _campaign(1, runs)
    two = _campaign(2, runs)
    per_run_compute = one["compute_s"] / runs
    # engine overhead per run on one worker: wall time not spent inside the runs
    overhead = max(0.0, one["wall_s"] - one["compute_s"]) / runs
    compute_60s = one["compute_s"] / one["sim_s"] * 60.0
    return {"runs": runs, "runs_per_s_1_worker": one["runs_per_s"], "runs_per_s_2_workers": two["runs_per_s"],
            "scaling_efficiency": two["runs_per_s"] / (2.0 * one["runs_per_s"]), "target_efficiency": 0.8,
            "run_sim_s": one["sim_s"] / runs, "run_compute_s": per_run_compute,
            "overhead_per_run_s": overhead, "compute_of_60s_run_s": compute_60s,
            "overhead_fraction_of_60s_run": overhead / compute_60s, "target_overhead_fraction": 0.10}


def _batch_physics(quick: bool = False) -> dict:
    import numpy as np

    from sitl import layout as L
    from sitl.batch import integrate_batch, step_simulators
    from sitl.params import load_params
    from sitl.simulator import Simulator
    from sitl.trim import trim_hover

    n = 1000
    sim_s = 1.0 if quick else 5.0
    params = load_params()
    trim = trim_hover(params)

    def fresh():
        s = Simulator(params)
        s.reset(state=trim.state)
        s.set_commands(trim.commands)
        s.armed = True
        return s

    # single simulator: one call for the whole span, and frame by frame (as a piloted flight steps it)
    s = fresh()
    s.step(0.1)
    t0 = time.perf_counter()
    s.step(sim_s * 4)
    single_bulk = sim_s * 4 / (time.perf_counter() - t0)
    s = fresh()
    t0 = time.perf_counter()
    for _ in range(int(sim_s * 4 / 0.02)):
        s.step(0.02)
    single_frames = sim_s * 4 / (time.perf_counter() - t0)
    # batch: the packed arrays of n helicopters, one compiled call
    sims = [fresh() for _ in range(n)]
    step_simulators(sims[:2], 0.02)   # compile / load the cache
    X = np.array([x._x for x in sims])
    U = np.array([x._commands for x in sims])
    KP = np.array([x._kp for x in sims])
    DIST = np.zeros((n, 6))
    armed = np.ones(n, dtype=np.int64)
    landed = np.zeros((n, 1), dtype=np.int64)
    events = np.zeros((n, 16, 3))
    n_ev = np.zeros(n, dtype=np.int64)
    aux = np.zeros((n, L.N_AUX))
    steps = int(round(sim_s / sims[0].dt_s))
    t0 = time.perf_counter()
    integrate_batch(X, U, KP, L.FID_AVERAGED, L.STAND_FREE, armed, DIST, sims[0].dt_s, steps, True, landed, events,
                    n_ev, aux)
    batch = n * sim_s / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(int(0.2 / 0.02)):
        step_simulators(sims, 0.02)
    batch_frames = n * 0.2 / (time.perf_counter() - t0)
    from numba import get_num_threads

    return {"helicopters": n, "sim_s": sim_s, "threads": get_num_threads(),
            "single_sim_s_per_wall_s": single_bulk, "single_framewise_sim_s_per_wall_s": single_frames,
            "batch_aggregate_sim_s_per_wall_s": batch, "speedup_vs_single": batch / single_bulk,
            "speedup_vs_single_framewise": batch / single_frames,
            "batch_framewise_with_gather_sim_s_per_wall_s": batch_frames, "target_speedup": 3.0}


BENCHMARKS = {"campaign_throughput": _throughput, "batch_physics": _batch_physics}
