"""Parameters through the real MAVSDK (mavsdk 4.x): a rejected set is a rejection, not a timeout.

MAVSDK's parameter client (cpp/src/mavsdk/core/mavlink_parameter_client.cpp) retransmits a
PARAM_SET answered by a PARAM_VALUE with another value and ends in TIMEOUT; a PARAM_ERROR for
the request ends it at once with the error's result. The vehicle sends PARAM_ERROR first. Over
the extended protocol a PARAM_EXT_ACK ends it (FAILED as FAILED, VALUE_UNSUPPORTED as UNKNOWN).
"""

from __future__ import annotations

import asyncio
import math

import pytest

pytestmark = [pytest.mark.network, pytest.mark.mavsdk]

pytest.importorskip("mavsdk.asyncio")


def test_mavsdk_sees_a_rejected_param_set_as_its_reason(vehicle_process, udp_port):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.param import ParamAsync, ParamError, ParamResult, ProtocolVersion

    port = udp_port()
    vp = vehicle_process(out_port=port)
    got = {}

    async def outcome(coro):
        try:
            return ("ok", await asyncio.wait_for(coro, 30))
        except ParamError as exc:
            return ("error", exc.result)

    async def scenario():
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await m.first_autopilot(timeout_s=20)
            assert system is not None
            param = ParamAsync(system)
            ixx = await asyncio.wait_for(param.get_param_float("IXX"), 30)
            got["negative inertia"] = await outcome(param.set_param_float("IXX", -0.5))
            got["out of range"] = await outcome(param.set_param_float("FS_COLLECTIVE", 1.5))
            got["read only"] = await outcome(param.set_param_float("SIM_DT_AVG", 0.001))
            got["unknown set"] = await outcome(param.set_param_float("NO_SUCH_PARAM", 1.0))
            got["unknown get"] = await outcome(param.get_param_float("NO_SUCH_PARAM"))
            got["ixx after"] = await outcome(param.get_param_float("IXX"))
            got["accepted"] = await outcome(param.set_param_float("FS_COLLECTIVE", 0.25))
            got["fs after"] = await outcome(param.get_param_float("FS_COLLECTIVE"))
            # the extended protocol (PARAM_EXT_*): select_component reports UNKNOWN whatever it does
            # (MAVSDK's ParamImpl::select_component returns Param::Result::Unknown), but it switches
            got["select ext"] = await outcome(param.select_component(1, ProtocolVersion.EXT))
            got["ext negative inertia"] = await outcome(param.set_param_float("IXX", -0.5))
            got["ext unknown set"] = await outcome(param.set_param_float("NO_SUCH_PARAM", 1.0))
            got["ext accepted"] = await outcome(param.set_param_float("FS_COLLECTIVE", 0.5))
            got["ext fs after"] = await outcome(param.get_param_float("FS_COLLECTIVE"))
            got["ext ixx after"] = await outcome(param.get_param_float("IXX"))
            return ixx
        finally:
            m.destroy()

    try:
        ixx = asyncio.run(asyncio.wait_for(scenario(), 120))
    finally:
        vp.stop()
    assert got["negative inertia"] == ("error", ParamResult.VALUE_OUT_OF_RANGE), got
    assert got["out of range"] == ("error", ParamResult.VALUE_OUT_OF_RANGE), got
    assert got["read only"] == ("error", ParamResult.READ_ONLY), got
    assert got["unknown set"] == ("error", ParamResult.DOES_NOT_EXIST), got
    assert got["unknown get"] == ("error", ParamResult.DOES_NOT_EXIST), got
    # the refusals changed nothing; an accepted set is read back
    assert got["ixx after"] == ("ok", ixx) and ixx > 0, got
    assert got["accepted"][0] == "ok" and math.isclose(got["fs after"][1], 0.25, rel_tol=1e-6), got
    # extended: PARAM_EXT_ACK VALUE_UNSUPPORTED, which MAVSDK 4.1 reports as UNKNOWN (ParamImpl::
    # result_from_mavlink_parameter_client_result has no result for it yet), FAILED as FAILED
    assert got["ext negative inertia"][0] == "error" and got["ext negative inertia"][1] not in (
        ParamResult.TIMEOUT, ParamResult.SUCCESS), got
    assert got["ext unknown set"] == ("error", ParamResult.FAILED), got
    assert got["ext accepted"][0] == "ok" and got["ext fs after"] == ("ok", 0.5), got
    assert got["ext ixx after"] == ("ok", ixx), got
    log = vp.log()
    assert "PARAM_SET IXX=-0.5" in log and "rejected" in log and "Traceback" not in log, log
