"""sitl.batch: N helicopters in one call are N simulators."""

import numpy as np
import pytest

from sitl.batch import step_simulators
from sitl.errors import ParamError
from sitl.params import load_params
from sitl.simulator import Simulator
from sitl.trim import trim_hover


def _fleet(n):
    base = load_params()
    trim = trim_hover(base)
    sims = []
    for i in range(n):
        p = base.with_values({"body.I_xx_kg_m2": 0.137 * (0.8 + 0.1 * i), "body.mass_kg": 1.36 + 0.02 * i,
                              "effects.servo_delay.enabled": bool(i % 2)})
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
    for a, b, ea, eb in zip(ref, batch, ev_ref, ev_batch):
        np.testing.assert_allclose(b.state, a.state, rtol=0, atol=1e-12)
        assert b.time_s == a.time_s and b.landed == a.landed and ea == eb
    assert any(e.kind == "liftoff" for e in ev_ref[0])
    assert not np.allclose(ref[1].state, ref[2].state)


def test_batch_needs_one_fidelity_and_stand():
    with pytest.raises(ParamError, match="one fidelity, stand"):
        step_simulators([Simulator(), Simulator(stand="roll")], 0.02)
    assert step_simulators([], 1.0) == []
