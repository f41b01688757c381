"""Plain MAVProxy with the package's module names this vehicle's modes (issue 27), no custom mode file."""

from __future__ import annotations

import pytest
from pymavlink import mavutil

from mavlink_bridge import mavproxy_modes as mm
from mavlink_bridge import modes as md


def test_the_lookups_name_our_modes_and_leave_other_vehicles_alone():
    ml = mavutil.mavlink
    ours = ml.MAVLink_heartbeat_message(ml.MAV_TYPE_HELICOPTER, ml.MAV_AUTOPILOT_GENERIC,
                                        ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, md.BY_NAME["HOLD"].custom_mode, 3, 3)
    tradheli = ml.MAVLink_heartbeat_message(ml.MAV_TYPE_HELICOPTER, ml.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                            ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5, 3, 3)
    assert mm.mode_string(ours, mavutil.mode_string_v10) == "HOLD"
    assert mavutil.mode_string_v10(ours) == "Mode(50593792)"             # what plain pymavlink says
    assert mm.mode_string(tradheli, mavutil.mode_string_v10) == "LOITER"  # ArduCopter's, unchanged
    assert set(mm.MODE_OF_NAME) == {m.name for m in md.MODES}
    assert mm.MODE_OF_NAME["HOLD"] == md.BY_NAME["HOLD"].custom_mode


@pytest.mark.network
@pytest.mark.mavproxy
def test_mavproxy_with_the_module_lists_and_sets_our_modes(tmp_path, vehicle_process, udp_port, mavproxy):
    from tests.mavlink_bridge.conftest import Client

    home = tmp_path / "home"          # no ~/.pymavlink/custom_mode_map.json
    home.mkdir()
    port, watch_port = udp_port(), udp_port()
    watch = Client(watch_port)
    vp = vehicle_process("--speedup", "2", "--out", f"udp:127.0.0.1:{watch_port}", out_port=port)
    mp = mavproxy(port, env={"HOME": str(home)}, args=["--load-module=mavlink_bridge.mavproxy_modes"])
    try:
        assert mp.read_until("Received", 40), mp.text()
        mp.cmd("mode")
        assert mp.read_until("Available modes:", 10), mp.text()
        assert mp.read_until("\n", 5)
        line = mp.out[mp.out.rindex(b"Available modes:"):].split(b"\n")[0].decode()
        assert {m.strip() for m in line.split(":", 1)[1].split(",")} == {m.name for m in md.MODES}, line
        mp.cmd("mode HOLD")
        assert watch.wait("HEARTBEAT", 10, cond=lambda m: m.custom_mode == md.BY_NAME["HOLD"].custom_mode)
        assert mp.read_until("HOLD>", 10), mp.text()                    # the prompt names it
        mp.cmd("mode STABILIZE")
        assert watch.wait("HEARTBEAT", 10, cond=lambda m: m.custom_mode == md.BY_NAME["STABILIZE"].custom_mode)
        assert "Mode(" not in mp.text()
        mp.exit()
    finally:
        mp.close()
        vp.stop()
        watch.close()


@pytest.mark.network
@pytest.mark.mavproxy
def test_plain_mavproxy_without_the_module_does_not_know_hold(tmp_path, vehicle_process, udp_port, mavproxy):
    """The oracle for the module: what a user saw before (issue 27)."""
    home = tmp_path / "home"
    home.mkdir()
    port = udp_port()
    vp = vehicle_process("--speedup", "2", out_port=port)
    mp = mavproxy(port, env={"HOME": str(home)})
    try:
        assert mp.read_until("Received", 40), mp.text()
        mp.cmd("mode HOLD")
        assert mp.read_until("Unknown mode", 10), mp.text()
        mp.exit()
    finally:
        mp.close()
        vp.stop()
