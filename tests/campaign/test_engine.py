"""The engine on real Dask clusters: determinism, resume, a killed worker, failing runs."""

import os
import signal
from concurrent.futures import ThreadPoolExecutor

import pyarrow.parquet as pq
import pytest

from campaign.engine import EngineError, run_campaign
from campaign.runs import TIMING_COLUMNS
from campaign.spec import load_spec

pytestmark = pytest.mark.network

GUST = """
[campaign]
name = "gust-test"
runs = 2
seed = 11
[flight]
scenario = "gust"
[gust]
from_deg = 90.0
[dispersions]
"body.I_xx_kg_m2" = { dist = "uniform", low = 0.8, high = 1.2, relative = true }
"gust.speed_m_s" = { dist = "uniform", low = 0.0, high = 3.0 }
"""

# a cheap flight: open loop on the roll stand, a 2 s doublet (4 s of simulation)
CHEAP = """
[campaign]
name = "cheap"
runs = 8
seed = 5
[flight]
maneuver = "doublet:roll"
pilot = "none"
stand = "roll"
[dispersions]
"body.I_xx_kg_m2" = { dist = "uniform", low = 0.9, high = 1.1, relative = true }
"""


def _rows(path):
    t = pq.read_table(path)
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in t.to_pylist()]


def _spec(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return load_spec(p)


@pytest.fixture(scope="module")
def cheap_ref(tmp_path_factory, local_client):
    """The undisturbed campaign of CHEAP: its spec and rows (the reference of resume and of a killed worker)."""
    d = tmp_path_factory.mktemp("cheap_ref")
    spec = _spec(d, CHEAP)
    return spec, _rows(run_campaign(spec, d / "ref", client=local_client, progress=False)["table"])


def test_one_and_two_workers_give_identical_rows(tmp_path, local_client, dask_processes):
    from campaign.cli import main_campaign

    spec_path = tmp_path / "gust.toml"
    spec_path.write_text(GUST)
    # one worker: separate `dask scheduler` + `dask worker` processes, through the command's library entry
    # (in a thread, at the same time as the two workers of the LocalCluster: three processes share the cores)
    with open(os.devnull, "w") as null, ThreadPoolExecutor(1) as ex:
        one = ex.submit(main_campaign, spec_path, out=tmp_path / "one", scheduler=dask_processes, as_json=True,
                        stream=null)
        two = run_campaign(load_spec(spec_path), tmp_path / "two", client=local_client, progress=False)
        one = one.result()
    a, b = _rows(two["table"]), _rows(one["run"]["table"])
    assert [r["run"] for r in a] == [0, 1]
    assert a == b
    assert all(r["status"] in ("passed", "failed") and r["m.max_attitude_error_deg"] > 0 for r in a)
    # the sampled parameters are the plan's, and the summary was written beside the table
    plan = pq.read_table(tmp_path / "two" / "plan.parquet").to_pylist()
    assert [p["p.gust.speed_m_s"] for p in plan] == [r["p.gust.speed_m_s"] for r in a]
    assert (tmp_path / "one" / "summary.html").exists() and one["summary"]["runs"] == 2


def test_resume_after_an_interrupted_campaign(tmp_path, local_client, cheap_ref):
    spec, ref = cheap_ref

    seen = []

    def interrupt(rows):
        seen.extend(rows)
        if len(seen) >= 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, tmp_path / "cut", client=local_client, progress=False, on_result=interrupt,
                     max_in_flight=2)
    partial = _rows(tmp_path / "cut" / "results.parquet")
    assert 3 <= len(partial) < 8
    with pytest.raises(EngineError, match="--resume"):
        run_campaign(spec, tmp_path / "cut", client=local_client, progress=False)
    rep = run_campaign(spec, tmp_path / "cut", client=local_client, progress=False, resume=True)
    assert rep["skipped"] == len(partial) and rep["done"] == 8 - len(partial)
    assert _rows(tmp_path / "cut" / "results.parquet") == ref


def test_a_failing_run_is_recorded_and_the_campaign_goes_on(tmp_path, local_client):
    # a normal draw is unbounded: most of these masses are outside the model's range
    spec = _spec(tmp_path, CHEAP.replace("runs = 8", "runs = 6")
                 + '"body.mass_kg" = { dist = "normal", mean = 1.36, sd = 60.0 }\n')
    rep = run_campaign(spec, tmp_path / "fail", client=local_client, progress=False)
    rows = pq.read_table(rep["table"]).to_pylist()
    assert len(rows) == 6
    bad = [r for r in rows if not 0.05 <= r["p.body.mass_kg"] <= 50]
    good = [r for r in rows if 0.05 <= r["p.body.mass_kg"] <= 50]
    assert bad, "the seed gave no out-of-range mass"
    for r in bad:
        assert r["status"] == "error" and "body.mass_kg" in r["error"] and r["passed"] is False
    for r in good:
        assert r["status"] in ("passed", "failed") and r["error"] is None
    from campaign.summary import write_summary

    s = write_summary(rep["table"], make_plots=False)
    assert s["errors"] == len(bad) and s["runs"] == 6


def test_a_killed_worker_loses_no_finished_row_and_its_runs_are_retried(tmp_path, local_client, cheap_ref):
    spec, ref = cheap_ref
    killed = {}
    finished_before = []

    def kill_once(rows):
        finished_before.extend(r["run"] for r in rows)
        if killed:
            return
        for addr, keys in local_client.processing().items():
            if keys:
                pid = local_client.run(os.getpid, workers=[addr])[addr]
                killed.update(pid=pid, keys=list(keys))
                os.kill(pid, signal.SIGKILL)
                return

    rep = run_campaign(spec, tmp_path / "kill", client=local_client, progress=False, on_result=kill_once,
                       max_in_flight=4)
    assert killed, "no worker was busy to kill"
    rows = _rows(rep["table"])
    assert rows == ref                        # every run once, identical to the undisturbed campaign
    retried = {int(k.rsplit("-", 1)[1]) for k in killed["keys"]}
    assert retried <= {r["run"] for r in rows} and retried.isdisjoint(finished_before[:1])
    # (last in the module: the nanny restarts the killed worker, which the other tests need not wait for)


def test_a_cluster_without_a_dashboard_keeps_off_port_8787(recwarn):
    """Without a dashboard the scheduler still serves its HTTP endpoints, by default on 8787; with that port taken
    (another cluster, or anything else) the engine's cluster binds a free loopback port and says nothing."""
    import errno
    import socket

    from campaign.engine import open_client

    with socket.socket() as taken:
        try:
            taken.bind(("127.0.0.1", 8787))
            taken.listen()
        except OSError as exc:   # only "already taken by something else" is the same condition
            assert exc.errno == errno.EADDRINUSE, exc
        client, cluster = open_client(workers=1, dashboard=False)
        try:
            port = cluster.scheduler.http_server.port
            host = cluster.scheduler.http_server.address
        finally:
            client.close()
            cluster.close()
    assert port != 8787 and host == "127.0.0.1"
    assert not [w for w in recwarn if "8787" in str(w.message)], [str(w.message) for w in recwarn]
