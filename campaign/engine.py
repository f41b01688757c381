"""The engine: plan rows through Dask distributed, results streamed into Parquet.

Cluster
-------
Without a scheduler address, :func:`open_client` starts an embedded
``distributed.LocalCluster`` on 127.0.0.1: one worker process per core
(``processes=True``, ``threads_per_worker=1``, one numba thread per worker: the
physics is numba and the pilot Python, so processes, not threads, give parallelism). With ``tcp://HOST:8786`` it
connects to a running ``dask scheduler`` whose ``dask worker`` processes have this
package installed (docs/campaigns.md).

Streaming and fault tolerance
-----------------------------
Tasks are chunks of plan rows (:func:`campaign.runs.run_rows`; one row, or a batch of
manoeuvre rows on batch physics), keyed by their first run so a key names its rows.
At most a few tasks per worker are in flight; results come back through
``as_completed`` and are appended to the store, then the future is released: the
client holds a bounded number of result rows, never the logs (tlogs are written by
the workers into ``DIR/tlogs``, which on a cluster must be a shared directory).

The store (:class:`ResultStore`) is a journal of small Parquet parts
(``DIR/parts/part-NNNNNN.parquet``, each written to a temporary name and renamed, so
a part is whole or absent) plus the consolidated table ``DIR/results.parquet``,
rewritten from the parts when the campaign ends (also when it is interrupted). A
killed client therefore loses at most the rows not yet flushed (one flush interval);
a killed worker loses nothing that finished: Dask reruns its tasks elsewhere (they
are pure: a row's result depends only on the spec and the row). ``resume`` skips
every run already in the store.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from campaign.rows import package_version
from campaign.runs import run_rows
from campaign.spec import Spec, plan
from sitl.errors import HeliSitlError

#: Rows per Parquet part at most, and the longest wait (s) before a flush.
FLUSH_ROWS = 64
FLUSH_S = 2.0


class EngineError(HeliSitlError):
    """The engine could not start or reach its cluster; the message says which."""


def open_client(scheduler: str | None = None, workers: int | None = None, dashboard: bool = True,
                timeout_s: float = 30.0):
    """``(client, cluster or None)``: connect to ``scheduler``, or start a LocalCluster of ``workers`` processes.

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running scheduler.
    workers : int, optional
        Worker processes of the embedded cluster (default: one per core).
    dashboard : bool
        Serve the Dask dashboard (needs bokeh) on a free loopback port.
    """
    from distributed import Client, LocalCluster  # start-up time

    if scheduler:
        try:
            return Client(scheduler, timeout=f"{timeout_s}s"), None
        except (OSError, TimeoutError) as exc:
            raise EngineError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
    n = int(workers) if workers else (os.cpu_count() or 1)
    if n < 1:
        raise EngineError(f"--workers must be >= 1, got {n}")
    dash = "127.0.0.1:0" if dashboard and _has_bokeh() else None
    # without a dashboard the scheduler still serves its HTTP endpoints (health, metrics), by default on port
    # 8787: on a free loopback port instead, so that a second cluster on the machine neither clashes nor warns
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=dash, silence_logs=40, env=worker_environ(),
                           scheduler_kwargs=None if dash else {"dashboard_address": "127.0.0.1:0"})
    try:
        return Client(cluster), cluster
    except Exception:
        cluster.close()
        raise


def worker_environ() -> dict:
    """Environment of the embedded cluster's workers: one numba thread each (the workers are the parallelism).

    Dask's nanny already gives each worker one OpenMP / BLAS thread; without this, every
    worker process would also start a numba thread per core for :mod:`sitl.batch`, and
    ``N`` workers on ``N`` cores would run ``N * N`` threads. A ``NUMBA_NUM_THREADS`` set
    in the caller's environment is kept.
    """
    return {} if "NUMBA_NUM_THREADS" in os.environ else {"NUMBA_NUM_THREADS": "1"}


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def dashboard_link(client) -> str | None:
    """The dashboard address, when the scheduler serves one."""
    try:
        info = client.scheduler_info()
        services = info.get("services", {})
    except Exception:  # noqa: BLE001
        return None
    if "dashboard" not in services:
        return None
    return client.dashboard_link


class ResultStore:
    """Result rows as Parquet parts under ``DIR/parts`` and one table ``DIR/results.parquet``."""

    def __init__(self, out_dir: str | Path, spec: Spec | None = None):
        self.dir = Path(out_dir)
        self.parts = self.dir / "parts"
        self.parts.mkdir(parents=True, exist_ok=True)
        self.table_path = self.dir / "results.parquet"
        self.spec = spec
        self._buffer: list[dict] = []
        self._last_flush = time.monotonic()
        existing = sorted(self.parts.glob("part-*.parquet"))
        self._next = 1 + max((int(p.stem.split("-")[1]) for p in existing), default=0)

    def done_runs(self) -> set:
        """Runs already stored (parts and the consolidated table)."""
        import pyarrow.parquet as pq  # start-up time

        done = set()
        for p in sorted(self.parts.glob("part-*.parquet")):
            done.update(pq.read_table(p, columns=["run"]).column("run").to_pylist())
        if self.table_path.exists():
            done.update(pq.read_table(self.table_path, columns=["run"]).column("run").to_pylist())
        return done

    def add(self, rows: list[dict]) -> None:
        self._buffer.extend(rows)
        if len(self._buffer) >= FLUSH_ROWS or time.monotonic() - self._last_flush >= FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one part (temporary name, then rename)."""
        self._last_flush = time.monotonic()
        if not self._buffer:
            return
        import pyarrow.parquet as pq  # start-up time

        table = _to_table(self._buffer)
        path = self.parts / f"part-{self._next:06d}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        self._next += 1
        self._buffer = []

    def consolidate(self) -> Path:
        """Rewrite ``results.parquet`` from every part (and the old table), sorted by run, one row per run."""
        import pyarrow as pa  # start-up time
        import pyarrow.compute as pc  # start-up time
        import pyarrow.parquet as pq  # start-up time

        self.flush()
        tables = [pq.read_table(p) for p in sorted(self.parts.glob("part-*.parquet"))]
        if self.table_path.exists():
            tables.insert(0, pq.read_table(self.table_path))
        if not tables:
            table = _to_table([])
        else:
            table = pa.concat_tables(tables, promote_options="permissive")
            table = table.take(pc.sort_indices(table, [("run", "ascending")]))
            # one row per run: a rerun (retried after a lost worker) keeps the last copy stored
            runs = table.column("run").to_pylist()
            last = {r: i for i, r in enumerate(runs)}
            table = table.take(sorted(last.values()))
        meta = dict(table.schema.metadata or {})
        if self.spec is not None:
            meta.update({b"heli_sitl.spec": self.spec.text.encode(),
                         b"heli_sitl.spec_sha256": self.spec.sha256.encode()})
        meta[b"heli_sitl.package_version"] = package_version().encode()
        table = table.replace_schema_metadata(meta)
        tmp = self.table_path.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.table_path)
        return self.table_path


