"""sitl.batch: N helicopters in one call are N simulators."""

import numpy as np
import pytest

from sitl.batch import Fleet, step_simulators
from sitl.errors import ParamError
from sitl.params import load_params
from sitl.simulator import Simulator
from sitl.trim import trim_hover


def _fleet(n, wind=False):
    base = load_params()
    trim = trim_hover(base)
    sims = []
    for i in range(n):
        p = base.with_values({"body.I_xx_kg_m2": 0.137 * (0.8 + 0.1 * i), "body.mass_kg": 1.36 + 0.02 * i,
                              "effects.servo_delay.enabled": bool(i % 2),
                              "effects.wind.enabled": wind and i % 2 == 0})
        s = Simulator(p, seed=i)
        if i % 3:   # in the air near trim, with different commands and a disturbance
            s.reset(state=trim.state)
            s.set_commands(trim.commands + np.array([0.0005 * i, -0.0003 * i, 0.2 * i, 0.5]))
            s.set_disturbance(moment_B_Nm=(0.01 * i, 0.0, 0.0))
        else:       # on the skids: lifts off (an event) under a high collective
            s.set_sticks(collective=0.6)
        s.armed = True
        sims.append(s)
    return sims


def test_batch_is_identical_to_separate_simulators():
    ref, batch = _fleet(6), _fleet(6)
    ev_ref, ev_batch = [[] for _ in ref], [[] for _ in ref]
    for _ in range(40):     # 40 frames of 20 ms, with a command change half way
        for i, s in enumerate(ref):
            ev_ref[i] += s.step(0.02)
        for i, evs in enumerate(step_simulators(batch, 0.02)):
            ev_batch[i] += evs
        if _ == 20:
            for s in ref + batch:
                s.set_sticks(roll=0.1, collective=0.5)
    for a, b, ea, eb in zip(ref, batch, ev_ref, ev_batch, strict=True):
        np.testing.assert_allclose(b.state, a.state, rtol=0, atol=1e-12)
        assert b.time_s == a.time_s and b.landed == a.landed and ea == eb
    assert any(e.kind == "liftoff" for e in ev_ref[0])
    assert not np.allclose(ref[1].state, ref[2].state)


def test_batch_needs_one_fidelity_and_stand():
    with pytest.raises(ParamError, match="one fidelity, stand"):
        step_simulators([Simulator(), Simulator(stand="roll")], 0.02)
    assert step_simulators([], 1.0) == []


def _step_alike(ref, fleet, durations):
    """Step the simulators of ``ref`` one by one and ``fleet`` together by each duration; their events."""
    ev_ref, ev_fleet = [[] for _ in ref], [[] for _ in ref]
    for d in durations:
        for i, s in enumerate(ref):
            ev_ref[i] += s.step(d)
        for i, evs in enumerate(fleet.step(d)):
            ev_fleet[i] += evs
    return ev_ref, ev_fleet


def test_a_fleet_is_its_simulators_with_gusts_own_clocks_and_a_blow_up():
    """A Fleet's rows are the simulators' own arrays: Dryden gusts drawn at each one's 20 ms frames (steps that
    straddle frames, simulators whose clocks differ), inputs and resets between steps, and a blow-up."""
    ref, sims = _fleet(5, wind=True), _fleet(5, wind=True)
    assert ref[0].turbulence is not None and ref[1].turbulence is None
    for group in (ref, sims):       # one simulator ahead of the others by 7 physics steps, stepped alone
        group[2].step(7 * group[2].dt_s)
    fleet = Fleet(sims)
    ev_ref, ev_fleet = _step_alike(ref, fleet, [0.013, 0.02, 0.047, 0.0, 0.1])
    for group in (ref, sims):       # inputs and a reset through the simulators themselves, between fleet steps
        group[1].set_sticks(roll=-0.2, collective=0.55)
        group[3].reset(seed=9)
        group[3].set_sticks(collective=0.7)
        group[4].set_disturbance(force_B_N=(0.0, 0.0, -1e9))    # blows up: reset to rest, the others go on
    more_ref, more_fleet = _step_alike(ref, fleet, [0.03, 0.25, 0.1])   # lift-offs reported after 0.3 s
    for i, (a, b) in enumerate(zip(ref, sims, strict=True)):
        np.testing.assert_allclose(b.state, a.state, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(b._dist, a._dist)
        assert b.time_s == a.time_s and b.landed == a.landed
        assert ev_fleet[i] + more_fleet[i] == ev_ref[i] + more_ref[i]
        assert np.shares_memory(b._x, fleet.X)
    assert any(e.kind == "blowup" for e in more_ref[4]) and not any(e.kind == "blowup" for e in more_ref[0])
    assert any(e.kind == "liftoff" for e in more_ref[3])
    assert ref[2].time_s != ref[1].time_s and np.any(ref[0]._dist[6:9] != 0.0)
