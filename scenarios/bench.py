"""Benchmarks of the scenarios layer (collected by ``heli-sitl bench``).

``hover_scenario_speedup``: the ``hover`` scenario at maximum speed, end to end
with MAVSDK in the loop (vehicle process in lockstep, one round trip per 50 Hz
frame). Reported: the speedup over the flight itself (simulated time over the
wall time from the first grant to the verdict), the speedup including the
start-up (vehicle process, MAVSDK discovery, pilot design), and the client's CPU
per frame. ``quick`` flies a 5 s hold instead of 30 s.
"""

from __future__ import annotations

import time

TARGET_X = 20.0


def hover_scenario_speedup(quick: bool = False) -> dict:
    from scenarios.library import Hover
    from scenarios.runner import run_mission

    class _Hover(Hover):
        HOLD_S = 5.0 if quick else Hover.HOLD_S

    runs = []
    for _ in range(1 if quick else 3):
        t0 = time.monotonic()
        res = run_mission(_Hover(seed=0), speedup=None)
        res["end_to_end_s"] = time.monotonic() - t0
        runs.append(res)
    best = max(runs, key=lambda r: r.get("speedup_achieved") or 0.0)
    sims = [r.get("sim_time_s", 0.0) for r in runs]
    return {
        "passed": all(r["passed"] for r in runs),
        "runs": len(runs),
        "sim_time_s": best.get("sim_time_s"),
        "flight_wall_s": best.get("wall_s"),
        "speedup_flight_x": best.get("speedup_achieved"),
        "speedup_flight_median_x": sorted(r.get("speedup_achieved") or 0.0 for r in runs)[len(runs) // 2],
        "speedup_end_to_end_x": max(s / r["end_to_end_s"] for s, r in zip(sims, runs)),
        "client_cpu_ms_per_frame": best.get("client_cpu_ms_per_frame"),
        "target_x": TARGET_X,
        "max_position_error_m": best.get("metrics", {}).get("max_position_error_m"),
    }


BENCHMARKS = {"hover_scenario_speedup": hover_scenario_speedup}
