"""Pilot and manoeuvres in the headless simulator (the hook behind simulate --maneuver/--pilot)."""

import numpy as np
import pytest

from flightlog.tlog import read_tlog
from scenarios import headless as hl
from sitl.errors import HeliSitlError


def test_hover_pilot_flies_a_3211_on_yaw_and_lands(tmp_path):
    path = tmp_path / "yaw.tlog"
    out = hl.simulate(maneuver="3211:yaw", pilot="hover", seed=0, tlog=str(path))
    assert out["final_phase"] == "landed"
    log = read_tlog(str(path))
    att = log["ATTITUDE"]
    yaw = np.degrees(np.unwrap(att["yaw"]))
    assert np.ptp(yaw) > 3.0  # the excitation shows in the response
    assert np.max(np.abs(np.degrees(att["roll"]))) < 20.0
    ov = log["RC_CHANNELS_OVERRIDE"]
    assert np.ptp(ov["chan4_raw"]) > 100  # yaw channel moved by the 3211 (0.15 of 500 us each way)


def test_stand_pilot_multisine_session(tmp_path):
    path = tmp_path / "roll.tlog"
    out = hl.simulate(maneuver="multisine", pilot="hover", stand="roll", seed=1, maneuver_duration_s=10.0,
                      amplitude=0.2, tlog=str(path))
    assert out["sim_time_s"] == pytest.approx(0.6 + 4.0 + 10.0 + 1.0, abs=0.03)
    roll = np.degrees(read_tlog(str(path))["SIM_STATE"]["roll"])
    assert 0.3 < np.std(roll) and np.max(np.abs(roll)) < 30.0  # truth: no tracker noise in it


def test_open_loop_on_a_stand_is_deterministic(tmp_path):
    a = tmp_path / "a.tlog"
    b = tmp_path / "b.tlog"
    hl.simulate(maneuver="3211:pitch", pilot="none", stand="pitch", seed=2, tlog=str(a))
    hl.simulate(maneuver="3211:pitch", pilot="none", stand="pitch", seed=2, tlog=str(b))
    assert a.read_bytes() == b.read_bytes()


def test_bad_specs_rejected():
    with pytest.raises(HeliSitlError):
        hl.simulate(maneuver="sawtooth:roll")
    with pytest.raises(HeliSitlError):
        hl.simulate(maneuver="3211:roll", pilot="autopilot")
