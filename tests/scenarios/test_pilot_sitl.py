"""The virtual pilot flying sitl's Simulator headless, from sim.measure() only.

The harness here (not the pilot) touches the simulator: it hands the pilot the
noisy tracker reading, applies its sticks one frame later (as over a 50 Hz link),
and judges by the noise-free truth.
"""


import numpy as np
import pytest

from scenarios import maneuvers as mv
from scenarios import pilot as pl
from sitl.params import load_params
from sitl.simulator import Simulator

DT = 0.02


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def hover_design(params):
    return pl.design(pl.hover_model(params))


def fly(sim, pilot, seconds, script=None, delay=1):
    """Run the loop; ``script(t, pilot, sim)`` is called each frame before the pilot."""
    queue = [dict(roll=0.0, pitch=0.0, collective=0.0, yaw=0.0)] * delay
    log = []
    events = []
    for _ in range(int(round(seconds / DT))):
        t = sim.time_s
        if script:
            script(t, pilot, sim)
        m = sim.measure()
        queue.append(pilot.step(t, m.pos_I_m, m.euler_rad))
        sim.set_sticks(**queue.pop(0))
        events += sim.step(DT)
        tr = sim.truth()
        log.append(np.concatenate([[t], tr.pos_I_m, tr.euler_rad]))
    return np.array(log), events


def _window(log, t0, t1):
    return log[(log[:, 0] >= t0) & (log[:, 0] < t1)]


@pytest.mark.parametrize("seed", [0, 3])
def test_takeoff_hover_30s_and_land(params, hover_design, seed):
    sim = Simulator(params, seed=seed)
    sim.armed = True
    pilot = pl.VirtualPilot(hover_design)

    def script(t, p, s):
        if abs(t - 0.5) < 1e-9:
            p.takeoff(1.0)
        if abs(t - 45.0) < 1e-9:
            p.land()

    log, events = fly(sim, pilot, 56.0, script)
    kinds = [e.kind for e in events]
    assert "liftoff" in kinds and "touchdown" in kinds
    assert "hard_landing" not in kinds and "blowup" not in kinds
    hold = _window(log, 12.0, 42.0)  # 30 s of hover
    sp = np.array([0.0, 0.0, log[0, 3] - 1.0])
    pos_err = np.linalg.norm(hold[:, 1:4] - sp, axis=1)
    trim = hover_design.model.x_trim
    att_err = np.degrees(np.abs(hold[:, 4:7] - np.array([trim[6], trim[7], 0.0])))
    assert pos_err.max() < 0.3, f"max position error {pos_err.max():.3f} m"
    assert att_err.max() < 5.0, f"max attitude error {att_err.max():.2f} deg"
    assert pilot.phase == "landed"
    assert sim.truth().landed


def test_goto_set_points(params, hover_design):
    sim = Simulator(params, seed=1)
    sim.armed = True
    pilot = pl.VirtualPilot(hover_design)
    ground = None

    def script(t, p, s):
        nonlocal ground
        if abs(t - 0.5) < 1e-9:
            p.takeoff(1.0)
            ground = p.ground_z_m
        if abs(t - 10.0) < 1e-9:
            p.goto(1.5, -1.0, ground - 1.5, speed_m_s=0.5)

    log, _ = fly(sim, pilot, 25.0, script)
    end = log[-1, 1:4]
    assert np.linalg.norm(end - [1.5, -1.0, ground - 1.5]) < 0.15


def test_gust_recovery_worse_without_flybar(params, hover_design):
    """Same pilot (designed with the flybar), same gust; the flybar-less airframe errs more."""

    def run(p):
        sim = Simulator(p, seed=2)
        sim.armed = True
        pilot = pl.VirtualPilot(hover_design)

        def script(t, pi, s):
            if abs(t - 0.5) < 1e-9:
                pi.takeoff(1.0)
            if abs(t - 15.0) < 1e-9:
                s.set_disturbance(moment_B_Nm=(0.3, 0.2, 0.0))
            if abs(t - 15.5) < 1e-9:
                s.set_disturbance()

        log, events = fly(sim, pilot, 25.0, script)
        g = _window(log, 15.0, 25.0)
        sp = np.array([0.0, 0.0, log[0, 3] - 1.0])
        return (np.linalg.norm(g[:, 1:4] - sp, axis=1).max(),
                np.degrees(np.abs(g[:, 4] - hover_design.model.x_trim[6])).max())

    pos_on, att_on = run(params)
    pos_off, att_off = run(params.with_values({"effects.flybar.enabled": False}))
    assert pos_on < 0.5 and att_on < 15.0
    assert pos_off > pos_on and att_off > att_on


@pytest.mark.parametrize("stand", ["roll", "pitch", "yaw", "heave"])
def test_stand_pilot_holds_axis_under_excitation(params, stand):
    d = pl.design_axis(pl.stand_model(params, stand), stand)
    sim = Simulator(params, stand=stand, seed=0)
    sim.armed = True
    sp = pl.StandPilot(d)
    sp.start()
    ex = mv.make(f"3211:{stand}", duration_s=7.0, start_s=4.0)

    def script(t, p, s):
        p.set_offsets(ex(t))

    log, events = fly(sim, sp, 14.0, script)
    assert not [e for e in events if e.kind == "blowup"]
    late = _window(log, 4.0, 14.0)
    if stand == "heave":
        z_trim = d.model.x_trim[d.measured]
        assert np.max(np.abs(late[:, 3] - z_trim)) < 0.15
    else:
        i = 4 + ("roll", "pitch", "yaw").index(stand)
        assert np.max(np.abs(np.degrees(late[:, i]))) < 10.0
        # the excitation moved the axis measurably (identification needs signal)
        assert np.ptp(np.degrees(late[:, i])) > 0.5


VARIANTS = {
    "heavier, other inertia": {"body.mass_kg": 1.6, "body.I_xx_kg_m2": 0.18, "body.I_yy_kg_m2": 0.17},
    "no ground effect, no compliance": {"effects.ground_effect.enabled": False,
                                        "effects.collective_compliance.enabled": False},
    "servo lag on": {"effects.servo_delay.enabled": True},
    "first-harmonic flybar": {"effects.flybar.model": "first_harmonic"},
    "no tail gyro": {"effects.tail_gyro.enabled": False},
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_gains_come_from_the_linearisation_of_each_airframe(params, variant):
    """The same design procedure, re-run on a different airframe, flies it: no per-seed tuning."""
    p = params.with_values(VARIANTS[variant])  # every variant is a valid parameter set
    model = pl.hover_model(p)
    if VARIANTS[variant].get("effects.servo_delay.enabled"):
        assert "servo_cmd[0]" in model.state_names
    d = pl.design(model)
    for seed in (11, 12):
        sim = Simulator(p, seed=seed)
        sim.armed = True
        pilot = pl.VirtualPilot(d)

        def script(t, pi, s):
            if abs(t - 0.5) < 1e-9:
                pi.takeoff(1.0)

        log, events = fly(sim, pilot, 22.0, script)
        hold = _window(log, 10.0, 22.0)
        sp = np.array([0.0, 0.0, log[0, 3] - 1.0])
        err = np.linalg.norm(hold[:, 1:4] - sp, axis=1).max()
        att = np.degrees(np.abs(hold[:, 4:6] - d.model.x_trim[d.i_eul[:2]])).max()
        assert err < 0.3 and att < 5.0, f"{variant}, seed {seed}: {err:.3f} m, {att:.2f} deg"
