"""Headless ``simulate``: the same vehicle from a CSV, deterministic, with an input hook."""

from __future__ import annotations

import io

import numpy as np
import pytest

from flightlog.tlog import read_tlog
from mavlink_bridge.headless import FRAME_US, InputFileError, load_inputs, simulate

CSV = "time_s,ch1,ch2,ch3,ch4\n0,1500,1500,1000,1500\n0.5,1500,1500,1420,1500\n1.5,1650,1500,1420,1500\n"


def test_same_seed_same_bytes_and_other_seed_differs(tmp_path):
    paths = [tmp_path / f"{k}.tlog" for k in range(3)]
    for p, seed in zip(paths, (5, 5, 6), strict=True):
        simulate(None, io.StringIO(CSV), tlog=p, seed=seed, duration_s=2.0)
    a, b, c = (p.read_bytes() for p in paths)
    assert a == b and a != c


def test_tlog_has_the_live_stream_and_the_inputs(tmp_path):
    path = tmp_path / "s.tlog"
    summary = simulate(None, io.StringIO(CSV), tlog=path, duration_s=2.0)
    assert summary["frames"] == 100 and summary["sim_time_s"] == pytest.approx(2.0)
    log = read_tlog(path)
    att = log["ATTITUDE"]
    np.testing.assert_array_equal(att["time_boot_ms"], np.arange(0, 2001, 20))
    np.testing.assert_allclose(att["_time_s"], att["time_boot_ms"] / 1000.0)
    assert len(log["LOCAL_POSITION_NED"]["x"]) == 101 and len(log["SIM_STATE"]["roll"]) == 101
    ovr = log["RC_CHANNELS_OVERRIDE"]
    assert len(ovr["chan1_raw"]) == 100 and set(ovr["_srcSystem"]) == {255}
    rc = log["RC_CHANNELS"]
    t = rc["time_boot_ms"]
    # zero-order hold of the file, applied from the frame at each row's time; RC_CHANNELS stamped T
    # reports the PWM flown over [T - 20 ms, T), as in a live run (it is sent before input at T arrives)
    assert rc["chan3_raw"][t == 500][0] == 1000 and rc["chan3_raw"][t == 520][0] == 1420
    assert rc["chan1_raw"][t == 1500][0] == 1500 and rc["chan1_raw"][t == 1520][0] == 1650
    assert ovr["chan3_raw"][ovr["_time_s"] == 0.5][0] == 1420     # the override is stamped when applied
    assert log["COMMAND_ACK"]["result"].tolist() == [0]     # armed at t = 0
    assert log["HEARTBEAT"]["base_mode"][-1] & 128
    rotor = log["DEBUG_FLOAT_ARRAY"]
    assert rotor["data"].shape == (101, 58) and set(rotor["name"]) == {"ROTOR"}
    assert rotor["data"][-1, 5] > 0          # thrust, armed with collective up


def test_input_provider_called_every_frame_and_overrides_the_file(tmp_path):
    seen = []

    def provider(tel):
        seen.append(tel.time_s)
        assert tel.measurement is not None and tel.truth is not None
        return {1: 1300} if tel.time_s >= 1.0 else None

    path = tmp_path / "p.tlog"
    simulate(None, io.StringIO(CSV), tlog=path, duration_s=2.0, input_provider=provider)
    np.testing.assert_allclose(seen, np.arange(100) * FRAME_US * 1e-6, atol=1e-9)
    rc = read_tlog(path)["RC_CHANNELS"]
    t = rc["time_boot_ms"]
    assert rc["chan1_raw"][t == 1000][0] == 1500 and rc["chan1_raw"][t == 1020][0] == 1300


def test_without_inputs_failsafe_sticks_and_armed_column(tmp_path):
    s = simulate(None, None, tlog=None, duration_s=0.5)
    assert s["frames"] == 25
    inp = load_inputs(io.StringIO("time_s,ch3,armed\n0,1500,0\n1,1500,1\n# comment\n1.5,,\n"))
    assert inp.at(0.5) == ({3: 1500.0}, False) and inp.at(1.2) == ({3: 1500.0}, True)
    assert inp.at(1.6) == ({3: None}, None)
    path = tmp_path / "a.tlog"
    simulate(None, inp, tlog=path, duration_s=2.0, arm=False)
    log = read_tlog(path)
    assert log["COMMAND_LONG"]["_time_s"].tolist() == [1.0]          # the arm row, applied at t = 1 s
    # heartbeats at 0, 1, 2 s: the one at 1 s went out before the arm command of that frame
    assert [bool(b & 128) for b in log["HEARTBEAT"]["base_mode"]] == [False, False, True]


@pytest.mark.parametrize("text, where", [
    ("", "empty"),
    ("t_s,ch1\n0,1500\n", "first column"),
    ("time_s,ch19\n0,1500\n", "ch19"),
    ("time_s,ch1\n1,1500\n0,1500\n", "line 3"),
    ("time_s,ch1\n0,abc\n", "line 2"),
    ("time_s,ch1\n0,nan\n", "line 2"),
    ("time_s,ch1\n0,1500,7\n", "cells"),
    ("time_s,armed\n0,2\n", "armed"),
])
def test_bad_input_files_name_the_problem(text, where):
    with pytest.raises(InputFileError, match=where):
        load_inputs(io.StringIO(text))


def test_mavlogdump_reads_the_log(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "d.tlog"
    simulate(None, io.StringIO(CSV), tlog=path, duration_s=1.0)
    # pymavlink's own mavlogdump.py, from the interpreter under test
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "ATTITUDE,SIM_STATE",
                          str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert sum("ATTITUDE {" in ln for ln in lines) == 51 and sum("SIM_STATE {" in ln for ln in lines) == 51
    # stamps are simulation time from epoch 0 (mavlogdump prints them in local time, so compare the seconds)
    assert [ln.split(": ATTITUDE")[0][-5:] for ln in lines if ": ATTITUDE {" in ln][:2] == ["00.00", "00.02"]
