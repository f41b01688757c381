"""MAVSDK (the mavsdk 4.x package, a real client) connects to the vehicle and flies it.

mavsdk >= 4 is a ctypes binding of the C++ library (no mavsdk_server, no
``System().connect``); see docs/scenarios.md for the API as verified.
"""

from __future__ import annotations

import asyncio

import pytest

pytestmark = [pytest.mark.network, pytest.mark.mavsdk]

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")


async def _first(gen, timeout):
    return await asyncio.wait_for(gen.__anext__(), timeout)


async def _until(gen, pred, timeout):
    async def run():
        async for item in gen:
            if pred(item):
                return item
    return await asyncio.wait_for(run(), timeout)


def test_mavsdk_connects_reads_telemetry_and_arms(vehicle_process, udp_port):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    port = udp_port()
    vp = vehicle_process("--json", out_port=port)

    async def scenario():
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await m.first_autopilot(timeout_s=20)
            assert system is not None, "MAVSDK saw no autopilot"
            tel = TelemetryAsync(system)
            act = ActionAsync(system)
            eul = await _first(tel.subscribe_attitude_euler(), 10)
            assert abs(eul.roll_deg) < 15 and abs(eul.pitch_deg) < 15
            assert eul.timestamp_us % 20_000 == 0          # ATTITUDE.time_boot_ms on the 20 ms grid
            pv = await _first(tel.subscribe_position_velocity_ned(), 10)
            # z = 0 on the skids (noise 0.013 m)
            assert abs(pv.position.north_m) < 0.2 and abs(pv.position.down_m) < 0.05
            assert await _first(tel.subscribe_armed(), 10) is False
            landed = await _first(tel.subscribe_landed_state(), 10)
            assert landed.name == "ON_GROUND"
            bat = await _first(tel.subscribe_battery(), 10)       # the flight pack, not a flat 0.0 V
            print("MAVSDK battery:", bat)
            assert 10.5 < bat.voltage_v < 11.3 and bat.remaining_percent == pytest.approx(100.0)
            await asyncio.wait_for(act.arm(), 15)
            assert await _until(tel.subscribe_armed(), lambda a: a is True, 10)
        finally:
            m.destroy()

    try:
        asyncio.run(asyncio.wait_for(scenario(), 90))
    finally:
        vp.stop()
    log = vp.log()
    assert "ARMED by 245/190" in log, log
    assert "connected" in log
