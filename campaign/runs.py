"""One run of a campaign: a plan row in, one flat result row out (what the workers execute).

:func:`run_rows` is the task the engine submits: a chunk of plan rows (one row, or a
batch of manoeuvre rows sharing :mod:`sitl.batch` physics). It never raises for a
run's own failure: an exception inside a run becomes a row with ``status = "error"``
and the error's text, and the campaign goes on.

Result row
----------
``run``, ``seed``, ``status`` (``passed`` / ``failed`` / ``error``), ``passed``,
``reasons`` (``"; "``-joined), ``error``, ``sim_time_s``, ``wall_s``, ``worker``,
``tlog``, ``p.<name>`` per sampled parameter, ``m.<name>`` per metric (nested
metrics flattened with dots), ``a.<name>`` per analysis figure, ``spec_sha256``,
``package_version``. Everything but ``wall_s`` and ``worker`` depends only on the
spec and the row.
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback

from campaign.analysis import analyse_one
from campaign.rows import TIMING_COLUMNS, flatten, package_version  # noqa: F401 - TIMING_COLUMNS re-exported
from campaign.spec import Spec, model_params, settings_of


def _tlog_path(out_dir: str | None, run: int) -> str | None:
    if out_dir is None:
        return None
    d = os.path.join(out_dir, "tlogs")
    os.makedirs(d, exist_ok=True)
    return os.path.join(d, f"run-{run:06d}.tlog")


def _analyse(kind: str, tlog: str, params) -> dict:
    """Figures of the run's tlog: identification or discrepancy (see :mod:`campaign.analysis`)."""
    return analyse_one(tlog, kind, params=params)


def _base(spec: Spec, row: dict) -> dict:
    out = {"run": int(row["run"]), "seed": int(row["seed"]), "status": "error", "passed": False, "reasons": "",
           "error": None, "sim_time_s": math.nan, "wall_s": math.nan, "worker": f"{socket.gethostname()}:{os.getpid()}",
           "tlog": None, "spec_sha256": spec.sha256, "package_version": package_version()}
    for k, v in row["params"].items():
        out[f"p.{k}"] = v
    return out


def _finish(out: dict, res: dict) -> dict:
    out["passed"] = bool(res["passed"])
    out["status"] = "passed" if out["passed"] else "failed"
    out["reasons"] = "; ".join(str(r) for r in res.get("reasons", []))
    out["sim_time_s"] = float(res.get("sim_time_s", math.nan))
    flatten("m", res.get("metrics", {}), out)
    return out


def _error(out: dict, exc: BaseException) -> dict:
    out["status"] = "error"
    out["passed"] = False
    out["error"] = f"{type(exc).__name__}: {exc}"
    if not isinstance(exc, Exception) or os.environ.get("HELI_SITL_DEBUG"):
        out["error"] += "\n" + traceback.format_exc(limit=8)
    return out


def run_one(spec: Spec, row: dict, out_dir: str | None = None) -> dict:
    """Fly one plan row (scenario or manoeuvre; headless or MAVSDK) and return its result row."""
    from campaign.flight import (  # start-up time: numba, scipy
        CampaignManeuver,
        Weather,
        fly_mission,
        fly_mission_mavlink,
        make_mission,
    )

    t0 = time.perf_counter()
    out = _base(spec, row)
    try:
        params = model_params(spec, row)
        settings = settings_of(spec, row)
        tlog = _tlog_path(out_dir, row["run"]) if spec.tlog else None
        if spec.scenario is not None:
            mission = make_mission(spec.scenario, row["seed"], params, settings)
        else:
            mission = CampaignManeuver(seed=row["seed"], params=params, maneuver=spec.maneuver, pilot=spec.pilot,
                                       stand=spec.stand, duration_s=spec.duration_s, amplitude=spec.amplitude,
                                       weather=Weather(params, settings))
        if spec.mode == "mavlink":
            res = fly_mission_mavlink(mission, params, tlog=tlog)
        else:
            res = fly_mission(mission, params, tlog=tlog)
        _finish(out, res)
        out["tlog"] = tlog
        if spec.analysis != "none" and tlog:
            flatten("a", _analyse(spec.analysis, tlog, params), out)
    except Exception as exc:  # noqa: BLE001 - a failing run is a result, not the end of the campaign
        _error(out, exc)
    out["wall_s"] = time.perf_counter() - t0
    return out


def run_batch(spec: Spec, rows: list) -> list:
    """Fly manoeuvre rows together on :mod:`sitl.batch` physics; a row that cannot start is an error row."""
    from campaign.flight import fly_maneuvers_batch  # start-up time: numba, scipy

    t0 = time.perf_counter()
    outs, todo = [], []
    for row in rows:
        out = _base(spec, row)
        try:
            todo.append((out, (model_params(spec, row), int(row["seed"]), settings_of(spec, row))))
        except Exception as exc:  # noqa: BLE001
            _error(out, exc)
            out["wall_s"] = 0.0
        outs.append(out)
    if todo:
        try:
            results = fly_maneuvers_batch([t[1] for t in todo], maneuver=spec.maneuver, pilot=spec.pilot,
                                          stand=spec.stand, duration_s=spec.duration_s, amplitude=spec.amplitude)
            for (out, _), res in zip(todo, results, strict=True):
                _finish(out, res)
        except Exception as exc:  # noqa: BLE001 - the whole batch failed: every row says why
            for out, _ in todo:
                _error(out, exc)
        wall = (time.perf_counter() - t0) / len(todo)
        for out, _ in todo:
            out["wall_s"] = wall
    return outs


def run_rows(spec: Spec, rows: list, out_dir: str | None = None) -> list:
    """The engine's task: result rows of ``rows`` (batch physics when the spec uses it)."""
    if spec.uses_batch_physics():
        return run_batch(spec, rows)
    return [run_one(spec, row, out_dir) for row in rows]
