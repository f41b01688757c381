"""The effects of issue 13 item 3: rotor_speed, wind, servo_dynamics, sensor_bias, vibration.

Each is off by default; each is checked against a hand calculation or a closed form.
"""

import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.signal import welch

from mavlink_bridge.params import ParamTable
from sitl import layout as L
from sitl.cli import effects_table
from sitl.dynamics import derivative
from sitl.governor import governor_equilibrium, setpoint_for_hover_speed
from sitl.params import SCHEMA, derived, kernel_vector, load_params
from sitl.sensors import wrap_pi
from sitl.simulator import STAND_MOUNT_HEIGHT_M, Simulator
from sitl.trim import trim_hover
from sitl.wind import DrydenTurbulence

NEW = ("rotor_speed", "wind", "servo_dynamics", "sensor_bias", "vibration")


def on_stand(params, stand="roll", fidelity="averaged", seed=0):
    tr = trim_hover(params, stand)
    sim = Simulator(params, fidelity=fidelity, stand=stand, seed=seed)
    x = tr.state.copy()
    if stand in ("roll", "pitch", "yaw"):
        x[L.X_POS + 2] = -STAND_MOUNT_HEIGHT_M
    sim.reset(state=x)
    sim.set_commands(tr.commands)
    sim.armed = True
    return sim, tr


# ---- listing, defaults, MAVLink ------------------------------------------------------

def test_new_effects_are_off_listed_and_switchable_over_mavlink():
    p = load_params()
    rows = {r["name"]: r for r in effects_table(p)}
    sim = Simulator()
    table = ParamTable(sim, lambda name, value: None)
    rev = {v: k for k, v in p.mavlink_names().items()}
    for name in NEW:
        assert name in rows and rows[name]["enabled"] is False and rows[name]["parameters"]
        flag = rev[f"effects.{name}.enabled"]
        assert len(flag) <= 16 and table.get(flag) == 0.0
        assert table.set(flag, 1.0) is None and sim.params.effect_enabled(name)
        for dotted in rows[name]["parameters"]:
            spec = next(s for s in SCHEMA if s.name == dotted)
            assert len(spec.mav) <= 16 and spec.lo is not None and spec.hi is not None
            assert p.source(dotted)
    # a parameter reaches the kernel; an out-of-range value is refused and changes nothing
    kp0 = sim._kp.copy()
    assert table.set("RS_GOV_GAIN", 0.6) is None
    assert sim._kp[L.P_K_GOV_NMS_PER_RAD] == 0.6 and kp0[L.P_K_GOV_NMS_PER_RAD] == 0.3
    assert table.set("SD_DAMPING", 99.0) is not None and sim.params["effects.servo_dynamics.damping_ratio"] == 0.7


# ---- rotor_speed ----------------------------------------------------------------------

def test_governor_response_is_the_closed_form_of_the_linear_loop():
    """No load (zero collective), below the torque limit and before the first crossing of the set
    speed (where the demand would turn negative, and the motor does not brake): the loop is linear,
    [Omega - Omega_set, Q_m]' = [[0, 1/I_R], [-K/tau, -1/tau]] [...], solved by expm."""
    p = load_params().with_values({"effects.rotor_speed.enabled": True, "sticks.collective_min_deg": 0.0})
    sim, _ = on_stand(p, "yaw")
    c = sim.commands()
    sim.set_commands([0.0, 0.0, 0.0, c["delta_psi_deg"]])
    x = sim.state
    Om_set = p["effects.rotor_speed.setpoint_rpm"] * 2 * math.pi / 60
    x[L.X_OMR], x[L.X_QM] = Om_set - 2.0, 0.0
    sim.reset(state=x)
    sim.armed = True
    I_R, K, tau = 0.015, 0.3, 0.05
    A = np.array([[0.0, 1.0 / I_R], [-K / tau, -1.0 / tau]])
    for t in (0.02, 0.04, 0.06, 0.08, 0.1):
        sim.step(t - sim.time_s)
        ref = expm(A * t) @ np.array([-2.0, 0.0])
        assert ref[0] < 0.0
        assert sim.state[L.X_OMR] - Om_set == pytest.approx(ref[0], abs=2e-6)
        assert sim.state[L.X_QM] == pytest.approx(ref[1], abs=1e-6)
    # by hand: omega_n = sqrt(K / (I_R tau)) = 20 rad/s, zeta = I_R / (2 sqrt(I_R tau K)) = 0.5
    lam = np.linalg.eigvals(A)
    assert np.allclose(sorted(lam.imag), [-math.sqrt(300), math.sqrt(300)]) and np.allclose(lam.real, -10.0)


