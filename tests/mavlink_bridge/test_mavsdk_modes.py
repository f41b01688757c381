"""The usual MAVSDK test pattern against the vehicle (the real mavsdk 4.x package): arm, take off to
2 m, hold, fly an offboard 2 m square, land and disarm; the flight mode MAVSDK shows is the one
CURRENT_MODE names."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest

from mavlink_bridge import modes as md

pytestmark = [pytest.mark.network, pytest.mark.mavsdk]

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")

#: MAVSDK's FlightMode names for our modes (PX4 custom-mode decoding).
MAVSDK_NAME = {"HOLD": "HOLD", "GUIDED": "OFFBOARD", "TAKEOFF": "TAKEOFF", "LAND": "LAND", "MANUAL": "MANUAL"}


def test_mavsdk_takeoff_hold_offboard_square_land(vehicle_process, udp_port):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from pymavlink.dialects.v20 import common as M
    from pymavlink.dialects.v20 import development as D

    from tests.mavlink_bridge.conftest import Client

    port, watch_port = udp_port(), udp_port()
    watch = Client(watch_port)
    M.mavlink_map[436] = D.MAVLink_current_mode_message
    vp = vehicle_process("--speedup", "3", "--out", f"udp:127.0.0.1:{watch_port}", out_port=port)
    report = {}

    def current_mode_name(timeout=5.0):
        watch.drain()                       # the latest CURRENT_MODE, not one queued earlier
        m = watch.wait("CURRENT_MODE", timeout)
        return None if m is None else md.BY_CUSTOM[m.custom_mode].name

    async def scenario():
        trackers = []
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await m.first_autopilot(timeout_s=20)
            assert system is not None
            tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
            pos = tel.subscribe_position_velocity_ned()
            modes = tel.subscribe_flight_mode()

            last = {}

            async def track(gen, key, get):   # subscriptions queue everything: keep the newest
                async for item in gen:
                    last[key] = get(item)

            trackers = [asyncio.ensure_future(track(pos, "pos", lambda i: i.position)),
                        asyncio.ensure_future(track(modes, "mode", lambda i: i.name))]

            async def ned():
                for _ in range(100):
                    if "pos" in last:
                        break
                    await asyncio.sleep(0.05)
                p = last["pos"]
                return np.array([p.north_m, p.east_m, p.down_m])

            async def until_mode(name, timeout):
                end = time.monotonic() + timeout
                while time.monotonic() < end:
                    if last.get("mode") == name:
                        return name
                    await asyncio.sleep(0.05)
                raise AssertionError(f"MAVSDK never showed {name} (last {last.get('mode')})")

            ground = await ned()
            await asyncio.wait_for(act.arm(), 15)
            await asyncio.wait_for(act.set_takeoff_altitude(2.0), 15)
            await asyncio.wait_for(act.takeoff(), 15)
            assert await until_mode("HOLD", 40) == "HOLD"
            assert current_mode_name() == "HOLD"
            errs = []
            for _ in range(10):       # 5 s of vehicle time at 3x, sampled
                await asyncio.sleep(0.5 / 3)
                errs.append(abs((ground[2] - (await ned())[2]) - 2.0))
            report["hold_height_err_m"] = max(errs)
            assert max(errs) < 0.3, errs

            here = await ned()
            await off.set_position_ned(PositionNedYaw(float(here[0]), float(here[1]), float(here[2]), 0.0))
            await asyncio.wait_for(off.start(), 15)
            assert await until_mode("OFFBOARD", 10) == "OFFBOARD"
            assert current_mode_name() == "GUIDED"
            z = float(ground[2] - 2.0)
            corner_errs = []
            for n, e in ((2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)):
                goal = np.array([ground[0] + n, ground[1] + e, z])
                await off.set_position_ned(PositionNedYaw(float(goal[0]), float(goal[1]), z, 0.0))
                end = time.monotonic() + 20
                err = math.inf
                while time.monotonic() < end:
                    await asyncio.sleep(0.05)       # lets the telemetry task run
                    err = float(np.linalg.norm(await ned() - goal))
                    if err < 0.15:
                        break
                await asyncio.sleep(3.0 / 3)        # 3 s of vehicle time to settle at the corner
                corner_errs.append(float(np.linalg.norm(await ned() - goal)))
            report["square_corner_err_m"] = max(corner_errs)
            assert max(corner_errs) < 0.3, corner_errs

            await asyncio.wait_for(act.land(), 15)
            assert await until_mode("LAND", 10) == "LAND"

            async def disarmed():
                async for a in tel.subscribe_armed():
                    if a is False:
                        return True
            assert await asyncio.wait_for(disarmed(), 40)
            landed = await asyncio.wait_for(tel.subscribe_landed_state().__anext__(), 10)
            assert landed.name == "ON_GROUND"
        finally:
            for t in trackers:
                t.cancel()
            m.destroy()

    try:
        asyncio.run(asyncio.wait_for(scenario(), 150))
    finally:
        vp.stop()
        watch.close()
        M.mavlink_map.pop(436, None)
    print(report)
    log = vp.log()
    assert "DISARMED landed" in log, log
