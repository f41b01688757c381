"""Batch analysis: identify or discrepancy over many logs, on the campaign engine, into one table.

:func:`analyse_logs` expands a glob or a directory into tlogs, runs
:func:`analyse_one` on each through Dask (the same engine and store as campaigns:
``DIR/results.parquet``, one row per log, ``--resume`` skips logs already done) and
returns the table's path. A log that cannot be analysed is a row with its error, not
the end of the batch.

:func:`analyse_one` (:mod:`campaign.analysis`, re-exported here with :data:`KINDS`,
:data:`READ_OPTIONS` and :class:`BatchError`) calls the public entry points of ``sysid`` only:
:func:`sysid.identify.identify_log` and :func:`sysid.discrepancy.pipeline.analyse_log` (which
writes its per-log report under ``DIR/discrepancy/<log stem>/``).
"""

from __future__ import annotations

import glob
import os
import socket
import time
from pathlib import Path

from campaign.analysis import KINDS, READ_OPTIONS, BatchError, analyse_one, figures  # noqa: F401 - re-exported
from campaign.rows import package_version

#: The log files a directory is searched for (every format the log layer reads, docs/logs.md).
LOG_SUFFIXES = (".tlog", ".bin", ".log", ".ulg", ".csv")


def expand_logs(pattern) -> list[str]:
    """Sorted log paths of a directory (files with a :data:`LOG_SUFFIXES` suffix in it), a glob, or a list of
    either."""
    items = [pattern] if isinstance(pattern, (str, os.PathLike)) else list(pattern)
    out = []
    for item in items:
        item = os.fspath(item)
        if os.path.isdir(item):
            out.extend(p for suffix in LOG_SUFFIXES for p in glob.glob(os.path.join(item, "*" + suffix)))
        elif any(c in item for c in "*?["):
            out.extend(glob.glob(item, recursive=True))
        elif os.path.exists(item):
            out.append(item)
        else:
            raise BatchError(f"no such log, directory or glob match: {item}")
    out = sorted(set(os.path.abspath(p) for p in out if os.path.isfile(p)))
    if not out:
        raise BatchError(f"no logs found in {', '.join(map(os.fspath, items))} (a directory is searched for "
                         f"{', '.join('*' + x for x in LOG_SUFFIXES)})")
    return out


def _analyse_task(paths: list, kind: str, params, out_dir, options: dict) -> list:
    """Engine task: one result row per log (errors recorded)."""
    rows = []
    for i, path in paths:
        t0 = time.perf_counter()
        row = {"run": i, "log": path, "kind": kind, "status": "passed", "passed": True, "error": None,
               "worker": f"{socket.gethostname()}:{os.getpid()}", "package_version": package_version()}
        try:
            for k, v in analyse_one(path, kind, params=params, out_dir=out_dir, **options).items():
                row[f"a.{k}"] = v
        except Exception as exc:  # noqa: BLE001 - a bad log is a row, not the end of the batch
            row.update(status="error", passed=False, error=f"{type(exc).__name__}: {exc}")
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
    return rows


def analyse_logs(logs, kind: str = "identify", *, out_dir, params=None, scheduler=None, workers=None, client=None,
                 resume: bool = False, progress: bool = False, **options) -> dict:
    """Analyse every log of ``logs`` (glob, directory or list) on the engine; one table in ``out_dir``.

    Returns ``{"table": path, "logs": n, "errors": k, "wall_s": s}``.
    """
    from distributed import as_completed  # start-up time

    from campaign.engine import ResultStore, dashboard_link, open_client

    if kind not in KINDS:
        raise BatchError(f"unknown analysis {kind!r}; choose from {', '.join(KINDS)}")
    paths = expand_logs(logs)
    out_dir = Path(out_dir)
    store = ResultStore(out_dir)
    done = store.done_runs() if resume else set()
    if not resume and done:
        raise BatchError(f"{out_dir} already holds results; pass --resume or use a new --out directory")
    todo = [(i, p) for i, p in enumerate(paths) if i not in done]
    own = client is None
    cluster = None
    if own:
        client, cluster = open_client(scheduler, workers)
    t0 = time.perf_counter()
    errors = 0
    bar = None
    try:
        link = dashboard_link(client)
        if link and progress:
            print(f"Dask dashboard: {link}")
        if progress:
            from tqdm import tqdm  # start-up time

            bar = tqdm(total=len(paths), initial=len(done), unit="log", desc=kind)
        futs = [client.submit(_analyse_task, [item], kind, params, str(out_dir.resolve()), options, pure=False,
                              key=f"heli-{kind}-{item[0]}-{abs(hash(item[1])) % 10**8}", retries=2) for item in todo]
        for fut in as_completed(futs, loop=client.loop):     # this client's loop, not the default client's
            rows = fut.result()
            fut.release()
            store.add(rows)
            errors += sum(r["status"] == "error" for r in rows)
            if bar is not None:
                bar.update(len(rows))
    finally:
        if bar is not None:
            bar.close()
        store.consolidate()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return {"table": str(store.table_path), "logs": len(paths), "analysed": len(todo), "errors": errors,
            "wall_s": time.perf_counter() - t0}
