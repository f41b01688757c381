"""MAVProxy (from PyPI, a real ground station, run headless) connects, loads the
parameters, arms, sends ``rc`` overrides that move the helicopter, and its tlog reads back."""

from __future__ import annotations

import time

import numpy as np
import pytest

from flightlog.tlog import read_tlog

pytestmark = [pytest.mark.network, pytest.mark.mavproxy]


def test_mavproxy_params_rc_and_tlog(tmp_path, vehicle_process, udp_port, mavproxy):
    from mavlink_bridge.params import VEHICLE_PARAMS
    from sitl.params import load_params

    n_params = len(load_params().mavlink_names()) + len(VEHICLE_PARAMS)
    port = udp_port()
    vtlog = tmp_path / "vehicle.tlog"
    mtlog = tmp_path / "mavproxy.tlog"
    vp = vehicle_process("--stand", "roll", "--tlog", str(vtlog), out_port=port)
    mp = mavproxy(port, logfile=mtlog)
    try:
        assert mp.read_until(f"Received {n_params} parameters", 40), mp.text()
        mp.cmd("param show IXX")
        assert mp.read_until("IXX", 10), mp.text()
        mp.cmd("arm throttle")
        assert mp.read_until("ARMED", 10), mp.text()
        mp.cmd("rc 3 1400")
        mp.cmd("rc 1 1700")
        mp.read_until("never printed", 3.0)
        mp.cmd("rc 1 1500")
        mp.read_until("never printed", 0.5)
        mp.exit()
    finally:
        mp.close()
        vp.stop()
    out = mp.out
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


def test_identify_from_a_tlog_mavproxy_recorded(tmp_path, vehicle_process, udp_port, mavproxy):
    """A ground station's tlog as the user has it: MAVProxy flies roll doublets with `rc 1` against the
    vehicle in real time and records epoch-stamped traffic of two systems (its own overrides and the
    vehicle's telemetry on the vehicle's boot clock). The log layer finds the vehicle among the systems,
    maps the station's clock onto the vehicle's, and identify finds the same roll dynamics as from the
    vehicle's own tlog of the flight, and the truth flown within 3 standard deviations."""
    from sitl.params import load_params
    from sysid.identify import identify_log

    port = udp_port()
    vtlog, mtlog = tmp_path / "vehicle.tlog", tmp_path / "mavproxy.tlog"
    vp = vehicle_process("--stand", "roll", "--tlog", str(vtlog), out_port=port)
    mp = mavproxy(port, logfile=mtlog, capture=False)
    rng = np.random.default_rng(3)
    try:
        time.sleep(4.0)  # MAVProxy connects and starts its parameter download
        mp.cmd("arm throttle")
        mp.cmd("rc 3 1400")
        time.sleep(1.0)
        end = time.monotonic() + 12.0
        level = 1
        while time.monotonic() < end:
            level = -level if rng.random() < 0.7 else level
            mp.cmd(f"rc 1 {1500 + 100 * level}")
            time.sleep(float(rng.uniform(0.15, 0.6)))
        mp.cmd("rc 1 1500")
        time.sleep(0.5)
        mp.exit()
    finally:
        mp.close()
        vp.stop()
    params = load_params()
    mlog = read_tlog(mtlog)
    assert mlog["ATTITUDE"]["_time_s"][0] > 1.5e9  # epoch stamps
    assert {1, 255} <= set(np.unique(np.concatenate([m["_srcSystem"] for m in mlog.values()])).tolist())
    import flightlog

    mrec, vrec = flightlog.read_log(mtlog), flightlog.read_log(vtlog)
    assert mrec.meta["vehicle_sysid"] == 1 and mrec.meta["clock_map"]["offset_s"] > 1.5e9
    # the vehicle's own tlog of the flight: every attitude the station recorded is one the vehicle logged sending,
    # at the same vehicle-clock stamp with the same value (the station joined late and may lose a datagram)
    assert vrec.meta["vehicle_sysid"] == 1
    vt, mt = vrec["roll_rad"].t_s, mrec["roll_rad"].t_s
    at = np.minimum(np.searchsorted(vt, mt), vt.size - 1)
    assert mt.size > 200 and vt.size >= mt.size
    np.testing.assert_array_equal(vt[at], mt)
    np.testing.assert_array_equal(vrec["roll_rad"].values[at], mrec["roll_rad"].values)
    # the station's own overrides are read too, mapped onto the vehicle clock (where on it they land depends on
    # how steadily the vehicle keeps real time, which a busy machine does not guarantee; the map itself is
    # tested on a known clock in tests/flightlog/test_grid_channels_csv.py)
    mo = flightlog.read_log(mtlog, input="RC_CHANNELS_OVERRIDE")["stick_roll"]
    assert mo.stamp_source == "tlog record stamp on the vehicle clock"
    steps = mo.t_s[1:][np.diff(mo.values) != 0]
    assert steps.size > 10 and mrec["roll_rad"].t_s[0] < steps[0] < steps[-1] < mrec["roll_rad"].t_s[-1] + 1.0
    # identification: the vehicle-stamped RC_CHANNELS of both logs, over the span the station recorded
    window = (mrec["roll_rad"].t_s[0], mrec["roll_rad"].t_s[-1])
    res = {}
    for name, f in (("vehicle", vtlog), ("mavproxy", mtlog)):
        r = identify_log(f, axis="roll", params=params, window_s=window).axes["roll"].record
        assert r["data"]["input"]["stream"] == "RC_CHANNELS.chan1_raw"
        res[name] = r["parameters"]["body.I_xx_kg_m2"]
    v, m = res["vehicle"], res["mavproxy"]
    if v.get("withheld") or m.get("withheld"):
        # a busy machine can leave too little coherent excitation in 12 s (the evidence gates): then both logs
        # of the one flight say so alike, and neither carries a number
        assert v.get("withheld") and m.get("withheld") and v["reason"] == m["reason"], (v, m)
        assert v["mean"] is None and m["mean"] is None and v["std"] is None and m["std"] is None
        return
    assert m["mean"] == pytest.approx(v["mean"], rel=1e-4) and m["std"] < abs(m["mean"])
    truth = params["body.I_xx_kg_m2"]
    assert abs(m["mean"] - truth) < 3 * m["std"], (m, truth)
