"""Benchmarks of the scenarios layer (collected by ``heli-sitl bench``).

``hover_scenario_speedup``: the ``hover`` scenario at maximum speed, end to end
with MAVSDK in the loop (vehicle process in lockstep, one round trip per 50 Hz
frame). Reported: the speedup over the flight itself (simulated time over the
wall time from the first grant to the verdict), the speedup including the
start-up (vehicle process, MAVSDK discovery, pilot design), and the client's CPU
per frame; the same with MANUAL_CONTROL through ManualControl instead of
RC_CHANNELS_OVERRIDE through MavlinkDirect; and the machine's load average,
since each frame is a strict round trip between two processes and a busy
machine shows directly in the figure. ``quick`` flies a 5 s hold instead of 30 s.
"""

from __future__ import annotations

import os
import time

TARGET_X = 20.0


def _hover_runs(quick: bool, input_kind: str) -> list:
    from scenarios.library import Hover  # start-up time: numba, scipy
    from scenarios.runner import run_mission

    class _Hover(Hover):
        HOLD_S = 5.0 if quick else Hover.HOLD_S
        input = input_kind

    runs = []
    for _ in range(1 if quick else 3):
        t0 = time.monotonic()
        res = run_mission(_Hover(seed=0), speedup=None)
        res["end_to_end_s"] = time.monotonic() - t0
        runs.append(res)
    return runs


def hover_scenario_speedup(quick: bool = False) -> dict:
    """Best and median of three hover flights (one with ``quick``), sticks as RC_CHANNELS_OVERRIDE;
    the MANUAL_CONTROL variant alongside."""
    out = {}
    for kind in ("rc", "manual"):
        runs = _hover_runs(quick, kind)
        best = max(runs, key=lambda r: r.get("speedup_achieved") or 0.0)
        xs = sorted(r.get("speedup_achieved") or 0.0 for r in runs)
        tag = "" if kind == "rc" else "_manual_control"
        out[f"passed{tag}"] = all(r["passed"] for r in runs)
        out[f"speedup_flight_x{tag}"] = best.get("speedup_achieved")
        out[f"speedup_flight_median_x{tag}"] = xs[len(xs) // 2]
        out[f"speedup_end_to_end_x{tag}"] = max(r.get("sim_time_s", 0.0) / r["end_to_end_s"] for r in runs)
        out[f"client_cpu_ms_per_frame{tag}"] = best.get("client_cpu_ms_per_frame")
        if kind == "rc":
            out["runs"] = len(runs)
            out["sim_time_s"] = best.get("sim_time_s")
            out["flight_wall_s"] = best.get("wall_s")
            out["max_position_error_m"] = best.get("metrics", {}).get("max_position_error_m")
    out["target_x"] = TARGET_X
    try:
        out["load_average_1min"] = round(os.getloadavg()[0], 2)
        out["cpus"] = os.cpu_count()
    except OSError:
        pass
    return out


BENCHMARKS = {"hover_scenario_speedup": hover_scenario_speedup}
