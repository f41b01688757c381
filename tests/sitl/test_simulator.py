"""Behaviour of the nonlinear model: Fig. 6, blade vs averaged, rigid-body oracle,
ground contact, stands and determinism (issue 2, tests 3-8)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from sitl import layout as L
from sitl.dynamics import derivative
from sitl.errors import ParamError
from sitl.params import kernel_vector, load_params
from sitl.rigid_body import omega_B_from_euler_rates, rotation_IB
from sitl.simulator import Simulator
from sitl.trim import trim_hover


def start_on_stand(params, stand, fidelity="averaged", seed=0):
    tr = trim_hover(params, stand)
    sim = Simulator(params, fidelity=fidelity, stand=stand, seed=seed)
    state = tr.state.copy()
    if stand in ("roll", "pitch", "yaw"):
        state[L.X_POS + 2] = -1.5
    sim.reset(state=state)
    sim.set_commands(tr.commands)
    sim.armed = True
    return sim, tr


# ---- test 3: Fig. 6 -----------------------------------------------------------

def roll_pulse_response(params, pulse_Nm=0.5, pulse_s=0.1, total_s=3.0):
    sim, _ = start_on_stand(params, "roll")
    t, rate, angle = [], [], []
    dt = 0.005
    for k in range(int(total_s / dt)):
        sim.set_disturbance(moment_B_Nm=(pulse_Nm if k * dt < pulse_s else 0.0, 0, 0))
        sim.step(dt)
        tr = sim.truth()
        t.append(sim.time_s)
        rate.append(tr.omega_B_rad_s[0])
        angle.append(tr.euler_rad[0])
    return np.array(t), np.array(rate), np.array(angle)


def settle_time(t, y, frac):
    peak = np.max(np.abs(y))
    above = np.nonzero(np.abs(y) >= frac * peak)[0]
    return t[above[-1]]


@pytest.mark.parametrize("model", ["quasi_steady", "first_harmonic"])
def test_fig6_flybar_damps_a_roll_disturbance(model):
    p = load_params().with_values({"effects.flybar.model": model})
    t, rate, angle = roll_pulse_response(p)
    t0, rate0, angle0 = roll_pulse_response(p.with_values({"effects.flybar.enabled": False}))
    i_peak = np.argmax(np.abs(rate))
    below = np.nonzero(np.abs(rate[i_peak:]) < 0.05 * np.abs(rate[i_peak]))[0]
    assert below.size and t[i_peak + below[0]] - t[i_peak] < 0.6
    assert np.max(np.abs(angle0)) >= 2 * np.max(np.abs(angle))
    # decay: time for the rate to fall to 5 % of its peak
    assert settle_time(t0, rate0, 0.05) - 0.1 >= 2 * (settle_time(t, rate, 0.05) - 0.1)


# ---- test 4: blade vs averaged --------------------------------------------------

def roll_doublet(params, fidelity, amp_m=0.002):
    sim, tr = start_on_stand(params, "roll", fidelity)
    out = []
    for k in range(150):
        c = tr.commands.copy()
        t = k * 0.02
        if 0.2 <= t < 1.2:
            c[0] += amp_m
        elif 1.2 <= t < 2.2:
            c[0] -= amp_m
        sim.set_commands(c)
        sim.step(0.02)
        out.append(sim.truth().euler_rad[0])
    return np.array(out)


def test_blade_matches_first_harmonic_on_a_roll_doublet():
    p = load_params().with_values({"effects.flybar.model": "first_harmonic"})
    blade = roll_doublet(p, "blade")
    fh = roll_doublet(p, "averaged")
    amp = np.max(np.abs(blade))
    assert amp > 0.05
    assert np.sqrt(np.mean((fh - blade) ** 2)) <= 0.10 * amp


def test_blade_moment_has_2_per_rev_ripple_with_the_averaged_mean():
    p = load_params().with_values({"effects.flybar.model": "first_harmonic"})
    kp = kernel_vector(p)
    tr = trim_hover(p, "roll")
    x = tr.state.copy()
    u = tr.commands.copy()
    u[0] += 0.002  # a cyclic input
    omega = 1190 * 2 * math.pi / 60
    xis = np.linspace(0, 2 * math.pi, 256, endpoint=False)
    m_phi = []
    for xi in xis:
        x[L.X_XI] = xi
        m_phi.append(derivative(x, u, kp, L.FID_BLADE, L.STAND_ROLL, 1)[1][L.A_MPHI])
    m_phi = np.array(m_phi)
    spec = np.abs(np.fft.rfft(m_phi)) / len(xis)
    mean = spec[0]
    avg = derivative(x, u, kp, L.FID_AVERAGED, L.STAND_ROLL, 1)[1][L.A_MPHI]
    assert mean == pytest.approx(abs(avg), rel=0.02)
    assert 2 * spec[2] > 0.5 * mean          # 2/rev amplitude comparable to the mean
    assert spec[1] < 1e-6 * mean and spec[3] < 1e-6 * mean
    assert omega > 0


# ---- test 5: rigid-body oracle --------------------------------------------------

def test_torque_free_rigid_body_conserves_momentum_and_energy():
    I = np.array([0.137, 0.221, 0.15])  # noqa: E741 - the inertia, named as in the equations; triangle inequality holds
    p = load_params().with_values({
        "body.I_xx_kg_m2": I[0], "body.I_yy_kg_m2": I[1], "body.I_zz_kg_m2": I[2],
        "body.g_m_s2": 0.0, "effects.fuselage_drag.enabled": False,
    })
    sim = Simulator(p)
    x = np.zeros(L.N_STATE)
    x[L.X_POS + 2] = -50.0
    x[L.X_EUL:L.X_EUL + 3] = [0.1, -0.2, 0.3]
    w0 = np.array([0.4, -0.3, 1.2])
    x[L.X_OMG:L.X_OMG + 3] = w0
    sim.reset(state=x)
    sim.armed = False  # rotor stopped: no aerodynamic forces or moments

    def H_I(s):
        R = rotation_IB(*s[L.X_EUL:L.X_EUL + 3])
        return R @ (I * s[L.X_OMG:L.X_OMG + 3])

    def energy(s):
        w = s[L.X_OMG:L.X_OMG + 3]
        return 0.5 * np.sum(I * w * w)

    H0, E0 = H_I(sim.state), energy(sim.state)
    for k in range(500):
        sim.step(0.02)
        s = sim.state
        R = rotation_IB(*s[L.X_EUL:L.X_EUL + 3])
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        # eq. (1) applied to the numerical Euler-angle rate agrees with eq. (5)'s omega_B
        if k % 50 == 0:
            sim2 = Simulator(p)
            sim2.reset(state=s)
            e_a = s[L.X_EUL:L.X_EUL + 3]
            sim2.step(0.005)
            e_b = sim2.state[L.X_EUL:L.X_EUL + 3]
            w_num = omega_B_from_euler_rates(e_a[0], e_a[1], (e_b - e_a) / 0.005)
            np.testing.assert_allclose(w_num, s[L.X_OMG:L.X_OMG + 3], atol=2e-2)
    s = sim.state
    assert np.linalg.norm(H_I(s) - H0) / np.linalg.norm(H0) < 1e-6
    assert abs(energy(s) - E0) / E0 < 1e-6
    # independent oracle: quaternion integration with scipy
    def f(t, y):
        q, w = y[:4], y[4:]
        wx, wy, wz = w
        qw, qx, qy, qz = q
        qdot = 0.5 * np.array([-qx * wx - qy * wy - qz * wz, qw * wx + qy * wz - qz * wy,
                               qw * wy - qx * wz + qz * wx, qw * wz + qx * wy - qy * wx])
        wdot = (-np.cross(w, I * w)) / I
        return np.concatenate([qdot, wdot])
    q0 = Rotation.from_euler("ZYX", [0.3, -0.2, 0.1]).as_quat()  # x, y, z, w
    y0 = np.concatenate([[q0[3], q0[0], q0[1], q0[2]], w0])
    sol = solve_ivp(f, (0, 10), y0, rtol=1e-11, atol=1e-12)
    qe = sol.y[:4, -1]
    R_ref = Rotation.from_quat([qe[1], qe[2], qe[3], qe[0]]).as_matrix()
    np.testing.assert_allclose(rotation_IB(*s[L.X_EUL:L.X_EUL + 3]), R_ref, atol=1e-6)
    np.testing.assert_allclose(s[L.X_OMG:L.X_OMG + 3], sol.y[4:, -1], atol=1e-6)


# ---- test 6: ground ---------------------------------------------------------------

def test_rests_on_the_ground_at_low_collective():
    sim = Simulator()
    sim.armed = True
    sim.set_sticks(collective=0.2)
    x0 = sim.state
    for _ in range(60):
        ev = sim.step(1.0)
        assert not [e for e in ev if e.kind == "liftoff"]
    assert sim.landed
    np.testing.assert_array_equal(sim.state[:12], x0[:12])


def test_lifts_off_above_hover_collective_and_lands_softly():
    sim = Simulator()
    sim.armed = True
    sim.set_sticks(collective=0.55)
    kinds = [e.kind for e in sim.step(2.0)]
    assert "liftoff" in kinds and not sim.landed
    assert sim.truth().height_m > 0.1


def test_hard_landing_is_reported_not_nan():
    sim = Simulator()
    x = sim.state
    x[L.X_POS + 2] = -8.0
    sim.reset(state=x)
    sim.armed = False
    events = sim.step(3.0)
    assert [e.kind for e in events] == ["hard_landing"]
    assert np.all(np.isfinite(sim.state)) and sim.landed
    assert sim.truth().height_m == pytest.approx(0.0, abs=1e-12)


def test_blowup_is_caught_and_the_vehicle_reset():
    sim = Simulator()
    x = sim.state
    x[L.X_POS + 2] = -20.0
    x[L.X_OMG:L.X_OMG + 3] = [0.0, 40.0, 0.0]  # tumbles through the Euler singularity
    sim.reset(state=x)
    events = sim.step(1.0)
    assert events and events[-1].kind == "blowup"
    assert np.all(np.isfinite(sim.state)) and sim.landed


# ---- test 7: stands -------------------------------------------------------------------

DOF = {"roll": [L.X_EUL, L.X_OMG], "pitch": [L.X_EUL + 1, L.X_OMG + 1], "yaw": [L.X_EUL + 2, L.X_OMG + 2],
       "heave": [L.X_POS + 2, L.X_VEL + 2]}


@pytest.mark.parametrize("stand", ["roll", "pitch", "yaw", "heave"])
def test_stand_moves_only_its_degree_of_freedom(stand):
    sim, tr = start_on_stand(load_params(), stand)
    x0 = sim.state
    rng = np.random.default_rng(3)
    for _ in range(100):
        c = tr.commands + rng.normal(0, 1, 4) * np.array([0.002, 0.002, 0.5, 3.0])
        sim.set_commands(c)
        sim.step(0.02)
    x = sim.state
    body = list(range(12))
    moved = [i for i in body if abs(x[i] - x0[i]) > 1e-12]
    assert moved and set(moved) <= set(DOF[stand])


# ---- test 8: determinism ---------------------------------------------------------------

def run_measured(seed):
    sim, tr = start_on_stand(load_params(), "free", seed=seed)
    out, truth = [], []
    for k in range(200):
        sim.set_commands(tr.commands + np.array([0.0005 * math.sin(k / 10), 0, 0, 0]))
        sim.step(0.02)
        m = sim.measure()
        out.append(np.concatenate([m.pos_I_m, m.euler_rad]))
        truth.append(sim.state)
    return np.array(out), np.array(truth)


def test_same_seed_is_bit_identical_other_seed_changes_only_noise():
    a, ta = run_measured(7)
    b, tb = run_measured(7)
    c, tc = run_measured(8)
    assert np.array_equal(a, b) and np.array_equal(ta, tb)
    assert np.array_equal(ta, tc)
    assert not np.array_equal(a, c)
    noise = a - np.concatenate([ta[:, :3], ta[:, 6:9]], axis=1)
    noise[:, 5] = (noise[:, 5] + np.pi) % (2 * np.pi) - np.pi
    assert np.std(noise[:, :3]) == pytest.approx(0.0127, rel=0.15)
    assert np.degrees(np.std(noise[:, 3:])) == pytest.approx(2.0, rel=0.15)


def test_set_param_changes_the_running_model_and_tracker():
    sim, tr = start_on_stand(load_params(), "yaw")
    sim.set_param("sensors.attitude_noise_deg", 0.0)
    sim.set_param("sensors.position_noise_m", 0.0)
    m = sim.measure()
    np.testing.assert_array_equal(m.euler_rad[:2], sim.state[L.X_EUL:L.X_EUL + 2])
    with pytest.raises(ParamError, match="body.I_zz_kg_m2"):
        sim.set_param("body.I_zz_kg_m2", -1.0)
    assert sim.params["body.I_zz_kg_m2"] == 0.0323
    # a yaw-moment disturbance spins the yaw stand twice as fast with half the gyro gain
    def final_rate(sim_):
        sim_.set_disturbance(moment_B_Nm=(0, 0, 0.1))
        sim_.step(3.0)
        return sim_.state[L.X_OMG + 2]
    r_full = final_rate(sim)
    sim2, _ = start_on_stand(load_params(), "yaw")
    sim2.set_param("effects.tail_gyro.K_g_Nms_per_rad", 0.2)
    assert final_rate(sim2) == pytest.approx(2 * r_full, rel=0.01)


def test_imu_noise_has_its_rms_and_its_own_stream():
    """The IMU reads truth + white noise of the configured RMS, and reading it does not change the
    tracker's noise sequence (the IMU draws from a generator of its own)."""
    def run(read_imu, seed=3):
        sim, _ = start_on_stand(load_params(), "roll", seed=seed)
        trk, acc_err, gyr_err = [], [], []
        for _ in range(400):
            sim.step(0.02)
            m = sim.measure()
            trk.append(np.concatenate([m.pos_I_m, m.euler_rad]))
            if read_imu:
                t = sim.truth()
                r = sim.measure_imu(t)
                acc_err.append(r.accel_B_m_s2 - t.accel_B_m_s2)
                gyr_err.append(r.omega_B_rad_s - t.omega_B_rad_s)
        return np.array(trk), np.array(acc_err), np.array(gyr_err)

    trk_with, acc_err, gyr_err = run(True)
    trk_without, _, _ = run(False)
    assert np.array_equal(trk_with, trk_without)
    p = load_params()
    # 1200 draws per sensor: the sample RMS is within ~6 % of the true one at 3 sigma
    assert np.sqrt(np.mean(acc_err**2)) == pytest.approx(p["sensors.accel_noise_m_s2"], rel=0.07)
    assert np.sqrt(np.mean(gyr_err**2)) == pytest.approx(p["sensors.gyro_noise_rad_s"], rel=0.07)
    assert abs(np.mean(acc_err)) < 4 * p["sensors.accel_noise_m_s2"] / np.sqrt(acc_err.size)
    # the same seed repeats the IMU noise; another seed does not
    _, acc_again, _ = run(True)
    _, acc_other, _ = run(True, seed=4)
    assert np.array_equal(acc_err, acc_again) and not np.array_equal(acc_err, acc_other)


def test_imu_noise_is_a_running_parameter():
    sim, _ = start_on_stand(load_params(), "heave")
    sim.set_param("sensors.accel_noise_m_s2", 0.0)
    sim.set_param("sensors.gyro_noise_rad_s", 0.0)
    sim.step(0.1)
    t = sim.truth()
    r = sim.measure_imu(t)
    np.testing.assert_array_equal(r.accel_B_m_s2, t.accel_B_m_s2)
    np.testing.assert_array_equal(r.omega_B_rad_s, t.omega_B_rad_s)
    with pytest.raises(ParamError, match="sensors.accel_noise_m_s2"):
        sim.set_param("sensors.accel_noise_m_s2", -0.1)
