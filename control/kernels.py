"""The compiled numeric core of the controllers' frames (numba, ``cache=True``).

One pilot or stabiliser frame is a few small matrix-vector products; as numpy
expressions they cost ~100 calls, compiled a few microseconds. The arithmetic is
the numpy expressions' own, in the same order, so the flights are bit for bit
the same. The callers are :class:`control.pilot.VirtualPilot`,
:class:`control.stabiliser.Stabiliser` and :class:`control.stand.StandPilot`.
The kernels live in this importable module file so numba's cache finds them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def wrap(a):
    """Angle(s) wrapped to [-pi, pi), rad (numpy, any shape)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


# ---- numeric core of one pilot frame (numba: a few microseconds instead of ~100 numpy calls)

@njit(cache=True)
def wrap1(a):
    """One angle wrapped to [-pi, pi), rad (compiled)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def kf_update(xhat, y, L, meas_idx):
    """xhat += L (y - xhat[meas_idx]), the yaw innovation (last) wrapped."""
    innov = np.empty(6)
    for i in range(6):
        innov[i] = y[i] - xhat[meas_idx[i]]
    innov[5] = wrap1(innov[5])
    for i in range(xhat.shape[0]):
        s = 0.0
        for j in range(6):
            s += L[i, j] * innov[j]
        xhat[i] += s


@njit(cache=True)
def law(dx, Kx, Ku, Kq, q, u_hist, u_trim, offsets, coll_cap, lo, hi, u_out):
    """u = u_trim + offsets - Kx dx - Kq q - Ku (u_hist - u_trim), collective capped, sticks saturated.

    Writes ``u_out``; returns True if any stick saturated.
    """
    n = dx.shape[0]
    nd = u_hist.shape[0] if Ku.shape[1] > 0 else 0
    saturated = False
    for r in range(4):
        s = u_trim[r] + offsets[r]
        for j in range(n):
            s -= Kx[r, j] * dx[j]
        for j in range(4):
            s -= Kq[r, j] * q[j]
        for h in range(nd):
            for j in range(4):
                s -= Ku[r, 4 * h + j] * (u_hist[h, j] - u_trim[j])
        if r == 2 and s > coll_cap:
            s = coll_cap
        v = min(max(s, lo[r]), hi[r])
        if v != s:
            saturated = True
        u_out[r] = v
    return saturated


@njit(cache=True)
def pilot_law(xhat, ref_e, vref_e, pos_idx, vel_idx, Kx, Ku, Kq, q, u_hist, u_trim, offsets, coll_cap, lo, hi, u_out):
    """LQR law with the delay line and integrators; writes saturated sticks, returns True if any saturated."""
    dx = xhat.copy()
    for k in range(3):
        dx[pos_idx[k]] -= ref_e[k]
        dx[vel_idx[k]] -= vref_e[k]
    return law(dx, Kx, Ku, Kq, q, u_hist, u_trim, offsets, coll_cap, lo, hi, u_out)


@njit(cache=True)
def integrate(q, xhat, ref_e, pos_idx, yaw_idx, yaw_trim, dt):
    for k in range(3):
        q[k] += dt * (xhat[pos_idx[k]] - ref_e[k])
    q[3] += dt * wrap1(xhat[yaw_idx] + yaw_trim)


@njit(cache=True)
def predict(xhat, u_hist, acting_model, u_trim, Ad, Bd, delay, tmp):
    """xhat = Ad xhat + Bd (u_acting - u_trim); the delay line shifts in acting_model."""
    du = np.empty(4)
    if delay > 0:
        for j in range(4):
            du[j] = u_hist[0, j] - u_trim[j]
        for h in range(delay - 1):
            for j in range(4):
                u_hist[h, j] = u_hist[h + 1, j]
        for j in range(4):
            u_hist[delay - 1, j] = acting_model[j]
    else:
        for j in range(4):
            du[j] = acting_model[j] - u_trim[j]
    n = xhat.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += Ad[i, j] * xhat[j]
        for j in range(4):
            s += Bd[i, j] * du[j]
        tmp[i] = s
    for i in range(n):
        xhat[i] = tmp[i]


# ---- numeric core of one onboard-stabiliser frame (Stabiliser.observe / control), same arithmetic
# as the numpy expressions they replace, in the same order (the flights are bit for bit the same)

@njit(cache=True)
def stab_observe(xhat, pos_ned, eul, p0, psi_e, y_trim, L, meas_idx, y):
    """Measurement update: y = [R_E(psi_e) (pos - p0), roll, pitch, yaw - psi_e] - y_trim, then kf_update."""
    c, s = math.cos(psi_e), math.sin(psi_e)
    dx, dy = pos_ned[0] - p0[0], pos_ned[1] - p0[1]
    y[0] = (c * dx + s * dy) - y_trim[0]            # frame E: NED turned by psi_e
    y[1] = (-s * dx + c * dy) - y_trim[1]
    y[2] = (pos_ned[2] - p0[2]) - y_trim[2]
    y[3] = eul[0] - y_trim[3]
    y[4] = eul[1] - y_trim[4]
    y[5] = (eul[2] - psi_e) - y_trim[5]
    kf_update(xhat, y, L, meas_idx)


@njit(cache=True)
def stab_control(xhat, q, psi_e, pos_sp, vel_sp, yaw_sp, att0, att1, use_att, hold_z, coll_sp, use_coll,
                  p0, i_pos, i_vel, i_eul, yaw_trim, Kx, Ku, Kq, u_hist, u_trim, zero4, cap, lo, hi, airborne,
                  dt, dx, u_out):
    """One law frame of :meth:`Stabiliser.control`: turn frame E to the heading set point, the error
    ``dx`` (attitude modes: no horizontal position feedback; ``hold_z`` False: none vertical), the
    LQR law (``law``), the integrators. Writes ``u_out``; returns the new ``psi_e``."""
    dpsi = wrap1(yaw_sp - psi_e)
    if dpsi != 0.0:                                   # Stabiliser._turn
        c, s = math.cos(dpsi), math.sin(dpsi)
        for k in range(2):
            idx = i_pos if k == 0 else i_vel
            x, y = xhat[idx[0]], xhat[idx[1]]
            xhat[idx[0]], xhat[idx[1]] = c * x + s * y, -s * x + c * y
        x, y = q[0], q[1]
        q[0], q[1] = c * x + s * y, -s * x + c * y
        xhat[i_eul[2]] = wrap1(xhat[i_eul[2]] - dpsi)
        psi_e = wrap1(psi_e + dpsi)
    c, s = math.cos(psi_e), math.sin(psi_e)
    rx, ry, rz = pos_sp[0] - p0[0], pos_sp[1] - p0[1], pos_sp[2] - p0[2]
    ref0, ref1, ref2 = c * rx + s * ry, -s * rx + c * ry, rz
    vref0, vref1, vref2 = c * vel_sp[0] + s * vel_sp[1], -s * vel_sp[0] + c * vel_sp[1], vel_sp[2]
    for j in range(xhat.shape[0]):
        dx[j] = xhat[j]
    dx[i_pos[0]] -= ref0
    dx[i_pos[1]] -= ref1
    dx[i_pos[2]] -= ref2
    dx[i_vel[0]] -= vref0
    dx[i_vel[1]] -= vref1
    dx[i_vel[2]] -= vref2
    if use_att:
        dx[i_pos[0]] = 0.0
        dx[i_pos[1]] = 0.0
        dx[i_vel[0]] = 0.0
        dx[i_vel[1]] = 0.0
        dx[i_eul[0]] -= att0
        dx[i_eul[1]] -= att1
    if not hold_z:
        dx[i_pos[2]] = 0.0
        dx[i_vel[2]] = 0.0
    saturated = law(dx, Kx, Ku, Kq, q, u_hist, u_trim, zero4, cap, lo, hi, u_out)
    if use_coll:
        u_out[2] = min(max(coll_sp, 0.0), 1.0)
    if airborne and not saturated:
        # the horizontal integrators hold while the set point moves (no wind-up from the tracking lag)
        if not use_att and abs(vref0) + abs(vref1) < 0.05:
            q[0] += dt * dx[i_pos[0]]
            q[1] += dt * dx[i_pos[1]]
        if hold_z and not use_coll:
            q[2] += dt * dx[i_pos[2]]
        q[3] += dt * wrap1(xhat[i_eul[2]] + yaw_trim)
    if not airborne:
        xhat[i_vel[0]] = 0.0
        xhat[i_vel[1]] = 0.0
    return psi_e