def _to_table(rows: list[dict]):
    import pyarrow as pa  # start-up time

    if not rows:
        return pa.table({"run": pa.array([], pa.int64())})
    cols = list(dict.fromkeys(k for r in rows for k in r))
    data = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        kinds = {type(v) for v in vals if v is not None}
        if kinds and kinds <= {bool}:
            data[c] = pa.array(vals, pa.bool_())
        elif kinds and kinds <= {int, float} and bool not in kinds:
            data[c] = pa.array([None if v is None else float(v) for v in vals], pa.float64()) \
                if c not in ("run", "seed") else pa.array(vals, pa.int64())
        elif not kinds:
            data[c] = pa.array(vals, pa.null())
        else:
            data[c] = pa.array([None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals],
                               pa.string())
    return pa.table(data)


def chunks(spec: Spec, rows: list) -> list[list]:
    """Tasks of the plan: batches of ``spec.batch_size`` rows on batch physics, else one row each."""
    size = spec.batch_size if spec.uses_batch_physics() else 1
    return [rows[i:i + size] for i in range(0, len(rows), size)]


def write_plan(spec: Spec, out_dir: Path) -> list[dict]:
    """Write ``spec.toml`` and ``plan.parquet`` (run, seed, sampled parameters) to ``out_dir``; return the rows."""
    import pyarrow.parquet as pq  # start-up time

    rows = plan(spec)
    out_dir.mkdir(parents=True, exist_ok=True)
    spec_path = out_dir / "spec.toml"
    if spec_path.exists() and spec_path.read_text() != spec.text:
        raise EngineError(f"{out_dir} holds a campaign of another spec ({spec_path}); use a new --out directory")
    spec_path.write_text(spec.text)
    flat = [{"run": r["run"], "seed": r["seed"], **{f"p.{k}": v for k, v in r["params"].items()}} for r in rows]
    pq.write_table(_to_table(flat), out_dir / "plan.parquet")
    return rows


