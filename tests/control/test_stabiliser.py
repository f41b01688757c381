"""The onboard stabiliser's compiled frame (control.stabiliser.Stabiliser) against a numpy oracle.

The oracle below writes the law out as the documented numpy expressions (frame E
turned to the heading set point, the error with the attitude-mode and no-height
masks, u = u_trim - Kx dx - Kq q - Ku (u_hist - u_trim) saturated, the
integrators, the Kalman update); the compiled kernels must give the same numbers,
bit for bit, on random states, gains and set points. A random design (not the
helicopter's) keeps it fast and exercises every index.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from control.design import STICK_HI, STICK_LO
from control.stabiliser import Setpoint, Stabiliser


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _design(rng, n=12, delay=1):
    names = [f"s{i}" for i in range(n)]
    perm = rng.permutation(n)
    i_pos, i_vel, i_eul = perm[:3].copy(), perm[3:6].copy(), perm[6:9].copy()
    model = SimpleNamespace(state_names=names, x_trim=rng.normal(size=n) * 0.1,
                            u_trim=np.array([0.01, -0.02, 0.42, 0.05]))
    return SimpleNamespace(model=model, delay_frames=delay, K=rng.normal(size=(4, n + 4 * delay + 4)) * 0.3,
                           L=rng.normal(size=(n, 6)) * 0.2, Ad=np.eye(n) + rng.normal(size=(n, n)) * 0.01,
                           Bd=rng.normal(size=(n, 4)) * 0.01, i_pos=i_pos, i_vel=i_vel, i_eul=i_eul)


def _oracle_control(st, sp, dt, airborne, spool):
    """The law as numpy expressions; updates the oracle's xhat, q, psi_e like the stabiliser does."""
    d = st.d
    n = st.n
    k = d.delay_frames * 4
    Kx, Ku, Kq = d.K[:, :n], d.K[:, n:n + k], d.K[:, n + k:]
    dpsi = float(_wrap(sp.yaw_rad - st.psi_e))
    if dpsi != 0.0:
        c, s = math.cos(dpsi), math.sin(dpsi)
        for idx in (d.i_pos, d.i_vel):
            x, y = st.xhat[idx[0]], st.xhat[idx[1]]
            st.xhat[idx[0]], st.xhat[idx[1]] = c * x + s * y, -s * x + c * y
        x, y = st.q[0], st.q[1]
        st.q[0], st.q[1] = c * x + s * y, -s * x + c * y
        st.xhat[d.i_eul[2]] = _wrap(st.xhat[d.i_eul[2]] - dpsi)
        st.psi_e = float(_wrap(st.psi_e + dpsi))
    c, s = math.cos(st.psi_e), math.sin(st.psi_e)
    to_e = lambda v: np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])  # noqa: E731
    ref = to_e(np.asarray(sp.pos_ned_m, float) - st.p0)
    vref = to_e(np.asarray(sp.vel_ned_m_s, float))
    dx = st.xhat.copy()
    dx[d.i_pos] -= ref
    dx[d.i_vel] -= vref
    if sp.att_rad is not None:
        dx[d.i_pos[:2]] = 0.0
        dx[d.i_vel[:2]] = 0.0
        dx[d.i_eul[0]] -= float(sp.att_rad[0])
        dx[d.i_eul[1]] -= float(sp.att_rad[1])
    if not sp.hold_z:
        dx[d.i_pos[2]] = 0.0
        dx[d.i_vel[2]] = 0.0
    cap = st.u_trim[2] * (0.5 + 0.55 * spool) if not airborne and spool < 1.0 else np.inf
    u = np.empty(4)
    saturated = False
    for r in range(4):
        v = st.u_trim[r] + 0.0
        for j in range(n):
            v -= Kx[r, j] * dx[j]
        for j in range(4):
            v -= Kq[r, j] * st.q[j]
        for h in range(d.delay_frames):
            for j in range(4):
                v -= Ku[r, 4 * h + j] * (st.u_hist[h, j] - st.u_trim[j])
        if r == 2 and v > cap:
            v = cap
        u[r] = min(max(v, STICK_LO[r]), STICK_HI[r])
        saturated |= u[r] != v
    if sp.collective is not None:
        u[2] = min(max(float(sp.collective), 0.0), 1.0)
    if airborne and not saturated:
        if sp.att_rad is None and abs(vref[0]) + abs(vref[1]) < 0.05:
            st.q[0] += dt * dx[d.i_pos[0]]
            st.q[1] += dt * dx[d.i_pos[1]]
        if sp.hold_z and sp.collective is None:
            st.q[2] += dt * dx[d.i_pos[2]]
        st.q[3] += dt * _wrap(st.xhat[d.i_eul[2]] + st.x_trim[d.i_eul[2]])
    if not airborne:
        st.xhat[d.i_vel[:2]] = 0.0
    return u


