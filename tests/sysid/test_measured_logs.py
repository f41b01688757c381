"""identify on logs as real recorders deliver them, each edit applied to one simulated 120 s roll-stand
flight with a known truth: the result stays within the issue's target (I_xx within 10 % and within
3 sigma of the truth flown), or the tool names the reason (attitude at 10 Hz). Edits: attitude at 10 and 25 Hz, jittered
stamps, 3 % of packets dropped, a 2 s gap, ground-station epoch stamps, a log holding two vehicles,
swapped channels, and a reversed channel with the log's own calibration."""

from __future__ import annotations

import numpy as np
import pytest

from flightlog.tlog import read_tlog
from sysid.identify import LogError, identify_log

I_XX = "body.I_xx_kg_m2"


@pytest.fixture(scope="module")
def roll_flight(stand_log):
    return stand_log("roll_default", "roll", {})


def _keep(log, msg, keep):
    m = log[msg]
    for k in list(m):
        m[k] = np.asarray(m[k])[keep]


def _ixx(log, params, **kw):
    return identify_log(log, axis="roll", params=params, **kw).axes["roll"].record


def _on_target(res, params):
    est, truth = res["parameters"][I_XX], params[I_XX]
    assert abs(est["mean"] / truth - 1) < 0.10, est
    assert abs(est["mean"] - truth) < 3 * est["std"], est


def _rate(step):
    def edit(log, rng):
        _keep(log, "ATTITUDE", np.arange(len(log["ATTITUDE"]["_time_s"])) % step == 0)
    return edit


def _jitter(log, rng):
    a = log["ATTITUDE"]
    jitter = rng.integers(-3, 4, a["time_boot_ms"].size)
    a["time_boot_ms"] = (a["time_boot_ms"].astype(np.int64) + jitter).astype(np.uint32)


def _drop(log, rng):
    for msg in list(log):
        _keep(log, msg, rng.random(len(log[msg]["_time_s"])) > 0.03)


def _gap(log, rng):
    for msg in list(log):
        t = log[msg]["_time_s"]
        _keep(log, msg, (t < 60.0) | (t > 62.0))


def _epoch(log, rng):
    for m in log.values():
        m["_time_s"] = m["_time_s"] + 1.7e9 + np.abs(rng.normal(0, 0.002, m["_time_s"].size))


@pytest.mark.parametrize("edit", [_rate(2), _jitter, _drop, _gap, _epoch],
                         ids=["attitude_25Hz", "jitter_3ms", "drop_3pct", "gap_2s", "gcs_epoch"])
def test_damaged_or_unusual_logs_stay_on_target(roll_flight, edit):
    path, params = roll_flight
    log = read_tlog(path)
    edit(log, np.random.default_rng(7))
    res = _ixx(log, params)
    _on_target(res, params)
    if edit is _gap:
        assert "split by gaps into 2 segments" in res["data"]["grid"]["note"]


def test_attitude_at_10_hz_is_named_too_slow(roll_flight):
    """At 10 Hz the attitude has under 10 samples per period of the roll pole: the tool says so and
    withholds the inertia instead of printing a number it cannot stand behind."""
    path, params = roll_flight
    log = read_tlog(path)
    _rate(5)(log, None)
    res = _ixx(log, params)
    assert res["data"]["output"]["rate_hz"] == pytest.approx(10.0, rel=1e-6)
    assert "output_rate_low" in [f["code"] for f in res["findings"]]
    est = res["parameters"][I_XX]
    assert est["value"] is None and "rate too low" in est["reason"]


def test_two_vehicles_need_sysid_and_each_is_itself(roll_flight):
    path, params = roll_flight
    one = read_tlog(path)
    two = read_tlog(path)
    for m in two.values():  # a second vehicle: the same traffic from system 2 (and overrides addressed to it)
        m["_srcSystem"] = np.where(m["_srcSystem"] == 1, 2, m["_srcSystem"]).astype(np.uint8)
        if "target_system" in m:
            m["target_system"] = np.where(m["target_system"] == 1, 2, m["target_system"]).astype(np.uint8)
    both = {k: {f: np.concatenate([one[k][f], two[k][f]]) for f in one[k]} for k in one}
    with pytest.raises(LogError, match=r"2 vehicles \(system ids 1, 2\)"):
        _ixx(both, params)
    ref = _ixx(read_tlog(path), params)["parameters"][I_XX]
    for sid in (1, 2):
        assert _ixx(both, params, sysid=sid)["parameters"][I_XX] == ref


def test_swapped_channels_are_named_and_mapped(roll_flight):
    path, params = roll_flight
    log = read_tlog(path)
    for msg in ("RC_CHANNELS_OVERRIDE", "RC_CHANNELS"):
        o = log[msg]
        o["chan1_raw"], o["chan2_raw"] = o["chan2_raw"].copy(), o["chan1_raw"].copy()
    # the vehicle's own commands in use (DEBUG_FLOAT_ARRAY) do not depend on the channel map: with them
    # in the log the swapped sticks are passed over, and the inertia is the same as the plain log's
    ref = _ixx(read_tlog(path), params)["parameters"][I_XX]
    assert _ixx(log, params)["parameters"][I_XX]["mean"] == pytest.approx(ref["mean"], rel=0.02)
    del log["DEBUG_FLOAT_ARRAY"]                # a log of sticks alone (another vehicle's, or a stream turned off)
    with pytest.raises(LogError, match=r"chan1_raw\) is constant.*--channels"):
        _ixx(log, params)
    assert _ixx(log, params, channels="2,1,3,4")["parameters"][I_XX] == ref


def test_reversed_channel_with_the_logs_calibration(roll_flight):
    """A ground station's tlog: sticks from RC_CHANNELS, channel 1 reversed in the transmitter and
    RC1_REVERSED = 1 in the PARAM_VALUEs it downloaded: the same result as the plain channel."""
    from pymavlink.dialects.v20 import common as M

    path, params = roll_flight

    def rc_only():
        log = read_tlog(path)
        del log["RC_CHANNELS_OVERRIDE"]  # (RC_CHANNELS at 50 Hz is the default source anyway)
        return log

    ref = _ixx(rc_only(), params)
    assert ref["data"]["input"]["stream"] == "RC_CHANNELS.chan1_raw"
    _on_target(ref, params)
    log = rc_only()
    rc = log["RC_CHANNELS"]
    rc["chan1_raw"] = (3000 - rc["chan1_raw"].astype(int)).astype(np.uint16)
    t0 = float(rc["_time_s"][0])
    log["PARAM_VALUE"] = {"param_id": np.array(["RC1_REVERSED"]), "param_value": np.array([1.0], np.float32),
                          "param_type": np.array([M.MAV_PARAM_TYPE_REAL32]), "param_count": np.array([1]),
                          "param_index": np.array([0]), "_time_s": np.array([t0]),
                          "_srcSystem": np.array([1], np.uint8), "_srcComponent": np.array([1], np.uint8)}
    assert _ixx(log, params)["parameters"][I_XX] == ref["parameters"][I_XX]
