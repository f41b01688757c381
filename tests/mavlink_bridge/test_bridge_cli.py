"""``heli-sitl simulate`` / ``run`` through the console-script dispatcher."""

from __future__ import annotations

import json

from flightlog.tlog import read_tlog
from heli_sitl.cli import main


def test_simulate_command_writes_tlog(tmp_path, capsys):
    inputs = tmp_path / "in.csv"
    inputs.write_text("time_s,ch1,ch2,ch3,ch4\n0,1500,1500,1000,1500\n1,1500,1500,1400,1500\n")
    out = tmp_path / "out.tlog"
    rc = main(["simulate", "--inputs", str(inputs), "--tlog", str(out), "--seed", "2", "--json",
               "--rate", "ATTITUDE=100", "--stand", "heave"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["sim_time_s"] == 1.02
    log = read_tlog(out)
    assert len(log["ATTITUDE"]["roll"]) == 103               # 100 Hz for 1.02 s


def test_user_errors_are_one_line(tmp_path, capsys):
    rc = main(["simulate", "--inputs", str(tmp_path / "missing.csv"), "--tlog", str(tmp_path / "x.tlog")])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot read inputs" in err and "Traceback" not in err
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,ch1\n0,1500\n")
    assert main(["simulate", "--inputs", str(bad), "--tlog", str(tmp_path / "x.tlog"), "--rate", "NOPE=3"]) == 2
    assert "NOPE" in capsys.readouterr().err
    assert main(["run", "--out", "udp:localhost", "--duration", "0.1"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err
    assert main(["run", "--speedup", "0", "--tcp", "none", "--duration", "0.1"]) == 2
    assert "speedup" in capsys.readouterr().err
