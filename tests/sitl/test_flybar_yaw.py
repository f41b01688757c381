"""The yaw-rate terms of eq. (12) in the averaged flybar models (issue 13, item 4).

Oracles: the exact second row of eq. (17) with omega_F of eq. (12), integrated to its
periodic steady state at constant body rates (scipy, tight tolerances); and the blade
fidelity in free flight, which keeps omega_B3 exactly.
"""

import math

import numpy as np
from scipy.integrate import solve_ivp

from scenarios.maneuvers import doublet, signal_3211
from sitl import layout as L
from sitl.flybar import flap_acceleration_blade, tilt_quasi_steady
from sitl.params import derived, load_params
from sitl.simulator import Simulator
from sitl.trim import trim_hover


def exact_tilt(p_rad_s, q_rad_s, r_rad_s):
    """(beta_c, beta_s): cos xi and sin xi Fourier coefficients of the periodic solution of eq. (17)."""
    par = load_params()
    d = derived(par)
    P1, Om = d["P1_per_s2"], d["Omega_rad_s"]
    args = (P1, par["flybar.alpha1"], par["flybar.alpha2"], par["hub.L5_m"], par["hub.L6_m"], par["hub.L7_m"], Om)
    w = (p_rad_s, q_rad_s, r_rad_s)

    def f(t, y):
        return [y[1], flap_acceleration_blade(y[0], y[1], (Om * t) % (2 * math.pi), w, (0.0, 0.0, 0.0), 0.0, *args)]

    T = 2 * math.pi / Om

    def period_map(y0):
        return solve_ivp(f, (0.0, T), y0, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]

    # periodic orbit by shooting: Newton on y(T) = y(0), Jacobian of the period map by differences
    y = np.zeros(2)
    for _ in range(3):
        F0 = period_map(y) - y
        J = np.column_stack([(period_map(y + h) - (y + h) - F0) / 1e-6 for h in np.eye(2) * 1e-6])
        y = y - np.linalg.solve(J, F0)
    xi = np.linspace(0.0, 2 * math.pi, 512, endpoint=False)
    beta = solve_ivp(f, (0.0, T), y, method="DOP853", rtol=1e-12, atol=1e-14, t_eval=xi / Om).y[0]
    assert abs(beta[0] - period_map(y)[0]) < 1e-12       # periodic
    return 2 * np.mean(beta * np.cos(xi)), 2 * np.mean(beta * np.sin(xi))


def test_quasi_steady_tilt_reproduces_exact_eq17_with_yaw_rate():
    """The issue's figure: constant body rates p = 0.2, q = 0.1, r = 0.5 rad/s, no cyclic (alpha1 = 0),
    default parameters. Exact 1.6074e-2; averaged with the yaw-rate terms 1.6083e-2; without them 1.5670e-2."""
    par = load_params()
    d = derived(par)
    args = (d["P1_per_s2"], d["P2_per_m"], par["flybar.alpha1"], par["flybar.alpha2"], d["Omega_rad_s"])
    bc_ex, bs_ex = exact_tilt(0.2, 0.1, 0.5)
    bc, bs = tilt_quasi_steady(0.0, 0.0, 0.2, 0.1, 0.5, *args)
    bc0, _ = tilt_quasi_steady(0.0, 0.0, 0.2, 0.1, 0.0, *args)       # r dropped: today's model
    assert round(bc_ex, 6) == 0.016074
    assert round(bc, 6) == 0.016083
    assert round(bc0, 6) == 0.015670
    # what is left is the small-angle approximation (cos 2 beta ~ 1 - 2 beta^2 = 1 - 5e-4)
    assert abs(bc / bc_ex - 1) < 1e-3 and abs(bs / bs_ex - 1) < 2e-3
    assert abs(bc0 / bc_ex - 1) > 2e-2
    # hand calculation: without the r terms the paper's section 4.1 form (2 Omega p - D q) / (D Omega)
    D = d["P1_per_s2"] * par["flybar.alpha2"] / d["Omega_rad_s"]
    assert bc0 == (2 * d["Omega_rad_s"] * 0.2 - D * 0.1) / (D * d["Omega_rad_s"])


def _attitude(params, fidelity, offsets, total_s):
    trim = trim_hover(params)
    sim = Simulator(params, fidelity=fidelity)
    sim.reset(state=trim.state)
    sim.armed = True
    out = []
    for k in range(int(round(total_s / 0.02))):
        sim.set_commands(trim.commands + offsets(k * 0.02))
        sim.step(0.02)
        out.append(sim.state[L.X_EUL:L.X_EUL + 3])
    return np.array(out) - trim.state[L.X_EUL:L.X_EUL + 3]


def test_first_harmonic_matches_blade_in_combined_roll_pitch_yaw():
    """Free flight from hover, open loop: roll (1.5 mm), pitch (2.5 mm, 0.3 s later) and tail pitch
    (5 deg, 0.15 s later) doublets and 3211s together; yaw rates reach ~1-2 rad/s. Per angle, the RMS
    difference relative to the blade response's maximum is within 1 % (without the yaw-rate terms the
    worst angle is 3.6 % on the doublet and 4.4 % on the 3211)."""
    p = load_params()
    fh = p.with_values({"effects.flybar.model": "first_harmonic"})
    for sig, dur in ((doublet, 2.0), (signal_3211, 3.5)):
        def offsets(t, sig=sig, dur=dur):
            return np.array([sig(t - 0.2, 0.0015, dur), sig(t - 0.5, 0.0025, dur), 0.0, sig(t - 0.35, 5.0, dur)])
        blade = _attitude(p, "blade", offsets, dur + 1.5)
        avg = _attitude(fh, "averaged", offsets, dur + 1.5)
        amp = np.max(np.abs(blade), axis=0)
        assert np.all(np.degrees(amp) > 10.0)          # every axis is excited
        rel = np.sqrt(np.mean((avg - blade) ** 2, axis=0)) / amp
        assert np.all(rel < 0.01), rel
