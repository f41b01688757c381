"""What a new user stumbles on (issue 27), in-process: a real Vehicle and real Links on a Python list."""

from __future__ import annotations

import logging

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.vehicle import Vehicle
from tests.mavlink_bridge.test_vehicle import Wire

M = mavlink2


def test_parameter_list_flood_is_logged_once_a_second(caplog):
    v = Vehicle()
    w = Wire(v)
    caplog.set_level(logging.INFO, logger="heli_sitl")
    # 500 requests a second for 3 s of simulation time (1500 in all)
    for k in range(150):
        for _ in range(10):
            w.send(M.MAVLink_param_request_list_message(1, 1))
        v.advance_to((k + 1) * 20_000)
    requested = [r for r in caplog.records if "parameter list requested" in r.getMessage()]
    # once in each second of simulation time (0-1, 1-2, 2-3 s), the repeats counted in the summary
    assert len(requested) == 3, [r.getMessage() for r in requested]
    summaries = [r.getMessage() for r in caplog.records if "suppressed" in r.getMessage()]
    assert summaries, "the repeats are not counted"
    n_suppressed = sum(int(s.split(" s ")[1].split()[0]) for s in summaries)
    assert n_suppressed + len(requested) == 1500
    # a different request (another source) in the same second is still logged
    caplog.clear()
    w2 = Wire(v, sysid=245, compid=190)
    w2.send(M.MAVLink_param_request_list_message(1, 1))
    assert any("requested by 245/190" in r.getMessage() for r in caplog.records)