def test_governor_droop_is_the_torque_balance_and_hover_is_at_1190_rpm():
    p = load_params().with_values({"effects.rotor_speed.enabled": True})
    sim, tr = on_stand(p, "yaw")
    d_o = tr.commands[2]
    x = sim.state
    x[L.X_OMR] = p["effects.rotor_speed.setpoint_rpm"] * 2 * math.pi / 60   # start undrooped
    x[L.X_QM] = 0.0
    sim.reset(state=x)
    sim.armed = True
    sim.set_commands(tr.commands)
    sim.step(3.0)
    # hand calculation: K (Omega_set - Omega) = K_m d_o (Omega / Omega_0)^2, positive root
    Om0 = 1190 * 2 * math.pi / 60
    Om_set = 1217.6 * 2 * math.pi / 60
    a = 0.178 * d_o / Om0**2
    Om = (-0.3 + math.sqrt(0.09 + 4 * a * 0.3 * Om_set)) / (2 * a)
    assert sim.state[L.X_OMR] == pytest.approx(Om, abs=1e-7)
    assert sim.state[L.X_QM] == pytest.approx(0.178 * d_o * (Om / Om0) ** 2, abs=1e-7)
    assert Om * 60 / (2 * math.pi) == pytest.approx(1190.0, abs=0.2)
    # the trim with the effect on starts there
    np.testing.assert_allclose(tr.state[L.X_OMR], Om, atol=1e-9)


def test_the_set_speed_for_a_hover_speed_inverts_the_torque_balance():
    """setpoint_for_hover_speed against the forward solve (governor_equilibrium, the quadratic's root), and by
    hand for the file: 1190 rpm + 0.178 x 4.88 N m / 0.3 N m s/rad = 1190 + 27.7 rpm."""
    Om0 = 1190 * 2 * math.pi / 60
    for Om_h, d_o, K in ((Om0, 4.88, 0.3), (0.97 * Om0, 6.5, 0.1), (1.02 * Om0, 3.0, 2.0)):
        Om_set = setpoint_for_hover_speed(Om_h, d_o, Om0, K, 0.178)
        Om, Q = governor_equilibrium(d_o, Om0, Om_set, K, 10.0, 0.178)
        assert Om == pytest.approx(Om_h, rel=1e-12)
        assert Q == pytest.approx(K * (Om_set - Om_h), rel=1e-9)
    rpm = setpoint_for_hover_speed(Om0, 4.88, Om0, 0.3, 0.178) * 60 / (2 * math.pi)
    assert rpm == pytest.approx(1190 + 0.178 * 4.88 / 0.3 * 60 / (2 * math.pi), rel=1e-12)
    assert rpm == pytest.approx(1217.65, abs=0.01)


def test_torque_limit_caps_the_motor_and_the_rotor_slows_to_the_load_balance():
    p = load_params().with_values({"effects.rotor_speed.enabled": True, "effects.rotor_speed.torque_max_Nm": 0.5})
    sim, tr = on_stand(p, "yaw")
    d_o = tr.commands[2]            # load 0.178 d_o = 0.87 N m at Omega_0 > 0.5 N m
    Om0 = derived(p)["Omega_rad_s"]
    x = sim.state
    x[L.X_OMR], x[L.X_QM] = Om0, 0.5
    sim.reset(state=x)
    sim.armed = True
    sim.set_commands(tr.commands)
    xd, _ = derivative(sim.state, tr.commands, sim._kp, L.FID_AVERAGED, L.STAND_YAW, 1)
    assert xd[L.X_OMR] == pytest.approx((0.5 - 0.178 * d_o) / 0.015, rel=1e-12)   # I_R Omega' = Q_max - Q_load
    qmax = 0.0
    for _ in range(100):             # 40 s: near the balance the time constant is I_R / (2 a Omega) = 2.5 s
        sim.step(0.4)
        qmax = max(qmax, sim.state[L.X_QM])
    assert qmax <= 0.5 + 1e-12
    assert sim.state[L.X_OMR] == pytest.approx(Om0 * math.sqrt(0.5 / (0.178 * d_o)), rel=1e-6)


