"""Batch analysis over a directory of logs, and batch-physics flights against the vehicle path."""

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from campaign.batch import BatchError, analyse_logs, expand_logs


@pytest.mark.network
def test_batch_identify_over_a_directory_of_ten_logs(tmp_path, local_client, roll_logs):
    from sysid.identify import identify_log

    logs, flights = roll_logs
    rep = analyse_logs(logs, "identify", out_dir=tmp_path / "ident", client=local_client)
    rows = pq.read_table(rep["table"]).to_pylist()
    assert rep["logs"] == 10 and [r["run"] for r in rows] == list(range(10)) and rep["errors"] == 0
    key = "a.axes.roll.parameters.body.I_xx_kg_m2.mean"
    # the engine's row is what the library returns for that log
    direct = identify_log(rows[4]["log"]).axes["roll"].record["parameters"]["body.I_xx_kg_m2"]
    assert rows[4][key] == direct["mean"]
    assert rows[4]["a.axes.roll.parameters.body.I_xx_kg_m2.reason"] == direct.get("reason")
    # the estimate finds each airframe's inertia within 3 standard deviations of its fit where it is reported,
    # and it is reported on most flights (a 3211 at 0.9 stick, ROLL_LOGS); where issue 24's evidence gates
    # withhold it the row says why and carries no number
    reported = 0
    for r in rows:
        true = flights[int(r["log"][-7:-5])]["p.body.I_xx_kg_m2"]
        std = r["a.axes.roll.parameters.body.I_xx_kg_m2.std"]
        reason = r["a.axes.roll.parameters.body.I_xx_kg_m2.reason"]
        if r[key] is None:
            assert reason and "not identifiable" in reason and std is None, (r["log"], reason, std)
            continue
        reported += 1
        assert reason is None and abs(r[key] - true) < 3 * std, (r["log"], r[key], true, std, reason)
    assert reported >= 8, [r["a.axes.roll.parameters.body.I_xx_kg_m2.reason"] for r in rows]


def test_expand_logs_errors(tmp_path):
    with pytest.raises(BatchError, match="no logs found"):
        expand_logs(tmp_path)
    with pytest.raises(BatchError, match="no such log"):
        expand_logs(tmp_path / "nope.tlog")


@pytest.fixture
def one_numba_thread():
    """The batch kernel on one thread: a 2-helicopter call on a busy 2-core machine otherwise waits for its
    second thread every frame (tests/sitl/test_batch.py checks the kernel on every thread)."""
    import numba

    n = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(n)


def test_batch_physics_flight_equals_the_vehicle_flight_row_by_row(one_numba_thread):
    """Manoeuvres on sitl.batch give each row exactly what the headless vehicle gives it alone."""
    from campaign.flight import CampaignManeuver, Weather, fly_maneuvers_batch, fly_mission
    from campaign.spec import SETTINGS
    from sitl.params import load_params

    base = load_params()
    wind = dict(SETTINGS, **{"wind.speed_m_s": 1.0, "gust.speed_m_s": 2.5, "gust.start_s": 4.0})
    rows = [(base, 21, wind), (base.with_values({"body.I_yy_kg_m2": 0.2, "body.mass_kg": 1.5}), 22, dict(SETTINGS))]
    kw = dict(maneuver="doublet:roll", pilot="hover", stand="free", duration_s=6.0)
    batch = fly_maneuvers_batch(rows, **kw)
    alone = fly_maneuvers_batch(rows[1:], **kw)
    assert alone[0]["metrics"] == batch[1]["metrics"]
    for (params, seed, settings), b in zip(rows, batch, strict=True):
        m = CampaignManeuver(seed=seed, params=params, weather=Weather(params, settings), **kw)
        v = fly_mission(m, params)
        assert v["metrics"] == b["metrics"] and v["passed"] == b["passed"]
    assert batch[0]["metrics"] != batch[1]["metrics"]
    assert batch[0]["metrics"]["max_height_m"] > 0.5      # it took off


MANEUVER_ROWS = """
[campaign]
name = "maneuver-rows"
runs = 3
seed = 13
[flight]
maneuver = "doublet:pitch"
pilot = "hover"
duration_s = 6.0
physics = "{physics}"
batch_size = 2
[gust]
speed_m_s = 2.0
start_s = 3.0
[dispersions]
"body.I_yy_kg_m2" = {{ dist = "uniform", low = 0.7, high = 1.3, relative = true }}
"wind.speed_m_s" = {{ dist = "uniform", low = 0.0, high = 2.0 }}
"""


