"""MAVProxy (real, headless) lists this vehicle's modes, switches to them by name, and takes off."""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import sys
import time

import pytest

from mavlink_bridge import modes as md

pytestmark = [pytest.mark.network, pytest.mark.mavproxy]


def test_mavproxy_mode_list_mode_switch_and_takeoff(tmp_path, vehicle_process, udp_port):
    pytest.importorskip("MAVProxy")
    from tests.mavlink_bridge.conftest import Client

    # the documented pymavlink mode map (docs/vehicle.md): MAVProxy then lists exactly our modes
    home = tmp_path / "home"
    (home / ".pymavlink").mkdir(parents=True)
    (home / ".pymavlink" / "custom_mode_map.json").write_text(json.dumps(md.PYMAVLINK_MODE_MAP))
    port, watch_port = udp_port(), udp_port()
    watch = Client(watch_port)
    vp = vehicle_process("--speedup", "2", "--out", f"udp:127.0.0.1:{watch_port}", out_port=port)
    mp = subprocess.Popen([sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
                           f"--state-basedir={tmp_path}", "--nowait", "--logfile", str(tmp_path / "mp.tlog")],
                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=tmp_path,
                          env={**os.environ, "HOME": str(home)})
    out = bytearray()
    sel = selectors.DefaultSelector()
    sel.register(mp.stdout, selectors.EVENT_READ)
    seen = 0

    def read_until(pattern: str, timeout: float) -> bool:
        nonlocal seen
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pattern.encode() in out[seen:]:
                seen = out.index(pattern.encode(), seen) + len(pattern)
                return True
            if sel.select(0.2):
                chunk = os.read(mp.stdout.fileno(), 65536)
                if not chunk:
                    return False
                out.extend(chunk)
        return False

    def cmd(text):
        mp.stdin.write(text.encode() + b"\n")
        mp.stdin.flush()

    try:
        assert read_until("Received", 40), out.decode(errors="replace")
        cmd("mode")
        assert read_until("Available modes:", 10), out.decode(errors="replace")
        assert read_until("\n", 5)
        line = out[out.rindex(b"Available modes:"):].split(b"\n")[0].decode()
        listed = {m.strip() for m in line.split(":", 1)[1].split(",")}
        assert listed == {m.name for m in md.MODES}, line
        cmd("mode STABILIZE")
        assert read_until("mode STABILIZE", 10), out.decode(errors="replace")
        assert watch.wait("HEARTBEAT", 5, cond=lambda m: m.custom_mode == md.BY_NAME["STABILIZE"].custom_mode)
        cmd("mode GUIDED")
        assert read_until("Mode GUIDED", 10), out.decode(errors="replace")
        cmd("arm throttle")
        assert read_until("ARMED", 10), out.decode(errors="replace")
        cmd("takeoff 2")
        assert read_until("Mode TAKEOFF", 10), out.decode(errors="replace")
        # takeoff from GUIDED ends in GUIDED, holding 2 m
        assert watch.wait("HEARTBEAT", 10, cond=lambda m: m.custom_mode == md.BY_NAME["TAKEOFF"].custom_mode)
        hb = watch.wait("HEARTBEAT", 30, cond=lambda m: m.custom_mode == md.BY_NAME["GUIDED"].custom_mode)
        assert hb is not None
        watch.drain()
        lp = watch.wait("LOCAL_POSITION_NED", 5)
        assert abs(-lp.z - 0.11 - 2.0) < 0.3, lp
        cmd("exit")
        mp.stdin.close()
        mp.wait(20)
    finally:
        if mp.poll() is None:
            mp.kill()
            mp.wait(5)
        vp.stop()
        watch.close()
