"""``heli-sitl simulate`` with the scenarios layer's pilot and manoeuvres (layer 5 wiring)."""

import subprocess
import sys

import numpy as np
import pytest

from flightlog.tlog import read_tlog


def simulate(tmp_path, name, *args):
    out = tmp_path / name
    r = subprocess.run([sys.executable, "-m", "heli_sitl.cli", "simulate", "--tlog", str(out), *args],
                       capture_output=True, text=True, timeout=180)
    return r, out


@pytest.mark.extended
def test_maneuver_on_the_roll_stand_is_flown_and_logged_deterministically(tmp_path):
    args = ("--stand", "roll", "--maneuver", "3211:roll", "--pilot", "hover", "--seed", "4")
    r1, a = simulate(tmp_path, "a.tlog", *args)
    assert r1.returncode == 0, r1.stderr
    r2, b = simulate(tmp_path, "b.tlog", *args)
    assert r2.returncode == 0, r2.stderr
    assert a.read_bytes() == b.read_bytes()
    r3, c = simulate(tmp_path, "c.tlog", *args[:-1], "5")
    assert r3.returncode == 0 and c.read_bytes() != a.read_bytes()

    log = read_tlog(a)
    att = log["ATTITUDE"]
    rc = log["RC_CHANNELS"]
    ch1 = rc["chan1_raw"].astype(float)
    # the 3211 has four switches of the roll stick about its centre value
    centred = ch1 - np.median(ch1)
    big = centred[np.abs(centred) > 0.5 * np.max(np.abs(centred))]
    assert np.count_nonzero(np.diff(np.sign(big)) != 0) >= 3
    # the true roll angle answers it; only roll moves on the roll stand
    truth = log["SIM_STATE"]
    assert np.std(truth["roll"]) > np.radians(1.0)
    assert np.all(truth["pitch"] == 0.0) and np.all(truth["yaw"] == truth["yaw"][0])
    assert len(att["roll"]) >= 50 * 10


def test_simulate_without_inputs_or_pilot_is_a_clear_error(tmp_path):
    r, out = simulate(tmp_path, "x.tlog")
    assert r.returncode == 2
    assert "--inputs" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() or out.stat().st_size == 0