def test_thrust_moments_and_tail_follow_omega_squared():
    p = load_params().with_values({"effects.rotor_speed.enabled": True, "effects.flybar.enabled": False,
                                   "effects.ground_effect.enabled": False})
    tr = trim_hover(p, "roll")
    kp = kernel_vector(p)
    Om0 = derived(p)["Omega_rad_s"]
    u = tr.commands + np.array([0.002, 0.0, 0.0, 0.0])
    out = {}
    for s in (1.0, 0.9):
        x = tr.state.copy()
        x[L.X_OMR] = s * Om0
        out[s] = derivative(x, u, kp, L.FID_AVERAGED, L.STAND_ROLL, 1)[1]
    assert out[0.9][L.A_MPHI] == pytest.approx(0.81 * out[1.0][L.A_MPHI], rel=1e-12)   # eq. (21) ~ Omega^2
    assert out[0.9][L.A_TT] == pytest.approx(0.81 * out[1.0][L.A_TT], rel=1e-12)       # eq. (24), geared tail
    # eq. (20) by hand at 0.9 Omega_0 with the kernel's induced velocity (hover, no climb)
    T, v_i, Om = out[0.9][L.A_T], out[0.9][L.A_VI], 0.9 * Om0
    lam = v_i / (0.508 * Om)
    T_hand = (2 / 2 * 6 * 0.044 * 1.2 * math.pi * 0.508**3 * Om**2
              * (0.97**3 / 3 * tr.state[L.X_TH0] - 0.97**2 / 2 * lam))
    assert T == pytest.approx(T_hand, rel=1e-9)
    assert T < 0.85 * out[1.0][L.A_T]


# ---- wind -------------------------------------------------------------------------------

def test_steady_wind_acts_as_the_opposite_ground_speed():
    """Galilean check: hovering in a wind W gives the accelerations of flying at -W in still air."""
    W = np.array([3.0, -1.5, 0.4])
    still = load_params()
    windy = still.with_values({"effects.wind.enabled": True, "effects.wind.north_m_s": W[0],
                               "effects.wind.east_m_s": W[1], "effects.wind.down_m_s": W[2]})
    tr = trim_hover(still)
    x = tr.state.copy()
    x[L.X_OMG:L.X_OMG + 3] = [0.1, -0.05, 0.2]
    a, _ = derivative(x, tr.commands, kernel_vector(windy), L.FID_AVERAGED, L.STAND_FREE, 1)
    x2 = x.copy()
    x2[L.X_VEL:L.X_VEL + 3] = -W
    b, _ = derivative(x2, tr.commands, kernel_vector(still), L.FID_AVERAGED, L.STAND_FREE, 1)
    np.testing.assert_allclose(a[L.X_VEL:L.X_OMG + 3], b[L.X_VEL:L.X_OMG + 3], rtol=0, atol=1e-12)
    assert np.max(np.abs(a[L.X_VEL:L.X_VEL + 3] - derivative(x, tr.commands, kernel_vector(still), 0, 0, 1)[0][
        L.X_VEL:L.X_VEL + 3])) > 0.05
    # the gust input adds to the steady wind
    dist = np.zeros(L.N_DIST)
    dist[6:9] = [0.5, 0.0, 0.0]
    c, _ = derivative(x, tr.commands, kernel_vector(windy), 0, 0, 1, dist)
    x3 = x.copy()
    x3[L.X_VEL:L.X_VEL + 3] = -(W + dist[6:9])
    e, _ = derivative(x3, tr.commands, kernel_vector(still), 0, 0, 1)
    np.testing.assert_allclose(c[L.X_VEL:L.X_OMG + 3], e[L.X_VEL:L.X_OMG + 3], rtol=0, atol=1e-12)


def _dryden_psd_one_sided_hz(f_hz, sigma, L_m, V, second_order):
    """MIL-F-8785C forms, one-sided per Hz (2 pi times the per-rad/s form)."""
    x = L_m * 2 * np.pi * np.abs(f_hz) / V
    if not second_order:
        return 2 * np.pi * sigma**2 * 2 * L_m / (np.pi * V) / (1 + x**2)
    return 2 * np.pi * sigma**2 * L_m / (np.pi * V) * (1 + 3 * x**2) / (1 + x**2) ** 2


