"""The Mission API's worked example (``scenarios.mission``'s docstring) flies as documented.

The example's code is taken from the docstring itself, so the documentation cannot drift from
what runs: headless against the in-process vehicle (:func:`campaign.flight.fly_mission`), and
live against the vehicle process through the real MAVSDK (:func:`scenarios.runner.run_mission`).
The oracle is the flight itself: the true height (SIM_STATE) reaches the commanded 2 m.
"""

import textwrap

import pytest

import scenarios.mission as mission_api
from scenarios import runner
from sitl.params import load_params


def _example_class():
    doc = mission_api.__doc__
    start = doc.index("height held 2 m within 0.2 m")
    block = doc[doc.index("::\n", start) + 3:]
    lines = []
    for line in block.splitlines():
        if line.strip() and not line.startswith("    "):
            break                                   # the first unindented line ends the literal block
        lines.append(line)
    namespace: dict = {}
    exec(compile(textwrap.dedent("\n".join(lines)), "scenarios.mission example", "exec"), namespace)
    return namespace["Climb"]


def _check_climb(res):
    assert res["passed"], res["reasons"]
    assert res["metrics"]["max_height_error_m"] < 0.2
    assert res["scenario"] == "climb"


def test_the_example_is_a_mission_of_the_api():
    Climb = _example_class()
    assert issubclass(Climb, mission_api.Mission)
    assert runner.Mission is mission_api.Mission      # the runner flies the same API it re-exports


def test_the_example_flies_headless():
    from campaign.flight import fly_mission

    Climb = _example_class()
    res = fly_mission(Climb(seed=0), load_params())
    _check_climb(res)
    assert 15.0 < res["sim_time_s"] < Climb.max_sim_s


@pytest.mark.network
@pytest.mark.mavsdk
@pytest.mark.extended    # ~20 s with the vehicle process's start-up; the headless test above flies the same hooks
def test_the_example_flies_live_through_mavsdk(tmp_path):
    Climb = _example_class()
    res = runner.run_mission(Climb(seed=0), speedup=None, tlog=str(tmp_path / "climb.tlog"))
    _check_climb(res)
    assert (tmp_path / "climb.tlog").stat().st_size > 0
