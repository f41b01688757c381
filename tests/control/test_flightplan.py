"""Designed flights (control/flightplan.py): the plan file, its limits, and the flight it flies.

Oracle: experiments.discrepancy_flights.fly, the synthetic flight the discrepancy workflow has always used,
flies the hover tour with the default multisine; the same tour written as a DesignedFlight must fly
bit-identical sticks, positions and states.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from control import flightplan as F
from control.flightplan import DesignedFlight, Excitation, FlightPlanError, Leg
from sitl.errors import HeliSitlError
from sitl.params import load_params


def _hover_tour_plan(seed: int, duration_s: float, excitation: float = 1.0, repeat: bool = True, tour=None):
    from experiments.discrepancy_flights import TOUR
    from scenarios.maneuvers import DEFAULT_AMPLITUDE

    legs = tuple(Leg(*row) for row in (tour or TOUR))
    return DesignedFlight(duration_s, 0.6, legs, repeat_legs=repeat,
                          excitation=Excitation({ax: excitation * a for ax, a in DEFAULT_AMPLITUDE.items()}, seed=seed))


@pytest.mark.parametrize("seed", [0, 11])
def test_hover_tour_flies_bit_identical_to_the_discrepancy_flight(seed):
    from experiments.discrepancy_flights import fly

    params = load_params()
    ref = fly(params, duration_s=12.0, seed=seed)
    got = F.fly_plan(params, _hover_tour_plan(seed, 12.0), seed=seed)
    assert got["sticks"].shape == (600, 4)
    np.testing.assert_array_equal(got["sticks"], ref.sticks)
    np.testing.assert_array_equal(got["pos_I_m"], ref.pos_I_m)
    np.testing.assert_array_equal(got["euler_rad"], ref.euler_rad)
    np.testing.assert_array_equal(got["truth_state"], ref.meta["truth_state"])
    assert got["ground_z_m"] == ref.meta["ground_z_m"]
    # it did fly: airborne near the take-off height, the multisine on after 3 s, the first leg (4 m north) begun
    last_s = got["pos_I_m"][-50:]
    assert 0.3 < got["ground_z_m"] - last_s[:, 2].mean() < 1.0
    assert np.std(np.diff(got["sticks"][200:, 3])) > 0.01
    assert last_s[:, 0].mean() > 2.0


def test_the_fast_tour_flies_once_then_holds():
    """repeat_legs=False: after the last leg the pilot holds its set point (no new goto)."""
    tour = ((0.5, 1.0, 0.0, 0.6, 2.0), (0.5, 0.0, 0.0, 0.6, 2.0))
    plan = _hover_tour_plan(0, 1.0, excitation=0.0, repeat=False, tour=tour)
    pp = F.PlanPilot(plan, F.pilot_design_for(load_params()))
    from sitl.simulator import Simulator

    sim = Simulator(load_params(), stand="free", seed=0)
    sim.armed = True
    for _ in range(1500):
        m = sim.measure()
        sim.set_sticks(**pp.step(m.time_s, m.pos_I_m, m.euler_rad))
        sim.step(0.02)
    assert pp.leg == 2                              # both legs flown, none again
    np.testing.assert_allclose(pp.pilot.setpoint_ned[:2], [0.0, 0.0], atol=1e-9)


def test_round_trip(tmp_path):
    plan = DesignedFlight(60.0, 1.0, (Leg(2.0, 25.0, 0.0, 0.8, 5.0), Leg(0.0, 0.0, -3.5, 2.5, 1.5)),
                          repeat_legs=False,
                          excitation=Excitation({"heave": 0.08, "roll": 0.0}, 0.5, 4.0, 20.0, 2.0, 42),
                          purpose="collective compliance", effects=("collective_compliance",),
                          predicted={"collective_compliance": {"strength_min": 0.3, "parameters": {"K5": 120.0}}},
                          mode_hint="POSITION")
    assert DesignedFlight.from_dict(plan.to_dict()) == plan
    d = json.loads(json.dumps(plan.to_dict()))
    assert d["format"] == "heli-sitl flight plan" and d["version"] == 1
    assert DesignedFlight.from_dict(d) == plan
    path = plan.save(tmp_path / "p.json")
    assert DesignedFlight.load(path) == plan
    # optional fields take their defaults
    minimal = {"format": "heli-sitl flight plan", "version": 1, "duration_s": 10, "takeoff_height_m": 1,
               "legs": [], "excitation": {"amplitude": {}}}
    m = DesignedFlight.from_dict(minimal)
    assert m == DesignedFlight(10.0, 1.0)
    assert m.repeat_legs and m.mode_hint == "ALT_HOLD" and m.excitation.f_max_hz == 8.0


def _good():
    return DesignedFlight(30.0, 1.0, (Leg(3.0, 4.0, 0.0, 0.6, 1.2),),
                          excitation=Excitation({"heave": 0.04})).to_dict()


def _edit(path, value):
    d = _good()
    node = d
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


BAD = [
    (("duration_s",), KeyError, "missing field 'duration_s'"),
    (("legs",), KeyError, "missing field 'legs'"),
    (("excitation", "amplitude"), KeyError, "missing field 'amplitude' in excitation"),
    (("legs", 0, "speed_m_s"), KeyError, "missing field 'speed_m_s' in legs[0]"),
    (("duration_s",), -5.0, "duration_s must be in (0, 3600] s, got -5"),
    (("legs", 0, "duration_s"), -1.0, "legs[0].duration_s must not be negative, got -1"),
    (("excitation", "amplitude", "heave"), 1.5, "excitation.amplitude.heave 1.5 is beyond the stick range (0..1)"),
    (("excitation", "amplitude", "roll"), -0.1, "excitation.amplitude.roll -0.1 is beyond the stick range"),
    (("legs", 0, "height_m"), 0.05, "legs[0].height_m 0.05 m is outside 0.1..20 m"),
    (("takeoff_height_m",), 25.0, "takeoff_height_m 25 m is outside 0.1..20 m"),
    (("legs", 0, "speed_m_s"), 9.0, "legs[0].speed_m_s 9 m/s is outside (0, 8]"),
    (("excitation", "f_max_hz"), 30.0, "excitation.f_max_hz 30 Hz is above 20 Hz"),
    (("excitation", "f_max_hz"), 0.05, "excitation.f_max_hz 0.05 Hz is below f_min_hz 0.1 Hz"),
    (("excitation", "amplitude", "throttle"), 0.1, "unknown axis 'throttle'"),
    (("legs", 0, "north_m"), "far", "legs[0].north_m must be a finite number, got 'far'"),
    (("format",), "tlog", "'format' must be 'heli-sitl flight plan'"),
    (("mode_hint",), "LOITER", "mode_hint 'LOITER' is not one of"),
    (("colour",), "red", "unknown field 'colour'"),
    (("legs", 0, "speed"), 1.0, "unknown field 'legs[0].speed'"),
]


@pytest.mark.parametrize("path,value,message", BAD, ids=[m for _, _, m in BAD])
def test_bad_file_names_the_problem(tmp_path, path, value, message):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(_edit(path, value)))
    with pytest.raises(FlightPlanError) as info:
        DesignedFlight.load(f)
    text = str(info.value)
    assert isinstance(info.value, HeliSitlError)
    assert message in text and "\n" not in text and str(f) in text


def test_unreadable_files(tmp_path):
    with pytest.raises(FlightPlanError, match="cannot read it"):
        DesignedFlight.load(tmp_path / "none.json")
    f = tmp_path / "x.json"
    f.write_text("{not json")
    with pytest.raises(FlightPlanError, match="not JSON"):
        DesignedFlight.load(f)


def test_limits_also_hold_in_code():
    with pytest.raises(FlightPlanError, match="speed_m_s"):
        DesignedFlight(10.0, 1.0, (Leg(1.0, 0.0, 0.0, 1.0, 0.0),))
    with pytest.raises(FlightPlanError, match="no harmonic"):
        DesignedFlight(10.0, 1.0, excitation=Excitation({"yaw": 0.1}, f_min_hz=0.3, f_max_hz=0.4, period_s=2.0))


def test_describe_in_human_terms():
    plan = DesignedFlight(60.0, 1.0, (Leg(2.0, 25.0, 0.0, 0.8, 5.0), Leg(2.0, 0.0, -15.0, 0.8, 4.0)),
                          repeat_legs=False, excitation=Excitation({"heave": 0.08}, 0.5, 4.0),
                          effects=("collective_compliance",),
                          predicted={"collective_compliance": {"strength_min": 0.25, "parameters": {"K5": 100.0}}})
    text = F.describe(plan)
    first = text.splitlines()[0]
    # 0.08 of the collective's 1000 us range is 80 us; the legs in metres and directions
    assert first.startswith("ALT_HOLD at 1 m; collective multisine 0.5-4 Hz, +-8 % stick (+-80 us), 60 s; then legs: "
                            "25 m north of take-off at 0.8 m height, at 5 m/s; hold 2 s; 15 m west of take-off")
    assert "then hold the last set point" in text and "strength_min 0.25 (K5 = 100)" in text
    assert "climb rate" in text                     # what the collective stick does in ALT_HOLD
    roll = F.describe(DesignedFlight(20.0, 0.5, excitation=Excitation({"roll": 0.1, "yaw": 0.2}),
                                     mode_hint="STABILIZE"))
    assert "roll + yaw multisine 0.1-8 Hz, roll +-10 % stick (+-50 us), yaw +-20 % stick (+-100 us), 20 s" in roll
    assert "legs" not in roll and "thrust" in roll