def test_a_campaign_of_piloted_manoeuvres_flies_batch_physics_and_gets_the_vehicle_rows(one_numba_thread):
    """A headless campaign of manoeuvres with the built-in pilot runs on sitl.batch by itself (physics = "auto"),
    in tasks of batch_size rows, and its rows are the rows of the same plan flown on the vehicle path."""
    from campaign.engine import chunks
    from campaign.runs import TIMING_COLUMNS, run_rows
    from campaign.spec import parse_spec, plan

    auto, vehicle = (parse_spec(MANEUVER_ROWS.format(physics=p)) for p in ("auto", "vehicle"))
    assert auto.uses_batch_physics() and not vehicle.uses_batch_physics()
    rows = plan(auto)
    assert rows == plan(vehicle)
    tasks = chunks(auto, rows)
    assert [len(t) for t in tasks] == [2, 1] and [len(t) for t in chunks(vehicle, rows)] == [1, 1, 1]
    batch = [r for t in tasks for r in run_rows(auto, t)]
    alone = run_rows(vehicle, rows)
    assert batch[0]["wall_s"] == batch[1]["wall_s"]      # one batch: its wall time shared by its rows
    skip = set(TIMING_COLUMNS) | {"spec_sha256"}
    for b, v in zip(batch, alone, strict=True):
        assert b["status"] != "error" and b["m.max_height_m"] > 0.5, b
        assert {k: x for k, x in b.items() if k not in skip} == {k: x for k, x in v.items() if k not in skip}
    assert batch[0]["m.max_tilt_deg"] != batch[1]["m.max_tilt_deg"]


@pytest.mark.network
def test_identify_and_discrepancy_take_several_logs_on_the_command_line(tmp_path, roll_logs, dask_processes,
                                                                      capsys):
    """``heli-sitl identify|discrepancy`` with a directory or a glob: a batch on the engine, one table."""
    from heli_sitl.cli import main

    logs, _ = roll_logs
    three = tmp_path / "three"
    three.mkdir()
    for n in (1, 5, 8):
        shutil.copy(logs / f"flight-{n:02d}.tlog", three)
    engine = ["--scheduler", dask_processes]
    # a batch needs its output directory, and refuses the options of one log's output; neither reaches Dask
    assert main(["identify", str(three)] + engine) == 2
    assert "give its directory with --out DIR" in capsys.readouterr().err
    assert main(["identify", str(three), "--out", str(tmp_path / "x"), "--plot", str(tmp_path / "p")] + engine) == 2
    assert "--plot: for one log only" in capsys.readouterr().err
    # a directory: one row per log, each what the command gives that log alone
    assert main(["identify", str(three), "--out", str(tmp_path / "ident"), "--axis", "roll", "--json"] + engine) == 0
    rep = json.loads(capsys.readouterr().out)
    rows = pq.read_table(rep["table"]).to_pylist()
    assert rep["logs"] == 3 and rep["errors"] == 0
    assert [Path(r["log"]).name for r in rows] == ["flight-01.tlog", "flight-05.tlog", "flight-08.tlog"]
    assert main(["identify", str(three / "flight-05.tlog"), "--json"]) == 0      # one file: the old handler
    alone = json.loads(capsys.readouterr().out)["axes"]["roll"]["parameters"]["body.I_xx_kg_m2"]
    assert rows[1]["a.axes.roll.parameters.body.I_xx_kg_m2.mean"] == alone["mean"]
    assert rows[1]["a.axes.roll.parameters.body.I_xx_kg_m2.std"] == alone["std"]
    # a glob, with the read options passed to each log's analysis: no vehicle 7 in these logs
    assert main(["discrepancy", str(three / "flight-0[15].tlog"), "--sysid", "7", "--out", str(tmp_path / "disc"),
                 "--json"] + engine) == 0
    rep = json.loads(capsys.readouterr().out)
    rows = pq.read_table(rep["table"]).to_pylist()
    assert rep["logs"] == 2 and rep["errors"] == 2 and [Path(r["log"]).name for r in rows] == ["flight-01.tlog",
                                                                                                 "flight-05.tlog"]
    assert all(r["status"] == "error" and "7" in r["error"] for r in rows), [r["error"] for r in rows]