def test_dryden_psd_matches_the_mil_f_8785c_forms():
    """A long seeded record: Welch segment averages over frequency bands against the analytic PSD
    (folded at the 50 Hz sampling rate), within 4 standard errors of the segment mean."""
    sig, Ls, V, dt = (1.0, 0.8, 0.5), (6.0, 5.0, 3.0), 10.0, 0.02
    gen = DrydenTurbulence(sig, Ls, V, dt, 0.0, np.random.default_rng(42))
    n_seg, nper = 64, 1024
    rec = np.array([gen.step() for _ in range(n_seg * nper)])      # NED; heading 0: u north, v east, w down
    fs = 1 / dt
    k = np.arange(-400, 401)
    for i in range(3):
        segs = rec[:, i].reshape(n_seg, nper)
        f, P = welch(segs, fs=fs, window="hann", nperseg=nper, noverlap=0, axis=-1, detrend=False)
        for f1, f2 in ((0.1, 0.6), (0.6, 2.0), (2.0, 6.0), (6.0, 15.0)):     # >= 10 bins each
            band = (f >= f1) & (f < f2)
            per_seg = P[:, band].mean(axis=1)
            ref = np.mean([_dryden_psd_one_sided_hz(fb + k * fs, sig[i], Ls[i], V, i > 0).sum() for fb in f[band]])
            # standard error from the segments' relative spread, scaled by the reference (the sample's own
            # std shrinks with a low sample mean for these skewed, chi-square-like band averages)
            se = ref * np.std(per_seg / per_seg.mean(), ddof=1) / math.sqrt(n_seg)
            assert abs(per_seg.mean() - ref) < 4 * se, (i, f1, per_seg.mean(), ref, se)
            assert se < 0.1 * ref       # the bound is tight enough to mean something
        assert np.var(rec[:, i]) == pytest.approx(sig[i] ** 2, rel=0.1)


def test_wind_gusts_are_seeded_on_their_own_stream_and_reach_the_kernel():
    p = load_params().with_values({"effects.wind.enabled": True})

    def fly(params, seed, read_sensors=True):
        sim, _ = on_stand(params, "free", seed=seed)
        out = []
        for _ in range(50):
            sim.step(0.02)
            if read_sensors:
                sim.measure()
                sim.measure_imu()
            out.append(np.concatenate([sim.state, sim._dist]))
        return np.array(out)

    a, b, c = fly(p, 1), fly(p, 1, read_sensors=False), fly(p, 2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    calm = fly(p.with_values({"effects.wind.sigma_u_m_s": 0.0, "effects.wind.sigma_v_m_s": 0.0,
                              "effects.wind.sigma_w_m_s": 0.0}), 1)
    assert np.all(calm[:, L.N_STATE + 6:] == 0.0)
    assert np.max(np.abs(a[:, L.X_VEL:L.X_VEL + 3] - calm[:, L.X_VEL:L.X_VEL + 3])) > 1e-3   # the gusts push it


# ---- servo_dynamics ----------------------------------------------------------------------

def test_servo_rate_limit_gives_the_slope():
    p = load_params().with_values({"effects.servo_dynamics.enabled": True,
                                   "effects.servo_dynamics.collective_bandwidth_hz": 20.0})
    sim, tr = on_stand(p, "roll")
    sim.set_commands(tr.commands + np.array([0.0, 0.0, 7.0, 0.0]))
    pos = []
    for _ in range(8):
        sim.step(0.01)
        pos.append(sim.state[L.X_SPOS + 2])
    # saturated from ~2 ms (v reaches R at omega_n^2 * 7 deg) until 2 zeta R / omega_n = 1.1 deg before the end
    slopes = np.diff(pos) / 0.01
    np.testing.assert_allclose(slopes[:5], 100.0, rtol=1e-9)      # 100 deg/s of blade pitch
    sim.step(0.5)
    assert sim.state[L.X_SPOS + 2] == pytest.approx(tr.commands[2] + 7.0, abs=1e-6)


@pytest.mark.parametrize("zeta", [0.7, 0.4])
def test_servo_bandwidth_is_the_minus_3_db_point(zeta):
    """Small sinusoid (no rate limit) at the bandwidth: gain 1/sqrt(2); at half of it, the
    2nd-order |H| = 1/sqrt((1 - x^2)^2 + (2 zeta x)^2) with x = w/omega_n. Commands held per
    1 ms physics step (zero-order hold sinc(f dt) included)."""
    f_bw = 5.0
    p = load_params().with_values({"effects.servo_dynamics.enabled": True, "sim.dt_averaged_s": 0.001,
                                   "effects.servo_dynamics.damping_ratio": zeta,
                                   "effects.servo_dynamics.cyclic_bandwidth_hz": f_bw})
    k = 1 - 2 * zeta**2
    w_n = 2 * np.pi * f_bw / math.sqrt(k + math.sqrt(k * k + 1))
    for f, gain in ((f_bw, 1 / math.sqrt(2)), (f_bw / 2, None)):
        if gain is None:
            x = 2 * np.pi * f / w_n
            gain = 1 / math.sqrt((1 - x * x) ** 2 + (2 * zeta * x) ** 2)
        sim, tr = on_stand(p, "pitch")
        amp, dt = 1e-4, 0.001
        y, t = [], []
        for i in range(1600):
            sim.set_commands(tr.commands + np.array([amp * math.sin(2 * np.pi * f * (i + 0.5) * dt), 0, 0, 0]))
            sim.step(dt)
            t.append((i + 1) * dt)
            y.append(sim.state[L.X_SPOS])
        t, y = np.array(t[800:]), np.array(y[800:]) - tr.commands[0]
        M = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])
        c = np.linalg.lstsq(M, y, rcond=None)[0]
        assert math.hypot(*c) / amp == pytest.approx(gain * np.sinc(f * dt), rel=2e-4)


