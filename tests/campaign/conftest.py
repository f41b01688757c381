"""Real Dask clusters for the campaign tests, started once per session, and the session's logs.

- ``local_client``: a LocalCluster of 2 worker processes on 127.0.0.1. Its workers are forked
  from a forkserver that has imported :mod:`_campaign_warm` (imports, numba kernels, pilot
  designs), so neither they nor a worker restarted after a SIGKILL pay a cold start.
- ``dask_processes``: a separate ``dask scheduler`` process and one ``dask worker`` process
  on loopback (the worker preloads :mod:`_campaign_warm`). They are launched as soon as either
  cluster is first needed and boot while the test process warms up.
- ``roll_logs``: a directory of 10 short roll-stand tlogs, flown once through the engine.

Every process is stopped at the end of the session, also when a test fails.
"""

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).parent


def _stop(proc, timeout_s=10.0):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=timeout_s)


def _worker_environ() -> dict:
    """The environment a Dask nanny gives the worker processes it spawns (one OpenMP / BLAS thread, ...)."""
    import dask
    import distributed  # noqa: F401 - loads its configuration

    return {k: str(v) for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()}


def _pythonpath() -> str:
    """PYTHONPATH with this directory first (where _campaign_warm is)."""
    return os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))


@contextlib.contextmanager
def _environ(values: dict):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="session")
def _dask_launch(tmp_path_factory):
    """Launch ``dask scheduler`` and ``dask worker`` (which waits for the scheduler file); do not wait."""
    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    procs = []

    # the worker imports _campaign_warm as it starts (--preload), while this process warms up too; without a
    # nanny it gets the nanny's environment here (one BLAS thread: workers are processes, not threads)
    env = dict(os.environ, **_worker_environ(), PYTHONPATH=_pythonpath())

    def launch(module, args, log):
        procs.append(subprocess.Popen([sys.executable, "-m", module] + args, stdout=open(d / log, "wb"),
                                      stderr=subprocess.STDOUT, start_new_session=True, env=env))

    try:
        launch("distributed.cli.dask_scheduler", ["--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                                  "--scheduler-file", str(sched_file)], "scheduler.log")
        # no nanny: one process (a nanny would be a second cold start)
        launch("distributed.cli.dask_worker", ["--scheduler-file", str(sched_file), "--no-nanny", "--nthreads",
                                               "1", "--host", "127.0.0.1", "--no-dashboard", "--preload",
                                               "_campaign_warm"], "worker.log")
        yield d, sched_file, procs
    finally:
        for p in reversed(procs):
            _stop(p)


@pytest.fixture(scope="session")
def warm_process():
    """This process warmed up (numba kernels compiled into their on-disk cache) before any worker starts."""
    import _campaign_warm  # noqa: F401 - importing it is the warm-up


@pytest.fixture(scope="session")
def local_client(_dask_launch, request):
    """A Client on a 2-process LocalCluster (127.0.0.1, no dashboard) of warm forked workers."""
    import multiprocessing.forkserver

    import dask
    from distributed import Client, LocalCluster
    from distributed.utils import get_mp_context

    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        # what the forkserver imports before it forks each worker (replacing distributed's own list); it
        # starts now, with the environment a nanny gives a spawned worker (its workers are forked: numpy is
        # loaded before the nanny could set it), and warms up while this process does
        # (PYTHONPATH: Python 3.11's forkserver does not take this process's sys.path for its preload,
        # and an ImportError there is silent)
        get_mp_context().set_forkserver_preload(["distributed", "_campaign_warm"])
        with _environ(dict(_worker_environ(), PYTHONPATH=_pythonpath())):
            multiprocessing.forkserver.ensure_running()
        request.getfixturevalue("warm_process")
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=50,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})   # HTTP endpoints off 8787
        try:
            client = Client(cluster)
            try:
                client.wait_for_workers(2, timeout=120)
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


@pytest.fixture(scope="session")
def dask_processes(_dask_launch, warm_process):
    """``tcp://127.0.0.1:PORT`` of the ``dask scheduler`` process, with its one ``dask worker`` connected."""
    from distributed import Client

    d, sched_file, procs = _dask_launch
    deadline = time.monotonic() + 120
    while not sched_file.exists():
        for p, log in zip(procs, ("scheduler.log", "worker.log"), strict=True):
            assert p.poll() is None, (d / log).read_text()
        assert time.monotonic() < deadline, "dask scheduler did not start within 120 s"
        time.sleep(0.1)
    address = json.loads(sched_file.read_text())["address"]
    with Client(address, timeout="60s") as c:
        c.wait_for_workers(1, timeout=120)
    return address


# the 3211 at 0.9 stick (its default 0.08 leaves the band about the pole without coherence under the tracker's
# 2 deg, and then sysid withholds I_xx on every flight), flown 9.5 s: 1 s of trim, the 7 s manoeuvre and 1.5 s
# after it, so the held-out last 30 % (6.65-9.5 s) holds the 1-1 pulses. Measured on this plan: I_xx reported on
# 9 of 10 flights, |error| <= 0.92 std; 0.8 stick: 4 (9 s) or 8 (9.5 s); 10.5 s: none ("the model does not
# predict" on a held-out stretch of trim). Over 30 noise seeds of the nominal airframe at 0.9 stick, 9.5 s: 23
# reported, 20 within 1.4 std; the other 3 took a delay of 1 sample (0 in the rest) and are ~15 % low, 6-7.5 std
# (their std is conditional on the delay); this plan has no such flight
ROLL_LOGS = """
[campaign]
name = "roll-logs"
runs = 10
seed = 3
[flight]
maneuver = "3211:roll"
pilot = "none"
stand = "roll"
amplitude = 0.9
duration_s = 9.5
[dispersions]
"body.I_xx_kg_m2" = { dist = "uniform", low = 0.7, high = 1.3, relative = true }
[record]
tlog = true
"""


@pytest.fixture(scope="session")
def roll_logs(tmp_path_factory, local_client):
    """``(directory, flights)``: 10 open-loop 3211 roll-stand tlogs (0.9 stick, 9.5 s each, inertia +-30 %) flown once
    through the engine, as ``flight-NN.tlog`` beside a file that is not a log; ``flights[NN]`` is that
    run's result row (its sampled parameters)."""
    import pyarrow.parquet as pq

    from campaign.engine import run_campaign
    from campaign.spec import parse_spec

    root = tmp_path_factory.mktemp("roll_logs")
    flown = run_campaign(parse_spec(ROLL_LOGS), root / "fly", client=local_client, progress=False)
    flights = {r["run"]: r for r in pq.read_table(flown["table"]).to_pylist()}
    assert len(flights) == 10 and all(r["status"] != "error" and r["tlog"] for r in flights.values()), flights
    day = root / "day"
    day.mkdir()
    for r in flights.values():
        shutil.copy(r["tlog"], day / f"flight-{r['run']:02d}.tlog")
    (day / "notes.txt").write_text("not a log")
    return day, flights

