"""Designed flights flown through the vehicle: ``heli-sitl simulate --flight-plan`` and the MAVSDK scenario.

Oracle: control.flightplan.fly_plan flies the same plan on the simulator directly; the tlog's
LOCAL_POSITION_NED must follow it, and show the plan's set-point legs.
"""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import mavutil

from control.flightplan import DesignedFlight, Excitation, Leg, fly_plan
from heli_sitl.cli import main
from sitl.params import load_params

#: 2 m north at 0.8 m, then 1.5 m east climbing to 1.2 m, flown once; a small roll and collective multisine.
PLAN = DesignedFlight(14.0, 0.8, (Leg(1.0, 2.0, 0.0, 0.8, 1.0), Leg(1.0, 2.0, 1.5, 1.2, 1.0)), repeat_legs=False,
                      excitation=Excitation({"heave": 0.03, "roll": 0.04}, seed=5))


def _positions(path):
    log = mavutil.mavlink_connection(str(path))
    rows = []
    while (msg := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        rows.append((msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z))
    return np.array(rows)


def test_simulate_flight_plan_writes_a_tlog_with_the_legs(tmp_path, capsys):
    plan_file = PLAN.save(tmp_path / "plan.json")
    tlog = tmp_path / "plan.tlog"
    assert main(["simulate", "--flight-plan", str(plan_file), "--tlog", str(tlog), "--seed", "3"]) == 0
    rows = _positions(tlog)
    t, pos = rows[:, 0], rows[:, 1:]
    assert t[-1] == pytest.approx(14.0) and len(t) >= 700          # the plan's duration at 50 Hz
    # the same flight as the simulator flown directly (the vehicle sends the reading as float32, which the
    # closed loop carries on: under a millimetre here); the tlog's z is the skid height, the simulator's has
    # the ground at ground_z_m
    ref = fly_plan(load_params(), PLAN, seed=3)
    n = len(ref["t_s"])
    np.testing.assert_allclose(pos[:n, :2], ref["pos_I_m"][:, :2], atol=5e-3)
    np.testing.assert_allclose(pos[:n, 2] + ref["pos_I_m"][0, 2] - pos[0, 2], ref["pos_I_m"][:, 2], atol=5e-3)
    # the legs: first 2 m north at 0.8 m (east still 0), then 1.5 m east at 1.2 m
    first = np.argmax(pos[:, 0] > 1.8)
    assert first > 0 and abs(pos[first, 1]) < 0.3 and 0.6 < -pos[first, 2] < 1.0
    end = pos[t > 13.0].mean(axis=0)
    np.testing.assert_allclose(end, [2.0, 1.5, -1.2], atol=0.2)


def test_simulate_flight_plan_of_the_hover_tour_is_the_discrepancy_tlog(tmp_path, capsys):
    """The hover tour written as a plan file, through the CLI, gives byte for byte the tlog of
    experiments.discrepancy_flights.fly_tlog (the discrepancy workflow's synthetic tlog) with the same seed."""
    from experiments.discrepancy_flights import designed_flight, fly_tlog

    plan_file = designed_flight(seed=2, duration_s=10.0).save(tmp_path / "tour.json")
    ours, ref = tmp_path / "ours.tlog", tmp_path / "ref.tlog"
    assert main(["simulate", "--flight-plan", str(plan_file), "--tlog", str(ours), "--seed", "2"]) == 0
    fly_tlog(ref, duration_s=10.0, seed=2)
    assert ours.read_bytes() == ref.read_bytes() and ours.stat().st_size > 100_000


def test_simulate_flight_plan_refuses_other_pilots(tmp_path, capsys):
    plan_file = PLAN.save(tmp_path / "plan.json")
    for extra, word in ((["--maneuver", "3211"], "--maneuver"), (["--pilot", "hover"], "--pilot"),
                        (["--stand", "roll"], "--stand")):
        assert main(["simulate", "--flight-plan", str(plan_file), "--tlog", str(tmp_path / "x.tlog")] + extra) == 2
        err = capsys.readouterr().err.strip()
        assert word in err and len(err.splitlines()) == 1
    assert main(["simulate", "--flight-plan", str(plan_file), "--tlog", str(plan_file)]) == 2
    assert "would overwrite the flight plan" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "heli-sitl flight plan", "version": 1, "duration_s": 10}')
    assert main(["simulate", "--flight-plan", str(bad), "--tlog", str(tmp_path / "x.tlog")]) == 2
    err = capsys.readouterr().err.strip()
    assert "missing field 'takeoff_height_m'" in err and len(err.splitlines()) == 1


@pytest.mark.network
@pytest.mark.mavsdk
def test_flight_plan_scenario_flies_the_plan_live(tmp_path):
    """The MAVSDK scenario against a started vehicle (lockstep, loopback, stopped by the runner): a 12 s plan,
    as fast as it goes; the tlog shows the legs and the sticks came from the scenario's MAVSDK link."""
    from flightlog.tlog import read_tlog
    from scenarios.cli import format_result
    from scenarios.library import SCENARIOS

    plan = DesignedFlight(12.0, 0.8, (Leg(1.0, 1.5, 0.0, 0.8, 1.0), Leg(1.0, 1.5, 1.0, 1.1, 1.0)),
                          repeat_legs=False, excitation=Excitation({"heave": 0.03, "roll": 0.04}, seed=5))
    plan_file = plan.save(tmp_path / "plan.json")
    tlog = tmp_path / "fp.tlog"
    res = SCENARIOS["flight-plan"].run(seed=0, speedup=None, tlog=str(tlog), plan_path=str(plan_file))
    assert res["passed"], format_result(res)
    assert res["metrics"]["legs_started"] == 2
    rows = _positions(tlog)
    pos = rows[:, 1:]
    first = np.argmax(pos[:, 0] > 1.3)
    assert first > 0 and abs(pos[first, 1]) < 0.3                 # 1.5 m north first, east still 0
    assert np.any((np.abs(pos[:, 0] - 1.5) < 0.3) & (np.abs(pos[:, 1] - 1.0) < 0.2) & (pos[:, 2] < -0.9))
    assert -pos[-1, 2] < 0.1                                       # landed at the end
    log = read_tlog(str(tlog))
    ov = log["RC_CHANNELS_OVERRIDE"]
    ours = ov["_srcSystem"] == 245                                 # MAVSDK's ground-station id
    assert ours.sum() > 0.9 * 12.0 / 0.02