# ---- sensor_bias and vibration --------------------------------------------------------------

def test_sensor_bias_is_added_exactly():
    p = load_params()
    pb = p.with_values({"effects.sensor_bias.enabled": True})
    a, _ = on_stand(p, "roll", seed=5)
    b, _ = on_stand(pb, "roll", seed=5)
    bias = np.radians([1.0, -1.0, 2.0])
    off = np.array([0.02, 0.0, -0.05])
    for _ in range(20):
        a.step(0.02)
        b.step(0.02)
        ma, mb = a.measure(), b.measure()
        np.testing.assert_allclose(mb.pos_I_m - ma.pos_I_m, off, rtol=0, atol=1e-15)
        np.testing.assert_allclose(mb.euler_rad - ma.euler_rad, bias, rtol=0, atol=1e-15)
    b.set_param("sensors.attitude_noise_deg", 0.0)
    b.set_param("sensors.position_noise_m", 0.0)
    m = b.measure()
    expect = b.state[L.X_EUL:L.X_EUL + 3] + bias
    expect[2] = wrap_pi(expect[2])
    assert np.array_equal(m.euler_rad, expect)
    assert np.array_equal(m.pos_I_m, b.state[L.X_POS:L.X_POS + 3] + off)


def test_vibration_amplitudes_and_frequencies_by_fft():
    p = load_params().with_values({"effects.vibration.enabled": True, "sensors.accel_noise_m_s2": 0.0,
                                   "sensors.gyro_noise_rad_s": 0.0})
    sim, _ = on_stand(p, "roll")
    dt, n = 0.005, 1600                      # 200 Hz for 8 s: 0.125 Hz resolution
    acc, gyr = [], []
    for _ in range(n):
        sim.step(dt)
        t = sim.truth()
        r = sim.measure_imu(t)
        acc.append(r.accel_B_m_s2 - t.accel_B_m_s2)
        gyr.append(r.omega_B_rad_s - t.omega_B_rad_s)
    acc, gyr = np.array(acc), np.array(gyr)
    f_rev = 1190 / 60                        # 19.83 Hz
    freqs = np.fft.rfftfreq(n, dt)
    for sig, f_expect, amp in ((acc[:, 0], f_rev, 0.5), (acc[:, 1], f_rev, 0.5), (acc[:, 2], 2 * f_rev, 1.0)):
        spec = np.abs(np.fft.rfft(sig * np.hanning(n)))
        f_peak = freqs[np.argmax(spec)]
        assert abs(f_peak - f_expect) <= freqs[1]
        assert 2 * spec.max() / np.hanning(n).sum() == pytest.approx(amp, rel=0.2)   # windowed peak, off-bin
        tt = dt * np.arange(1, n + 1)
        M = np.column_stack([np.cos(2 * np.pi * f_expect * tt), np.sin(2 * np.pi * f_expect * tt)])
        c, res, *_ = np.linalg.lstsq(M, sig, rcond=None)
        assert math.hypot(*c) == pytest.approx(amp, rel=1e-9)                        # exact at the rotor rate
    # gyro: 1/rev 0.02 and 2/rev 0.01 rad/s on p and q, nothing on r
    tt = dt * np.arange(1, n + 1)
    w = 2 * np.pi * f_rev
    M = np.column_stack([np.cos(w * tt), np.sin(w * tt), np.cos(2 * w * tt), np.sin(2 * w * tt)])
    c = np.linalg.lstsq(M, gyr[:, 0], rcond=None)[0]
    assert math.hypot(c[0], c[1]) == pytest.approx(0.02, rel=1e-9)
    assert math.hypot(c[2], c[3]) == pytest.approx(0.01, rel=1e-9)
    assert np.all(gyr[:, 2] == 0.0)


