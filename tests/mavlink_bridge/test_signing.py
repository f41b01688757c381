"""MAVLink 2 signing: with a key, only signed overrides, commands and parameter writes count."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightlog.tlog import read_tlog
from mavlink_bridge.vehicle import signing_key_from_passphrase

M = mavlink2
pytestmark = pytest.mark.network


def _chan1(c, timeout=3.0):
    c.drain()
    rc = c.wait("RC_CHANNELS", timeout)
    assert rc is not None
    return rc.chan1_raw


def test_signed_override_moves_unsigned_does_not(spawn, tmp_path):
    key = signing_key_from_passphrase("heli secret")
    tlog = tmp_path / "signed.tlog"
    vp, c = spawn("--signing-key", "heli secret", "--tlog", str(tlog), "--json", key=key)
    # what the vehicle sends is signed with our key (the client verified it)
    hb = c.wait("HEARTBEAT", 3)
    assert hb._signed

    unsigned = M.MAVLink(None, 255, 190)
    wrong = M.MAVLink(None, 255, 190)
    wrong.signing.secret_key = signing_key_from_passphrase("not the key")
    wrong.signing.sign_outgoing = True
    wrong.signing.timestamp = c.mav.signing.timestamp

    def override(pwm, mav):
        msg = M.MAVLink_rc_channels_override_message(1, 1, pwm, *([65535] * 7), *([0] * 10))
        c.send(msg, mav)

    for _ in range(3):
        override(1800, unsigned)
        time.sleep(0.05)
    assert _chan1(c) == 1500
    override(1850, wrong)
    assert _chan1(c) == 1500
    # unsigned arm and parameter write are dropped as well (no ACK, no change)
    c.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), unsigned)
    assert c.wait("COMMAND_ACK", 1.0) is None
    c.send(M.MAVLink_param_set_message(1, 1, b"SIM_DIST_MX", 2.0, 9), unsigned)
    # an unsigned read is fine
    c.send(M.MAVLink_param_request_read_message(1, 1, b"SIM_DIST_MX", -1), unsigned)
    pv = c.wait("PARAM_VALUE", 3, cond=lambda m: m.param_id == "SIM_DIST_MX")
    assert pv is not None and pv.param_value == 0.0

    # the signed client is obeyed
    override(1700, None)
    assert _chan1(c) == 1700
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED

    vp.stop()
    counters = vp.summary()["counters"]
    assert counters["unsigned"] >= 5 and counters["bad_signature"] >= 1
    # the signed packets are in the log as received, signatures included
    log = read_tlog(tlog)
    ovr = log["RC_CHANNELS_OVERRIDE"]
    assert 1700 in ovr["chan1_raw"].tolist()
