"""The designed-flight loop (issue 26, item 2): an effect the default 30 s hover tour misses, a flight proposed
for it by the workflow (from the model and the log's noise floor only), that flight flown with the same truth, and
the effect named there, its fitted values within 2 sigma of the truth (experiments/discrepancy_loop.py).

The cheapest cases run by default (a 30-60 s proposal each); the others are ``extended``. Seeds 9200+: the docs
figure's are 7300+ (scripts/designed_flights.py).
"""

from __future__ import annotations

import pytest

from experiments.discrepancy_loop import LOOP_CASES, run_loop
from sysid.discrepancy.propose import TARGET_STRENGTH

SEED = 9200


def _check_loop(case: str) -> dict:
    r = run_loop((case, SEED))
    label = LOOP_CASES[case][2]
    # missed on the default flight, and the report said why: it could not show the effect at its true strength
    assert r["before"]["named"] != label
    assert r["before"]["strength_min"] > r["s_true"]
    # proposed: a flight predicted to show it at half the file's strength (or the best the family has)
    mine = [p for p in r["proposals"] if p["candidate"] == label]
    assert len(mine) == 1 and mine[0]["file"] is None   # nothing written by the library call
    assert mine[0]["strength_min"] < r["before"]["strength_min"]
    assert mine[0]["reached"] == (mine[0]["strength_min"] <= TARGET_STRENGTH)
    # flown with the same truth: named, its parameters within 2 sigma of the truth
    a = r["after"]
    assert a["named"] == label, a["verdict"]
    assert a["z"] and all(abs(z) <= 2.0 for z in a["z"].values()), a["z"]
    return r


def test_collective_compliance_missed_proposed_flown_named():
    r = _check_loop("collective_compliance")
    assert r["proposals"][0]["reached"]


def test_rotor_speed_at_half_strength_missed_proposed_flown_named():
    _check_loop("rotor_speed")


def test_negative_control_names_nothing_on_the_proposed_flight():
    r = run_loop(("none", SEED))
    assert r["before"]["named"] is None
    assert r["proposals"], "the 30 s tour shows some effects only above half strength"
    assert r["after"] is not None and r["after"]["named"] is None, r["after"]["verdict"]


@pytest.mark.extended
@pytest.mark.parametrize("case", ["fuselage_drag", "servo_delay", "sensor_bias", "servo_dynamics"])
def test_loop_extended(case):
    _check_loop(case)
