"""``heli-sitl log info|convert`` through the console script: what a log holds, the canonical forms, and
one-line errors for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

import flightlog
from heli_sitl.cli import main


@pytest.fixture(scope="module")
def tlog(tmp_path_factory):
    from mavlink_bridge.headless import simulate

    path = tmp_path_factory.mktemp("logcli") / "flight.tlog"
    simulate(None, None, tlog=str(path), stand="roll", duration_s=3.0)
    return path


def test_info_names_streams_signals_and_what_the_analyses_take(tlog, capsys):
    assert main(["log", "info", str(tlog), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["format"] == "tlog" and d["vehicle_sysid"] == 1
    assert d["messages"]["ATTITUDE"]["rate_hz"] == pytest.approx(50.0, rel=1e-6)
    assert d["signals"]["roll_rad"]["source"] == "ATTITUDE.roll" and d["signals"]["roll_rad"]["gaps"] == 0
    assert d["analyses"]["identify roll"]["uses"]["roll_rad"] == "ATTITUDE.roll"
    assert d["duration_s"] == pytest.approx(3.0, abs=0.03)
    assert main(["log", "info", str(tlog)]) == 0
    text = capsys.readouterr().out
    assert "ATTITUDE" in text and "identify roll" in text


def test_convert_round_trips_through_csv_and_tlog(tlog, tmp_path, capsys):
    ref = flightlog.read_log(tlog)
    csv, back = tmp_path / "f.csv", tmp_path / "f.tlog"
    assert main(["log", "convert", str(tlog), "--to", "csv", str(csv)]) == 0
    assert main(["log", "convert", str(csv), "--to", "tlog", str(back)]) == 0
    capsys.readouterr()
    for path in (csv, back):
        rec = flightlog.read_log(path)
        for name in ("roll_rad", "x_I_m", "stick_roll", "accel_z_B_m_s2"):
            s, r = rec[name], ref[name]
            np.testing.assert_allclose(s.t_s, r.t_s, atol=1e-3)                 # tlog: ms stamps
            np.testing.assert_allclose(s.values, r.values, rtol=1e-6, atol=2e-3)  # float32 fields, PWM in us


@pytest.mark.parametrize("args,words", [
    (["log", "info", "/nonexistent/x.tlog"], "no such file"),
    (["log", "convert", "IN", "--to", "csv", "IN"], "is the input log"),
])
def test_bad_input_is_one_line_exit_2(tlog, capsys, args, words):
    args = [str(tlog) if a == "IN" else a for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and err.count("\n") == 1
