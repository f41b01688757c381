"""MAVProxy (real, headless) lists this vehicle's modes, switches to them by name, and takes off."""

from __future__ import annotations

import json

import pytest

from mavlink_bridge import modes as md

pytestmark = [pytest.mark.network, pytest.mark.mavproxy]


def test_mavproxy_mode_list_mode_switch_and_takeoff(tmp_path, vehicle_process, udp_port, mavproxy):
    from tests.mavlink_bridge.conftest import Client

    # the documented pymavlink mode map (docs/vehicle.md): MAVProxy then lists exactly our modes
    home = tmp_path / "home"
    (home / ".pymavlink").mkdir(parents=True)
    (home / ".pymavlink" / "custom_mode_map.json").write_text(json.dumps(md.PYMAVLINK_MODE_MAP))
    port, watch_port = udp_port(), udp_port()
    watch = Client(watch_port)
    vp = vehicle_process("--speedup", "2", "--out", f"udp:127.0.0.1:{watch_port}", out_port=port)
    mp = mavproxy(port, logfile=tmp_path / "mp.tlog", env={"HOME": str(home)})
    try:
        assert mp.read_until("Received", 40), mp.text()
        mp.cmd("mode")
        assert mp.read_until("Available modes:", 10), mp.text()
        assert mp.read_until("\n", 5)
        line = mp.out[mp.out.rindex(b"Available modes:"):].split(b"\n")[0].decode()
        listed = {m.strip() for m in line.split(":", 1)[1].split(",")}
        assert listed == {m.name for m in md.MODES}, line
        mp.cmd("mode STABILIZE")
        # MAVProxy's "Mode X" follows the heartbeat (sent every second); the vehicle's one STATUSTEXT "mode X"
        # is a single datagram that a starved MAVProxy loses on a busy machine (seen at load 9: no STATUSTEXT
        # in its tlog, 906 of 1,650 frames missing)
        assert mp.read_until("Mode STABILIZE", 10), mp.text()
        assert watch.wait("HEARTBEAT", 5, cond=lambda m: m.custom_mode == md.BY_NAME["STABILIZE"].custom_mode)
        mp.cmd("mode GUIDED")
        assert mp.read_until("Mode GUIDED", 10), mp.text()
        mp.cmd("arm throttle")
        assert mp.read_until("ARMED", 10), mp.text()
        mp.cmd("takeoff 2")
        assert mp.read_until("Mode TAKEOFF", 10), mp.text()
        # takeoff from GUIDED ends in GUIDED, holding 2 m
        assert watch.wait("HEARTBEAT", 10, cond=lambda m: m.custom_mode == md.BY_NAME["TAKEOFF"].custom_mode)
        hb = watch.wait("HEARTBEAT", 30, cond=lambda m: m.custom_mode == md.BY_NAME["GUIDED"].custom_mode)
        assert hb is not None
        watch.drain()
        lp = watch.wait("LOCAL_POSITION_NED", 5)
        assert abs(-lp.z - 2.0) < 0.3, lp     # z = 0 on the ground
        mp.exit()
    finally:
        mp.close()
        vp.stop()
        watch.close()