def _oracle_observe(st, pos, eul):
    d = st.d
    c, s = math.cos(st.psi_e), math.sin(st.psi_e)
    dp = pos - st.p0
    y = np.array([c * dp[0] + s * dp[1], -s * dp[0] + c * dp[1], dp[2], eul[0], eul[1], eul[2]])
    y[5] -= st.psi_e
    y -= np.concatenate([st.x_trim[d.i_pos], st.x_trim[d.i_eul]])
    innov = y - st.xhat[np.concatenate([d.i_pos, d.i_eul])]
    innov[5] = _wrap(innov[5])
    for i in range(st.n):
        acc = 0.0
        for j in range(6):
            acc += d.L[i, j] * innov[j]
        st.xhat[i] += acc


def _copy_state(src, dst):
    dst.xhat, dst.q, dst.u_hist = src.xhat.copy(), src.q.copy(), src.u_hist.copy()
    dst.p0, dst.psi_e = src.p0.copy(), src.psi_e


@pytest.mark.parametrize("seed", range(4))
def test_compiled_frame_equals_the_numpy_law_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    d = _design(rng, delay=1 + seed % 2)
    st, ref = Stabiliser(d), Stabiliser(d)
    st.observe(rng.normal(size=3), rng.normal(size=3) * 0.2)
    branches = {"integrating": 0, "saturated": 0, "held": 0}
    for k in range(300):
        # a fresh random state each frame (a random design's own dynamics would diverge)
        st.xhat = rng.normal(size=st.n) * 0.05
        st.q = rng.normal(size=4) * 0.05
        st.u_hist = st.u_trim + rng.normal(size=st.u_hist.shape) * 0.05
        st.psi_e = float(rng.uniform(-math.pi, math.pi))
        _copy_state(st, ref)
        # every branch: attitude modes, direct collective, no height hold, heading turns (also across
        # +-pi), set points moving or still, on the ground with the spool-up cap, saturation
        big = k % 10 == 0
        here = st.estimate()["pos_ned_m"]
        sp = Setpoint(pos_ned_m=here + rng.normal(size=3) * (3.0 if big else 0.02),
                      vel_ned_m_s=rng.normal(size=3) * (0.02 if k % 3 else 0.1),
                      yaw_rad=float(rng.uniform(-math.pi, math.pi)) if k % 4 == 0 else st.psi_e,
                      att_rad=rng.normal(size=2) * 0.05 if k % 6 == 1 else None,
                      collective=float(rng.uniform(-0.2, 1.2)) if k % 7 == 2 else None, hold_z=k % 9 != 3)
        airborne, spool = k % 8 != 0, float(rng.uniform(0, 1.2))
        q0 = st.q.copy()
        u = st.control(sp, 0.02, airborne, spool)
        u_ref = _oracle_control(ref, sp, 0.02, airborne, spool)
        np.testing.assert_array_equal(u, u_ref)
        np.testing.assert_array_equal(st.xhat, ref.xhat)
        np.testing.assert_array_equal(st.q, ref.q)
        assert st.psi_e == ref.psi_e
        if np.any((u == STICK_LO) | (u == STICK_HI)):
            branches["saturated"] += 1
        elif airborne and st.q[0] != q0[0]:
            branches["integrating"] += 1
        elif airborne and sp.att_rad is None:
            branches["held"] += 1           # set point moving: horizontal integrators hold
        pos, eul = here + rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.2
        st.observe(pos, eul)
        _oracle_observe(ref, pos, eul)
        np.testing.assert_array_equal(st.xhat, ref.xhat)
        np.testing.assert_array_equal(st.position_ned_m(), st.estimate()["pos_ned_m"])
        st.predict(u, on_ground=not airborne)
        ref.predict(u, on_ground=not airborne)
        np.testing.assert_array_equal(st.xhat, ref.xhat)
    assert min(branches.values()) >= 10, branches


def test_position_is_the_estimates_position_in_ned():
    """position_ned_m: the estimate turned back from frame E (a quarter turn by hand) plus the origin."""
    rng = np.random.default_rng(9)
    d = _design(rng)
    st = Stabiliser(d)
    st.observe(np.array([1.0, 2.0, -0.5]), np.zeros(3))
    st.psi_e = math.pi / 2
    st.xhat[:] = 0.0
    st.xhat[d.i_pos] = np.array([1.0, 0.0, -2.0]) - st.x_trim[d.i_pos]   # E: 1 m along x_E, 2 m up
    # x_E points east when psi_e is 90 deg: 1 m east of the origin, 2 m up
    np.testing.assert_allclose(st.position_ned_m(), [1.0, 3.0, -2.5], atol=1e-12)