# ---- servo_delay per axis ------------------------------------------------------------------

def _fly_servo(p, dcmd, n=60, dt=0.01, stand="roll", from_rest=False):
    """States after each of n steps of dt from the trim with the commands moved by dcmd (from_rest: from the
    commands the servos rest at after the reset, so that an unmoved servo sits at its command), and the servo
    states before the first step."""
    sim, tr = on_stand(p, stand)
    rest = sim.state[L.X_SERVO:L.X_SERVO + 4].copy()
    sim.set_commands((rest if from_rest else tr.commands) + np.asarray(dcmd, float))
    servo0 = sim.state[L.X_SERVO:L.X_SERVO + 4].copy()
    out = []
    for _ in range(n):
        sim.step(dt)
        out.append(sim.state.copy())
    return np.array(out), tr, servo0


@pytest.mark.parametrize("axes, lagged", [("cyclic", (0, 1)), ("collective", (2,)), ("tail", (3,)),
                                          ("all", (0, 1, 2, 3))])
def test_servo_delay_lags_only_the_servos_of_its_axes(axes, lagged):
    """A step on all four commands: the servos of ``axes`` follow c + (s0 - c) exp(-t/tau) from where they were
    (to the RK4 error), the others are the command at once."""
    tau = 0.05
    p = load_params().with_values({"effects.servo_delay.enabled": True, "effects.servo_delay.tau_s": tau,
                                   "effects.servo_delay.axes": axes})
    step = np.array([1e-4, -1e-4, 0.3, 0.5])
    xs, tr, s0 = _fly_servo(p, step, n=10)
    t = 0.01 * np.arange(1, 11)
    for i in range(4):
        c = tr.commands[i] + step[i]
        want = c + (s0[i] - c) * np.exp(-t / tau) if i in lagged else np.full(t.size, c)
        np.testing.assert_allclose(xs[:, L.X_SERVO + i], want, rtol=1e-6, atol=1e-6 * abs(step[i]))
        if i in lagged:
            assert abs(s0[i] - c) > 0.5 * abs(step[i])    # the servo did have somewhere to go


def test_servo_delay_on_other_axes_is_bit_identical_to_no_delay_and_all_axes_to_one_axis_moved():
    """A cyclic-only lag with the cyclic held is exactly the model without the lag (the collective and tail pass
    through); with only the cyclic moved, the cyclic-only lag is exactly the all-axes lag (the held servos sit
    at their commands, where the lag's derivative is 0)."""
    base = load_params()
    on = {"effects.servo_delay.enabled": True, "effects.servo_delay.tau_s": 0.08}
    cyc = base.with_values({**on, "effects.servo_delay.axes": "cyclic"})
    every = base.with_values({**on, "effects.servo_delay.axes": "all"})
    assert base["effects.servo_delay.axes"] == "all"
    rigid = slice(0, 12)
    fly = dict(n=30, stand="free", from_rest=True)
    a, *_ = _fly_servo(cyc, [0.0, 0.0, 6.0, 3.0], **fly)
    b, *_ = _fly_servo(base, [0.0, 0.0, 6.0, 3.0], **fly)
    assert np.array_equal(a[:, rigid], b[:, rigid])
    c, *_ = _fly_servo(cyc, [2e-3, -1e-3, 0.0, 0.0], **fly)
    d, *_ = _fly_servo(every, [2e-3, -1e-3, 0.0, 0.0], **fly)
    assert np.array_equal(c[:, rigid], d[:, rigid])
    # and the lag does act: on the cyclic (attitude), and the all-axes lag on the collective (height)
    e, *_ = _fly_servo(base, [2e-3, -1e-3, 0.0, 0.0], **fly)
    assert np.max(np.abs(c[:, L.X_EUL] - e[:, L.X_EUL])) > 1e-3
    f, *_ = _fly_servo(every, [0.0, 0.0, 6.0, 3.0], **fly)
    assert np.max(np.abs(f[:, L.X_VEL + 2] - b[:, L.X_VEL + 2])) > 1e-2
    kp = kernel_vector(cyc)
    assert (kp[L.P_SERVO_LAG_CYC], kp[L.P_SERVO_LAG_COLL], kp[L.P_SERVO_LAG_TAIL]) == (1.0, 0.0, 0.0)
