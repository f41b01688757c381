"""Regression tests of the QA review of the vehicle layer (tlog guard, argument checks, links, texts)."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightlog.tlog import read_tlog
from heli_sitl.cli import main
from mavlink_bridge.endpoints import EndpointError, Network
from mavlink_bridge.tlog import TlogError, TlogWriter

CSV = "time_s,ch1,ch2,ch3,ch4\n0,1500,1500,1000,1500\n0.1,1500,1500,1000,1500\n"


def _inputs(tmp_path):
    p = tmp_path / "in.csv"
    p.write_text(CSV)
    return p


# --- 1. --tlog must not destroy input files

def test_bridge_tlog_refuses_inputs_csv(tmp_path, capsys):
    inp = _inputs(tmp_path)
    assert main(["simulate", "--inputs", str(inp), "--tlog", str(inp)]) == 2
    err = capsys.readouterr().err
    assert "same file" in err and "internal error" not in err
    assert inp.read_text() == CSV
    # also through another spelling of the path
    assert main(["simulate", "--inputs", str(inp), "--tlog", str(tmp_path / "." / "in.csv")]) == 2
    assert inp.read_text() == CSV


def test_bridge_tlog_refuses_params_file(tmp_path, capsys):
    from sitl.params import load_params

    victim = tmp_path / "victim.toml"
    load_params().to_toml(victim)
    before = victim.read_bytes()
    assert main(["simulate", "--inputs", str(_inputs(tmp_path)), "--params", str(victim),
                 "--tlog", str(victim)]) == 2
    assert "same file" in capsys.readouterr().err
    assert victim.read_bytes() == before
    # the run path (the Vehicle opens the tlog) refuses too, before opening any socket
    assert main(["run", "--params", str(victim), "--tlog", str(victim), "--tcp", "none",
                 "--out", "udp:127.0.0.1:9", "--duration", "0.1", "--quiet"]) == 2
    assert "same file" in capsys.readouterr().err
    assert victim.read_bytes() == before


def test_bridge_tlog_refuses_existing_non_tlog_allows_rerun(tmp_path, capsys):
    victim = tmp_path / "victim.csv"
    victim.write_text("a,b\n1,2\n")
    assert main(["run", "--tlog", str(victim), "--tcp", "none", "--out", "udp:127.0.0.1:9",
                 "--duration", "0.1", "--quiet"]) == 2
    assert "not a tlog" in capsys.readouterr().err
    assert victim.read_text() == "a,b\n1,2\n"
    with pytest.raises(TlogError):
        TlogWriter(victim)
    # an existing tlog (or an empty file) may be overwritten: rerunning a scenario
    out = tmp_path / "out.tlog"
    assert main(["simulate", "--inputs", str(_inputs(tmp_path)), "--tlog", str(out)]) == 0
    assert main(["simulate", "--inputs", str(_inputs(tmp_path)), "--tlog", str(out)]) == 0
    assert "ATTITUDE" in read_tlog(out)
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    TlogWriter(empty).close()


# --- 2. clear exit-2 messages instead of internal errors

@pytest.mark.parametrize("argv, word", [
    (["run", "--duration", "nan"], "--duration"),
    (["run", "--duration", "-1"], "--duration"),
    (["run", "--duration", "1e12"], "24 h"),
    (["run", "--speedup", "-1"], "--speedup"),
    (["run", "--out", "udp:127.0.0.1:0", "--duration", "0.1"], "port 0"),
    (["run", "--out", "udp:no.such.host.invalid:14550", "--duration", "0.1"], "cannot be resolved"),
])
def test_bridge_run_argument_errors(argv, word, capsys):
    assert main(argv + ["--tcp", "none"]) == 2
    captured = capsys.readouterr()
    assert word in captured.err and "internal error" not in captured.err
    assert "speedup -1" not in captured.err            # nothing logged before the check


@pytest.mark.parametrize("cmd", ["run", "simulate"])
def test_bridge_negative_seed_is_argument_error(cmd, tmp_path, capsys):
    argv = [cmd, "--seed", "-1"]
    if cmd == "simulate":
        argv += ["--inputs", str(_inputs(tmp_path)), "--tlog", str(tmp_path / "x.tlog")]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "non-negative integer" in capsys.readouterr().err


def test_bridge_simulate_binary_inputs_and_huge_duration(tmp_path, capsys):
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"time_s,ch1\n0,\xff\xfe\x00\x81\n")
    assert main(["simulate", "--inputs", str(binary), "--tlog", str(tmp_path / "x.tlog")]) == 2
    err = capsys.readouterr().err
    assert "not a text CSV" in err and "internal error" not in err
    t0 = time.monotonic()
    assert main(["simulate", "--inputs", str(_inputs(tmp_path)), "--tlog", str(tmp_path / "y.tlog"),
                 "--duration", "1e12"]) == 2
    assert "24 h" in capsys.readouterr().err
    assert time.monotonic() - t0 < 30


# --- 4. an --out destination writing to a --listen port is one link

@pytest.mark.network
def test_bridge_out_peer_on_listen_port_is_one_link():
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    net = Network(1, 1, [peer.getsockname()], [("127.0.0.1", 0)], None)
    try:
        out_link = net.links[0]
        listen_addr = net.listen_socks[0].getsockname()
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        peer.sendto(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav), listen_addr)
        items = []
        deadline = time.monotonic() + 10.0     # the event, bounded by a wall time a busy machine cannot reach
        while not items and time.monotonic() < deadline:
            items = net.poll(0.05)
        assert items and items[0][0] is out_link
        assert net.links == [out_link]
    finally:
        net.close()
        peer.close()


def test_bridge_unresolvable_out_is_endpoint_error():
    with pytest.raises(EndpointError, match="cannot be resolved"):
        Network(1, 1, [("no.such.host.invalid", 14550)], [], None)


# --- 5. a rejected float32 value reads as %.6g

def test_bridge_rejected_param_text_has_no_float32_noise():
    from mavlink_bridge.vehicle import Vehicle

    v = Vehicle()
    try:
        reason = v.params.set("IXX", float(np.float32(-0.137)))
    finally:
        v.close()
    assert reason is not None and "-0.137 " in reason and "99999" not in reason
