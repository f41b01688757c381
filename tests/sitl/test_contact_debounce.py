"""The skid contact's events and landed state are debounced (issue 27: "touchdown, lift-off, touchdown")."""

from __future__ import annotations

import pytest

from sitl.simulator import LIFTOFF_HOLD_S, Simulator


def _hop(up_s: float):
    """On the skids, armed: a collective burst above hover for ``up_s``, then low collective until it rests."""
    sim = Simulator()
    sim.armed = True
    events, contact = [], []
    sim.set_sticks(collective=0.75)
    for _ in range(int(round(up_s / 0.005))):
        events += sim.step(0.005)
        contact.append(sim.landed)
    sim.set_sticks(collective=0.0)
    for _ in range(400):
        events += sim.step(0.005)
        contact.append(sim.landed)
    return sim, events, contact


def test_a_hop_shorter_than_the_hold_is_one_landing():
    sim, events, contact = _hop(0.05)
    # the physics let go of the ground and came back (the kernel's contact)...
    assert False in contact and contact[-1]
    left = contact.index(False)
    back = left + contact[left:].index(True)
    assert 0 < (back - left) * 0.005 < LIFTOFF_HOLD_S
    # ...but that is no flight: no event, and the debounced state never left the ground
    assert events == []
    assert sim.on_ground and sim.truth().on_ground


def test_a_flight_longer_than_the_hold_reports_when_the_skids_left():
    sim, events, contact = _hop(0.5)
    left = contact.index(False)
    assert len(events) == 2 and events[0].kind == "liftoff"
    assert events[1].kind in ("touchdown", "hard_landing")       # down again, reported once
    # stamped when the contact let go (the step after), not when the hold ran out
    assert events[0].time_s == pytest.approx((left + 1) * 0.005)
    assert sim.on_ground


def test_on_ground_turns_false_after_the_hold():
    sim = Simulator()
    sim.armed = True
    sim.set_sticks(collective=0.75)
    t_left = None
    while t_left is None:
        sim.step(0.005)
        if not sim.landed:
            t_left = sim.time_s
    assert sim.on_ground                       # just left: still "on the ground"
    sim.step(LIFTOFF_HOLD_S - 0.02)
    assert not sim.landed and sim.on_ground
    ev = sim.step(0.03)
    assert [e.kind for e in ev] == ["liftoff"] and not sim.on_ground
