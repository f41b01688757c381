"""Campaign benchmarks: engine throughput and scaling, per-run overhead, batch physics.

Registered in ``heli-sitl bench`` (:mod:`heli_sitl.bench`). Figures, never assertions:
the machine may be shared, so each ratio is measured within one call.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from sitl.sensors import FRAME_S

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


def _warm_worker(spec_text: str) -> float:
    """Fly the first row of ``spec_text`` on this worker (imports, numba cache, pilot design); its wall time, s."""
    from campaign.runs import run_rows
    from campaign.spec import parse_spec, plan

    t0 = time.perf_counter()
    spec = parse_spec(spec_text)
    run_rows(spec, plan(spec)[:1])
    return time.perf_counter() - t0


def _campaign(workers: int, runs: int) -> dict:
    """One campaign of ``runs`` gust runs on a fresh LocalCluster of ``workers`` processes, every worker warm."""
    import pyarrow.parquet as pq  # start-up time

    from campaign.engine import open_client, run_campaign
    from campaign.spec import parse_spec

    client, cluster = open_client(workers=workers, dashboard=False)
    try:
        client.wait_for_workers(workers, timeout=120)
        # warm every worker (imports, numba cache, pilot design) outside the timing: client.run reaches each
        warm = client.run(_warm_worker, GUST_SPEC.format(runs=1))
        with tempfile.TemporaryDirectory() as d:
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            rep = run_campaign(parse_spec(GUST_SPEC.format(runs=runs)), Path(d) / "run", client=client,
                               progress=False)
            wall = time.perf_counter() - t0
            t = pq.read_table(rep["table"])
            run_walls = t.column("wall_s").to_pylist()
            sim = sum(t.column("sim_time_s").to_pylist())
            per_worker = len(set(t.column("worker").to_pylist()))
    finally:
        client.close()
        cluster.close()
    return {"runs": runs, "wall_s": wall, "compute_s": sum(run_walls), "sim_s": sim, "workers_used": per_worker,
            "warm_s": max(warm.values()), "load": load}


def _combined(campaigns: list, workers: int) -> dict:
    """The figures of several campaigns on ``workers`` workers taken together (loads: the largest)."""
    wall = sum(c["wall_s"] for c in campaigns)
    compute = sum(c["compute_s"] for c in campaigns)
    runs = sum(c["runs"] for c in campaigns)
    return {"wall_s": wall, "runs_per_s": runs / wall, "compute_s": compute,
            "sim_s": sum(c["sim_s"] for c in campaigns),
            "run_compute_s": compute / runs, "busy": compute / (workers * wall),
            "workers_used": min(c["workers_used"] for c in campaigns), "warm_s": max(c["warm_s"] for c in campaigns),
            "load": max(c["load"] for c in campaigns)}


def _throughput(quick: bool = False) -> dict:
    """Runs per second of a headless gust campaign on 1 and on 2 warm workers, and what limits the scaling.

    ``scaling_efficiency`` is runs/s on 2 workers over twice runs/s on 1. It is exactly the
    product of two factors, reported beside it:

    - ``engine_factor`` = ``busy_fraction_2_workers / busy_fraction_1_worker``, where a busy
      fraction is the share of the workers' wall time spent inside runs (the rest is the
      engine's own cost, waits, and the tail of the last runs);
    - ``compute_factor`` = ``run_compute_s_1_worker / run_compute_s_2_workers``: how much
      slower a run computes beside a second one. Below 1 means CPU contention: cores shared
      with other processes, the scheduler and the client. The load averages say how busy the
      machine was at the start and at each campaign's start.

    Each campaign has its own LocalCluster; every worker flies one run before the timing
    (``client.run``: imports, numba cache, pilot design; ``warm_up_s_not_timed``), so both
    counts are measured warm, on the same runs. The campaigns run in the order 1, 2, 2, 1
    workers, each of half the runs, and each count's figures are its two campaigns together:
    a load that rises or falls steadily during the benchmark weighs on both counts alike.
    """
    runs = 4 if quick else 16
    load_start = os.getloadavg()[0]
    order = (1, 2, 2, 1)
    done = [_campaign(w, runs // 2) for w in order]
    one, two = (_combined([c for w, c in zip(order, done, strict=True) if w == k], k) for k in (1, 2))
    # engine overhead per run on one worker: wall time not spent inside the runs
    overhead = max(0.0, one["wall_s"] - one["compute_s"]) / runs
    compute_60s = one["compute_s"] / one["sim_s"] * 60.0
    return {"runs": runs, "cpu_count": os.cpu_count(), "load_average_1min_at_start": load_start,
            "campaigns": "1, 2, 2, 1 workers, each of runs / 2", "load_average_1min_1_worker": one["load"],
            "load_average_1min_2_workers": two["load"],
            "wall_s_1_worker": one["wall_s"], "wall_s_2_workers": two["wall_s"],
            "runs_per_s_1_worker": one["runs_per_s"], "runs_per_s_2_workers": two["runs_per_s"],
            "scaling_efficiency": two["runs_per_s"] / (2.0 * one["runs_per_s"]), "target_efficiency": 0.8,
            "engine_factor": two["busy"] / one["busy"], "compute_factor": one["run_compute_s"] / two["run_compute_s"],
            "busy_fraction_1_worker": one["busy"], "busy_fraction_2_workers": two["busy"],
            "run_compute_s_1_worker": one["run_compute_s"], "run_compute_s_2_workers": two["run_compute_s"],
            "workers_that_ran_2_workers": two["workers_used"], "warm_up_s_not_timed": max(one["warm_s"], two["warm_s"]),
            "run_sim_s": one["sim_s"] / runs, "overhead_per_run_s": overhead, "compute_of_60s_run_s": compute_60s,
            "overhead_fraction_of_60s_run": overhead / compute_60s, "target_overhead_fraction": 0.10}


def _batch_physics(quick: bool = False) -> dict:
    """Simulated seconds per wall second of 1,000 averaged helicopters in one :class:`sitl.batch.Fleet`.

    Against one Simulator two ways: stepped in one call for the whole span (the kernel
    alone: ``single_sim_s_per_wall_s``) and frame by frame, 20 ms a call, as a pilot or the
    vehicle steps it (``single_framewise_...``: the kernel plus the Python of each call).
    Per helicopter the fleet runs the very same compiled kernel (it must: it is identical
    to separate simulators), so against the one-call figure it gains only its threads
    (``batch_1_thread_vs_single`` ~ 1 shows it; ``threads`` is the bound); against the
    frame-by-frame figure it also saves the per-call Python. The fleet is measured both
    ways too (one call, and 20 ms a call). The single figures are the best of a run before
    and one after the fleet's, each fleet figure the best of two.
    """
    import numba  # start-up time

    from sitl.batch import Fleet  # start-up time: numba, scipy
    from sitl.params import load_params
    from sitl.simulator import Simulator  # start-up time: numba, scipy
    from sitl.trim import trim_hover  # start-up time: numba, scipy

    n = 1000
    sim_s = 1.0 if quick else 5.0
    frame_s = FRAME_S
    params = load_params()
    trim = trim_hover(params)
    load = os.getloadavg()[0]

    def fresh():
        s = Simulator(params)
        s.reset(state=trim.state)
        s.set_commands(trim.commands)
        s.armed = True
        return s

    def single():
        s = fresh()
        t0 = time.perf_counter()
        s.step(sim_s * 4)
        bulk = sim_s * 4 / (time.perf_counter() - t0)
        s = fresh()
        t0 = time.perf_counter()
        for _ in range(int(round(sim_s * 4 / frame_s))):
            s.step(frame_s)
        return bulk, sim_s * 4 / (time.perf_counter() - t0)

    def fleet_rate(fleet, span_s, step_s):
        for s in fleet.sims:
            s.reset(state=trim.state)
            s.set_commands(trim.commands)
        t0 = time.perf_counter()
        for _ in range(int(round(span_s / step_s))):
            fleet.step(step_s)
        return len(fleet) * span_s / (time.perf_counter() - t0)

    fresh().step(0.1)   # compile / load the numba cache
    single_1 = single()
    fleet = Fleet([fresh() for _ in range(n)])
    fleet.step(frame_s)
    threads = numba.get_num_threads()
    batch = max(fleet_rate(fleet, sim_s, sim_s) for _ in range(2))
    batch_frames = max(fleet_rate(fleet, sim_s / 5, frame_s) for _ in range(2))
    numba.set_num_threads(1)
    try:
        batch_1 = fleet_rate(fleet, sim_s / 2, sim_s / 2)
    finally:
        numba.set_num_threads(threads)
    single_2 = single()
    bulk, frames = max(single_1[0], single_2[0]), max(single_1[1], single_2[1])
    return {"helicopters": n, "sim_s": sim_s, "threads": threads, "cpu_count": os.cpu_count(),
            "load_average_1min_at_start": load,
            "single_sim_s_per_wall_s": bulk, "single_framewise_sim_s_per_wall_s": frames,
            "batch_aggregate_sim_s_per_wall_s": batch, "batch_framewise_sim_s_per_wall_s": batch_frames,
            "batch_1_thread_sim_s_per_wall_s": batch_1,
            "speedup_vs_single": batch / bulk, "speedup_vs_single_framewise": batch / frames,
            "speedup_framewise_vs_single_framewise": batch_frames / frames,
            "batch_1_thread_vs_single": batch_1 / bulk, "target_speedup": 3.0}


BENCHMARKS = {"campaign_throughput": _throughput, "batch_physics": _batch_physics}
