"""Every scenario against a real vehicle process on loopback, through the real MAVSDK.

Each test starts ``heli-sitl run --lockstep`` on a free UDP port and stops it
(the runner's ``finally``); every wait is bounded. A failing scenario fails the
test with its verdict and metrics in the message.
"""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from scenarios import runner as rn
from scenarios.cli import format_result
from scenarios.library import SCENARIOS, Hover

pytestmark = [pytest.mark.network, pytest.mark.mavsdk]


def _check(res):
    assert res["passed"], "scenario failed:\n" + format_result(res)


#: flown in the extended run only (-m extended): the default run keeps one scenario of each kind (hover, a
#: cyclic stand, the heave stand, failsafe, gust), so the suite fits the 2-core machine's 10 minutes
_EXTENDED_SCENARIOS = ("setpoints", "stand-pitch", "stand-yaw", "free-flight")


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.extended) if n in _EXTENDED_SCENARIOS else n
                                  for n in ("hover", "setpoints", "stand-roll", "stand-pitch", "stand-yaw",
                                            "stand-heave", "free-flight", "failsafe", "gust")])
def test_scenario_passes(name, tmp_path):
    res = SCENARIOS[name].run(seed=0, speedup=None, tlog=str(tmp_path / f"{name}.tlog"))
    _check(res)
    assert res["sim_time_s"] > 10.0
    if name == "hover":
        assert res["metrics"]["max_position_error_m"] < 0.3
        assert res["metrics"]["hold_window_s"] >= 30.0
    if name == "gust":
        assert res["metrics"]["flybar_off_worse"] is True
    if name == "setpoints":
        assert len(res["metrics"]["corner_errors_m"]) == 4
    if name.startswith("stand-"):
        from flightlog.tlog import read_tlog

        log = read_tlog(str(tmp_path / f"{name}.tlog"))
        ov = log["RC_CHANNELS_OVERRIDE"]
        ours = ov["_srcSystem"] == 245  # MAVSDK's ground-station id
        assert ours.sum() > 0.95 * res["frames"]
        att = log["ATTITUDE"]
        assert len(att["time_boot_ms"]) >= 2000  # >= 40 s at 50 Hz
        assert np.all(np.diff(att["time_boot_ms"]) == 20)
    if name == "stand-heave":
        # the session's tlog, over the excitation span the verdict reports, identifies the compliance
        # (height and the IMU's vertical acceleration) to within 5 % of the flown model
        from sysid.identify import identify_log

        m = res["metrics"]
        r = identify_log(str(tmp_path / "stand-heave.tlog"), axis="heave",
                         window_s=(m["excitation_start_s"], m["excitation_end_s"])).axes["heave"].record
        assert r["heave_sensors"] == "height+accel"
        for pname, truth in (("effects.collective_compliance.K5_per_s", 27.7),
                             ("effects.collective_compliance.K6_per_s2", 5760.0)):
            assert r["parameters"][pname]["mean"] == pytest.approx(truth, rel=0.05), pname


def _stream(path, msg, fields):
    from flightlog.tlog import read_tlog

    log = read_tlog(path)
    return np.column_stack([log[msg][f] for f in fields])


@pytest.mark.extended
@pytest.mark.slow
def test_same_seed_same_flight_at_1x_and_10x_other_seed_other_flight(tmp_path):
    """Lockstep + time_boot_ms: the flight, its verdict and its metrics do not depend on the pace."""
    a = SCENARIOS["failsafe"].run(seed=4, speedup=1.0, tlog=str(tmp_path / "a.tlog"))
    b = SCENARIOS["failsafe"].run(seed=4, speedup=10.0, tlog=str(tmp_path / "b.tlog"))
    _check(a)
    _check(b)
    assert a["metrics"] == b["metrics"]
    # the pace was what was asked for (1x within 10 %; 10x is a ceiling: on a loaded
    # 2-core machine the round trip may allow less, which must not change anything)
    assert 0.9 < a["speedup_achieved"] < 1.1
    assert 3.0 < b["speedup_achieved"] < 11.0
    # what the vehicle sent is the same, sample for sample
    for msg, fields in (("ATTITUDE", ("time_boot_ms", "roll", "pitch", "yaw")),
                        ("LOCAL_POSITION_NED", ("time_boot_ms", "x", "y", "z")),
                        ("SIM_STATE", ("roll", "pitch", "yaw", "lat_int", "lon_int", "alt"))):
        sa, sb = _stream(a["tlog"], msg, fields), _stream(b["tlog"], msg, fields)
        n = min(len(sa), len(sb))
        assert n > 600
        np.testing.assert_array_equal(sa[:n], sb[:n])
    # another seed: other noise, other flight, same verdict
    c = SCENARIOS["failsafe"].run(seed=5, speedup=None)
    _check(c)
    assert c["metrics"]["drop_during_failsafe_m"] != a["metrics"]["drop_during_failsafe_m"]


def test_no_vehicle_fails_with_reason_not_hang():
    port = rn.free_udp_port()
    t0 = time.monotonic()
    res = rn.run_mission(Hover(seed=0), connect=f"udpin://127.0.0.1:{port}", connect_timeout_s=1.0)
    assert time.monotonic() - t0 < 15.0
    assert not res["passed"]
    assert any("no vehicle heartbeat" in r for r in res["reasons"])


class _KillMidFlight(rn.Mission):
    name = "kill"

    def __init__(self, proc):
        super().__init__()
        self.proc = proc

    def on_frame(self, t, pos, eul, io):
        if t >= 1.0 and self.proc.proc.poll() is None:
            self.proc.proc.kill()
        return {"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0}


def test_vehicle_lost_mid_flight_ends_with_reason():
    port = rn.free_udp_port()
    conn = rn.Connection(f"udpin://127.0.0.1:{port}")
    proc = rn.VehicleProcess(port).start()
    try:
        conn.wait_vehicle(20.0)
        m = _KillMidFlight(proc)
        t0 = time.monotonic()
        rn.Flight(conn, m, stall_timeout_s=2.0).run(wall_timeout_s=60.0)
        assert time.monotonic() - t0 < 20.0
        assert m.failure and "lost the vehicle" in m.failure
    finally:
        conn.close()
        proc.stop()
        proc.cleanup()


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "heli_sitl.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_cli_list_and_errors(capsys):
    from heli_sitl.cli import main

    assert main(["scenario", "list", "--json"]) == 0
    names = json.loads(capsys.readouterr().out)
    assert set(names) == set(SCENARIOS)
    assert main(["scenario", "no-such"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    port = rn.free_udp_port()
    rc = main(["scenario", "hover", "--connect", f"udpin://127.0.0.1:{port}", "--connect-timeout", "1", "--json"])
    assert rc == 1
    out = json.loads(capsys.readouterr().out)
    assert not out["passed"] and "no vehicle heartbeat" in out["reasons"][0]


def test_cli_runs_a_scenario_and_exits_zero(tmp_path):
    r = _cli("scenario", "failsafe", "--speedup", "max", "--seed", "3", "--input", "manual",
             "--tlog", str(tmp_path / "f.tlog"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("PASS failsafe (seed 3)")
    assert (tmp_path / "f.tlog").stat().st_size > 10000