def run_campaign(spec: Spec, out_dir, *, scheduler: str | None = None, workers: int | None = None,
                 resume: bool = False, client=None, progress: bool = True, log=None, max_in_flight=None,
                 on_result=None) -> dict:
    """Run the campaign of ``spec`` into ``out_dir``; return ``{"table", "done", "failed", "errors", ...}``.

    Parameters
    ----------
    spec : campaign.spec.Spec
    out_dir : path
        Receives ``spec.toml``, ``plan.parquet`` (before anything runs), ``parts/``,
        ``results.parquet`` and ``tlogs/``.
    scheduler, workers :
        See :func:`open_client` (ignored when ``client`` is given).
    resume : bool
        Skip runs already stored; without it, an ``out_dir`` with results is refused.
    client : distributed.Client, optional
        Use this client (tests share one cluster).
    progress : bool
        Show a tqdm bar (runs done, failed, ETA) on stderr.
    log : callable(str), optional
        Where to print the dashboard address and notes.
    on_result : callable(list of rows), optional
        Called with each task's rows after they are stored (tests use it to interrupt).
    """
    from distributed import as_completed  # start-up time

    out_dir = Path(out_dir)
    store = ResultStore(out_dir, spec)
    done = store.done_runs()
    if done and not resume:
        raise EngineError(f"{out_dir} already holds {len(done)} results; pass --resume to continue it, or use a new "
                          "--out directory")
    rows = write_plan(spec, out_dir)
    todo = [r for r in rows if r["run"] not in done]
    tasks = chunks(spec, todo)
    own = client is None
    cluster = None
    if own:
        client, cluster = open_client(scheduler, workers)
    say = log or (lambda s: print(s, file=sys.stderr))
    link = dashboard_link(client)
    if link:
        say(f"Dask dashboard: {link}")
    bar = None
    if progress:
        from tqdm import tqdm  # start-up time

        bar = tqdm(total=len(rows), initial=len(done), unit="run", desc=spec.name, file=sys.stderr,
                   dynamic_ncols=True)
    n_done, n_failed, n_errors = 0, 0, 0
    t0 = time.perf_counter()
    in_flight = None
    try:
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        limit = max_in_flight or (2 * n_workers + 2)
        out_str = str(out_dir.resolve())
        pending = iter(tasks)

        def submit():
            chunk = next(pending, None)
            if chunk is None:
                return None
            return client.submit(run_rows, spec, chunk, out_str, key=f"heli-run-{spec.sha256[:12]}-{chunk[0]['run']}",
                                 pure=False, retries=2)

        ac = as_completed(loop=client.loop)     # this client's loop, not the default client's
        in_flight = ac
        for _ in range(limit):
            f = submit()
            if f is None:
                break
            ac.add(f)
        for fut in ac:
            result = fut.result()
            fut.release()
            store.add(result)
            for r in result:
                n_done += 1
                n_failed += r["status"] == "failed"
                n_errors += r["status"] == "error"
            if bar is not None:
                bar.update(len(result))
                bar.set_postfix(failed=n_failed, errors=n_errors, refresh=False)
            if on_result is not None:
                on_result(result)
            f = submit()
            if f is not None:
                ac.add(f)
    finally:
        if bar is not None:
            bar.close()
        if in_flight is not None and not own:   # interrupted on a shared client: stop what is still queued
            client.cancel(list(in_flight.futures))
        store.consolidate()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return {"table": str(store.table_path), "planned": len(rows), "skipped": len(done), "done": n_done,
            "failed": n_failed, "errors": n_errors, "wall_s": time.perf_counter() - t0}
