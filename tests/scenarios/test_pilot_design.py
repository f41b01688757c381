"""LQG design machinery of the virtual pilot, on a small linear oracle model.

The oracle is a 12-state rigid-body hover model with first-order rate
responses (the paper's identified roll/pitch/yaw poles); the pilot flies the
exact discrete plant with the tracker's noise, so any failure is the design's.
"""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from scenarios import pilot as pl

G = 9.8


def oracle_model():
    names = pl.POS + pl.VEL + pl.EUL + ("omega_B_rad_s[0]", "omega_B_rad_s[1]", "omega_B_rad_s[2]")
    A = np.zeros((12, 12))
    B = np.zeros((12, 4))
    A[0:3, 3:6] = np.eye(3)
    A[3, 7] = -G  # nose up -> thrust tilts back -> decelerate north
    A[4, 6] = G   # roll right -> accelerate east
    A[5, 5] = -0.9  # heave damping (paper K_1)
    A[6:9, 9:12] = np.eye(3)
    A[9, 9], A[10, 10], A[11, 11] = -9.65, -3.80, -12.3
    B[9, 0], B[10, 1], B[11, 3] = 60.0, 25.0, 40.0  # rate per full stick, rad/s^2
    B[5, 2] = -20.0  # m/s^2 per unit collective stick (up is -z)
    x_trim = np.zeros(12)
    x_trim[6] = math.radians(4.0)  # a roll trim as the tail's side force needs
    return pl.HoverModel(A, B, names, x_trim, np.array([0.02, 0.0, 0.4, 0.05]), source="oracle")


def test_lqr_matches_continuous_double_integrator_limit():
    # Pure double integrator x'' = u per axis: discrete LQR with small dt approaches
    # the continuous gains K = [sqrt(q/r), sqrt(2 sqrt(q/r))] (r = 1).
    names = pl.POS + pl.VEL + pl.EUL
    A = np.zeros((9, 9))
    A[0:3, 3:6] = np.eye(3)
    B = np.zeros((9, 4))
    B[3, 0] = B[4, 1] = B[5, 2] = 1.0
    A[6:9, 6:9] = -np.eye(3)
    B[8, 3] = 1.0
    model = pl.HoverModel(A, B, names, np.zeros(9), np.zeros(4), source="double integrator")
    w = pl.Weights(pos_m=1.0, vel_m_s=1e6, int_pos_m_s=1e6, int_yaw_rad_s=1e6, stick=(1.0, 1.0, 1.0, 1.0))
    d = pl.design(model, w, dt_s=0.001, delay_frames=0)
    k_pos, k_vel = d.K[0, 0], d.K[0, 3]
    assert_allclose(k_pos, 1.0, rtol=0.01)
    assert_allclose(k_vel, math.sqrt(2.0), rtol=0.01)


def test_design_is_stable_and_reports():
    d = pl.design(oracle_model())
    assert np.max(np.abs(d.closed_loop_poles)) < 1.0
    assert np.max(np.abs(d.estimator_poles)) < 1.0
    s = d.summary()
    assert s["n_states"] == 12 and s["delay_frames"] == 1
    assert 0.1 < s["slowest_closed_loop_time_constant_s"] < 20.0


def test_unstabilisable_model_rejected():
    m = oracle_model()
    B = m.B.copy()
    B[9, 0] = 0.0  # roll stick does nothing: y axis cannot be held
    A = m.A.copy()
    A[9, 9] = +1.0  # and the roll rate diverges by itself
    with pytest.raises(pl.HeliSitlError):
        pl.design(pl.HoverModel(A, B, m.state_names, m.x_trim, m.u_trim))


def _fly(model, pilot, seconds, rng, disturb=None, delay=1):
    """Fly the exact discrete plant with tracker noise; returns arrays of truth."""
    d = pilot.d
    x = model.x_trim.copy()  # on the ground at trim attitude... a linear plant has no ground
    x[pl.POS.index("pos_I_m[2]")] = 0.0
    u_queue = [model.u_trim.copy()] * delay
    log = []
    for k in range(int(seconds / d.dt_s)):
        t = k * d.dt_s
        pos = x[0:3] + rng.normal(0, 0.0127, 3)
        eul = x[6:9] + rng.normal(0, math.radians(2.0), 3)
        s = pilot.step(t, pos, eul)
        u = np.array([s["roll"], s["pitch"], s["collective"], s["yaw"]])
        u_queue.append(u)
        u_act = u_queue.pop(0)
        w = np.zeros(12) if disturb is None else disturb(t)
        x = model.x_trim + d.Ad @ (x - model.x_trim) + d.Bd @ (u_act - model.u_trim) + w
        log.append(np.concatenate([[t], x]))
    return np.array(log)


def test_pilot_holds_hover_set_point_on_oracle():
    model = oracle_model()
    pilot = pl.VirtualPilot(pl.design(model))
    rng = np.random.default_rng(0)
    # A linear plant has no ground: start "in the air" by taking off immediately.
    pilot.takeoff(1.0)
    log = _fly(model, pilot, 25.0, rng)
    hold = log[log[:, 0] > 10.0]
    err = hold[:, 1:4] - np.array([0.0, 0.0, -1.0])
    assert np.max(np.linalg.norm(err, axis=1)) < 0.1
    tilt = np.degrees(np.abs(hold[:, 7:9] - model.x_trim[6:8]))
    assert np.max(tilt) < 3.0
    assert pilot.phase == "hold"


def test_pilot_rejects_constant_disturbance_with_integral_action():
    model = oracle_model()
    pilot = pl.VirtualPilot(pl.design(model))
    rng = np.random.default_rng(1)
    pilot.takeoff(1.0)
    push = np.zeros(12)
    push[4] = 0.5 * 0.02  # 0.5 m/s^2 eastward gust from t = 10 s on
    log = _fly(model, pilot, 40.0, rng, disturb=lambda t: push if t > 10.0 else np.zeros(12))
    late = log[log[:, 0] > 32.0]
    assert np.max(np.abs(late[:, 2])) < 0.1  # east error back near zero


def test_goto_follows_ramp_and_estimate_is_consistent():
    model = oracle_model()
    pilot = pl.VirtualPilot(pl.design(model), pl.FlightPlan(speed_m_s=0.5))
    rng = np.random.default_rng(2)
    pilot.takeoff(1.0)
    log = _fly(model, pilot, 8.0, rng)
    pilot.goto(2.0, -1.0, -1.5)
    t0 = log[-1, 0]
    d = pilot.d
    x = log[-1, 1:]
    for k in range(int(15.0 / d.dt_s)):
        t = t0 + (k + 1) * d.dt_s
        s = pilot.step(t, x[0:3] + rng.normal(0, 0.0127, 3), x[6:9] + rng.normal(0, 0.035, 3))
        u = np.array([s["roll"], s["pitch"], s["collective"], s["yaw"]])
        x = model.x_trim + d.Ad @ (x - model.x_trim) + d.Bd @ (u - model.u_trim)
    assert_allclose(pilot.setpoint_ned, [2.0, -1.0, -1.5])
    assert np.linalg.norm(x[0:3] - [2.0, -1.0, -1.5]) < 0.15
    est = pilot.estimate()
    assert np.linalg.norm(est["pos_ned_m"] - x[0:3]) < 0.05
    assert np.linalg.norm(est["vel_ned_m_s"] - x[3:6]) < 0.2
