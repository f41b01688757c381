"""MAVProxy (from PyPI, a real ground station, run headless) connects, loads the
parameters, arms, sends ``rc`` overrides that move the helicopter, and its tlog reads back."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from flightlog.tlog import read_tlog

pytestmark = [pytest.mark.network, pytest.mark.mavproxy]


def _mavproxy_cmd():
    # run MAVProxy from the interpreter under test (a `mavproxy.py` on PATH may be a
    # shell shim of another environment)
    pytest.importorskip("MAVProxy")
    return [sys.executable, "-m", "MAVProxy.mavproxy"]


def test_mavproxy_params_rc_and_tlog(tmp_path, vehicle_process, udp_port):
    from mavlink_bridge.params import VEHICLE_PARAMS
    from sitl.params import load_params

    n_params = len(load_params().mavlink_names()) + len(VEHICLE_PARAMS)
    port = udp_port()
    vtlog = tmp_path / "vehicle.tlog"
    mtlog = tmp_path / "mavproxy.tlog"
    vp = vehicle_process("--stand", "roll", "--tlog", str(vtlog), out_port=port)
    mp = subprocess.Popen(_mavproxy_cmd() + [f"--master=udpin:127.0.0.1:{port}", f"--logfile={mtlog}",
                                             f"--state-basedir={tmp_path}", "--nowait"],
                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          cwd=tmp_path)
    out = bytearray()
    try:
        import os
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(mp.stdout, selectors.EVENT_READ)
        seen = 0

        def read_until(pattern: str, timeout: float) -> bool:
            """Read MAVProxy's output (raw, it prints prompts without newlines) until ``pattern``."""
            nonlocal seen
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                if pattern.encode() in out[seen:]:
                    seen = out.index(pattern.encode(), seen) + len(pattern)
                    return True
                if not sel.select(0.2):
                    continue
                chunk = os.read(mp.stdout.fileno(), 65536)
                if not chunk:
                    return False
                out.extend(chunk)
            return False

        assert read_until(f"Received {n_params} parameters", 40), out.decode(errors="replace")

        def cmd(text):
            mp.stdin.write(text.encode() + b"\n")
            mp.stdin.flush()

        cmd("param show IXX")
        assert read_until("IXX", 10), out.decode(errors="replace")
        cmd("arm throttle")
        assert read_until("ARMED", 10), out.decode(errors="replace")
        cmd("rc 3 1400")
        cmd("rc 1 1700")
        read_until("never printed", 3.0)
        cmd("rc 1 1500")
        read_until("never printed", 0.5)
        cmd("exit")
        mp.stdin.close()
        mp.wait(20)
    finally:
        if mp.poll() is None:
            mp.kill()
            mp.wait(5)
        vp.stop()
    assert b"fence breach" not in out
    vlog = read_tlog(vtlog)
    ovr = vlog["RC_CHANNELS_OVERRIDE"]
    assert set(ovr["_srcSystem"].tolist()) == {255}
    assert 1700 in ovr["chan1_raw"].tolist()
    rc = vlog["RC_CHANNELS"]
    assert 1700 in rc["chan1_raw"].tolist() and 1400 in rc["chan3_raw"].tolist()
    # the helicopter moved: it rolled right on the stand while ch1 was at 1700
    roll = np.degrees(vlog["SIM_STATE"]["roll"])
    assert roll[0] == 0.0 and roll.max() > 10.0
    # MAVProxy asked for the parameters over FTP first, was refused, and fell back
    assert "FILE_TRANSFER_PROTOCOL" in vlog and "PARAM_REQUEST_LIST" in vlog
    # MAVProxy's own tlog reads back with our messages in it
    mlog = read_tlog(mtlog)
    att = mlog["ATTITUDE"]
    assert len(att["roll"]) > 100 and set(att["_srcSystem"].tolist()) == {1}
    assert len(set(mlog["PARAM_VALUE"]["param_id"].tolist())) == n_params
