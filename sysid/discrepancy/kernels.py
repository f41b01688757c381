"""Replay of the flight model over short re-initialised horizons (multiple shooting).

The physics is the project's kernel (:func:`sitl.dynamics.rk4_step`, which calls
:func:`sitl.dynamics.state_derivative`); this module only loops it over the 50 Hz
frames of a log with the measured pilot commands held over each frame, and adds
what the discrepancy workflow needs around it:

* :func:`simulate_horizon` - outputs (NED position, Euler angles) of one horizon
  from a rigid-body initial state, with the internal states (servo lag, collective
  compliance, flybar tilt) warmed up over a pre-roll driven by the logged commands;
* :func:`linearize_horizon` - per-frame transition matrices of the rigid-body state
  (``Phi_k``, 12 x 12) and of an extra body-frame acceleration held over a frame
  (``Gamma_k``, 12 x 6), by finite differences of one frame of the kernel.

Rigid-body state (12): ``pos_I_m, vel_I_m_s, euler_rad, omega_B_rad_s``, the first
12 entries of :data:`sitl.layout.STATE_FIELDS`. Outputs (6): ``pos_I_m`` (x, y, z
NED, m) and ``euler_rad`` (roll, pitch, yaw, rad), the tracker's measurements.

No ground contact is modelled here: horizons with the skids near the ground are
left out by the caller.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sitl import layout as L
from sitl.dynamics import rk4_step, servo_lagged
from sitl.governor import governor_equilibrium

N_RIGID = 12
#: Indices of the outputs (pos x, y, z, roll, pitch, yaw) in the rigid-body state.
OUT_IDX = np.array([L.X_POS, L.X_POS + 1, L.X_POS + 2, L.X_EUL, L.X_EUL + 1, L.X_EUL + 2], dtype=np.int64)
assert L.X_POS == 0 and L.X_VEL == 3 and L.X_EUL == 6 and L.X_OMG == 9  # the rigid block is contiguous

_X_SERVO = L.X_SERVO
_X_TH0 = L.X_TH0
_X_TH0D = L.X_TH0D
_X_BC = L.X_BC
_X_BS = L.X_BS
_P_COMPLIANCE_ON = L.KERNEL_INDEX["compliance_on"]
_X_OMR = L.X_OMR
_X_QM = L.X_QM
_P_OMEGA = L.KERNEL_INDEX["Omega_rad_s"]
_P_OMEGA_SET = L.KERNEL_INDEX["Omega_set_rad_s"]
_P_K_GOV = L.KERNEL_INDEX["K_gov_Nms_per_rad"]
_P_Q_MAX = L.KERNEL_INDEX["Q_max_Nm"]
_P_K_M = L.KERNEL_INDEX["K_m_Nm_per_deg"]
_P_MASS = L.KERNEL_INDEX["mass_kg"]
_P_IXX = L.KERNEL_INDEX["I_xx_kg_m2"]
_P_IYY = L.KERNEL_INDEX["I_yy_kg_m2"]
_P_IZZ = L.KERNEL_INDEX["I_zz_kg_m2"]
_P_FLYBAR_ON = L.KERNEL_INDEX["flybar_on"]
_P_FH = L.KERNEL_INDEX["flybar_first_harmonic"]
_A_BCQ = L.A_BCQ
_A_BSQ = L.A_BSQ
_DEG = np.pi / 180.0
_NX = L.N_STATE


@njit(cache=True)
def _frame(x, u, kp, dist, dt, n_sub, k1, k2, k3, k4, xt, aux, R):
    """Advance ``x`` by one frame (``n_sub`` RK4 steps), as sitl.dynamics.integrate does in the air."""
    for _ in range(n_sub):
        rk4_step(x, u, kp, 0, 0, 1, dist, dt, k1, k2, k3, k4, xt, aux, R)
        for i in range(4):
            if not servo_lagged(kp, i):
                x[_X_SERVO + i] = u[i]
        if kp[_P_COMPLIANCE_ON] < 0.5:
            x[_X_TH0] = u[2] * _DEG
            x[_X_TH0D] = 0.0
    if kp[_P_FLYBAR_ON] < 0.5:
        x[_X_BC] = 0.0
        x[_X_BS] = 0.0
    elif kp[_P_FH] < 0.5:
        x[_X_BC] = aux[_A_BCQ]
        x[_X_BS] = aux[_A_BSQ]


@njit(cache=True)
def _accel_to_dist(acc, kp, dist):
    """Body-frame accelerations (p_dot, q_dot, r_dot, a_x, a_y, a_z) -> kernel wrench (M, F)."""
    dist[0] = acc[0] * kp[_P_IXX]
    dist[1] = acc[1] * kp[_P_IYY]
    dist[2] = acc[2] * kp[_P_IZZ]
    dist[3] = acc[3] * kp[_P_MASS]
    dist[4] = acc[4] * kp[_P_MASS]
    dist[5] = acc[5] * kp[_P_MASS]


@njit(cache=True)
def _start_state(x0, U, k0, n_pre, kp, dt, n_sub, x, scratch):
    """Full state at frame k0: rigid part x0, internal states warmed up over n_pre frames."""
    k1, k2, k3, k4, xt, aux, R, dist = scratch
    for i in range(_NX):
        x[i] = 0.0
    kstart = max(0, k0 - n_pre)
    for i in range(4):
        x[_X_SERVO + i] = U[kstart, i]
    x[_X_TH0] = U[kstart, 2] * _DEG
    x[_X_TH0D] = 0.0
    # rotor speed and motor torque (effect rotor_speed) in the governor's equilibrium at the collective, as the
    # simulator starts them (sitl.governor.rotor_internal_state); unused by the kernel when the effect is off
    x[_X_OMR], x[_X_QM] = governor_equilibrium(U[kstart, 2], kp[_P_OMEGA], kp[_P_OMEGA_SET], kp[_P_K_GOV],
                                               kp[_P_Q_MAX], kp[_P_K_M])
    for i in range(6):
        dist[i] = 0.0
    for k in range(kstart, k0):
        for i in range(N_RIGID):
            x[i] = x0[i]
        _frame(x, U[k], kp, dist, dt, n_sub, k1, k2, k3, k4, xt, aux, R)
    for i in range(N_RIGID):
        x[i] = x0[i]


def _scratch():
    return (np.empty(_NX), np.empty(_NX), np.empty(_NX), np.empty(_NX), np.empty(_NX), np.empty(L.N_AUX),
            np.empty((3, 3)), np.zeros(6))


@njit(cache=True, nogil=True)
def _simulate(x0, U, A, k0, n, n_pre, kp, dt, n_sub, Y, X, scratch):
    k1, k2, k3, k4, xt, aux, R, dist = scratch
    x = np.empty(_NX)
    _start_state(x0, U, k0, n_pre, kp, dt, n_sub, x, scratch)
    ok = True
    for j in range(n):
        for i in range(6):
            Y[j, i] = x[OUT_IDX_NB[i]]
        for i in range(_NX):
            X[j, i] = x[i]
        if j == n - 1:
            break
        _accel_to_dist(A[k0 + j], kp, dist)
        _frame(x, U[k0 + j], kp, dist, dt, n_sub, k1, k2, k3, k4, xt, aux, R)
        for i in range(_NX):
            if not np.isfinite(x[i]) or abs(x[i]) > 1e6:
                ok = False
        if abs(x[L.X_EUL + 1]) > 1.5:
            ok = False
        if not ok:
            for jj in range(j + 1, n):
                for i in range(6):
                    Y[jj, i] = np.nan
            return False
    return True


OUT_IDX_NB = OUT_IDX


def simulate_horizon(x0, U, k0, n, kp, dt, n_sub, n_pre=25, A=None):
    """Outputs of one horizon.

    Parameters
    ----------
    x0 : ndarray (12,)
        Rigid-body state at frame ``k0`` (pos_I_m, vel_I_m_s, euler_rad, omega_B_rad_s).
    U : ndarray (N, 4)
        Pilot commands of the whole log (delta_phi_m, delta_theta_m, delta_o_deg,
        delta_psi_deg), command ``U[k]`` held from frame k to k+1.
    k0, n : int
        First frame and number of frames (outputs at frames k0 .. k0+n-1).
    kp : ndarray
        Kernel parameter vector (:func:`sitl.params.kernel_vector`).
    dt, n_sub : float, int
        Physics step (s) and steps per frame.
    A : ndarray (N, 6), optional
        Extra body-frame accelerations held over each frame (p_dot, q_dot, r_dot in
        rad/s^2; a_x, a_y, a_z in m/s^2); zero if omitted.

    Returns
    -------
    Y : ndarray (n, 6), X : ndarray (n, N_STATE), ok : bool
        Outputs (NaN after a divergence), full states, False if it diverged.
    """
    if A is None:
        A = np.zeros((U.shape[0], 6))
    Y = np.empty((n, 6))
    X = np.empty((n, _NX))
    ok = _simulate(np.asarray(x0, float), U, A, int(k0), int(n), int(n_pre), kp, float(dt), int(n_sub), Y, X,
                   _scratch())
    return Y, X, ok


@njit(cache=True, nogil=True)
def _linearize(Xn, U, k0, kp, dt, n_sub, eps_x, eps_a, Phi, Gam, with_gam, scratch):
    k1, k2, k3, k4, xt, aux, R, dist = scratch
    n = Xn.shape[0]
    x = np.empty(_NX)
    xb = np.empty(_NX)
    acc = np.zeros(6)
    for j in range(n - 1):
        for i in range(6):
            dist[i] = 0.0
        for i in range(_NX):
            xb[i] = Xn[j, i]
        _frame(xb, U[k0 + j], kp, dist, dt, n_sub, k1, k2, k3, k4, xt, aux, R)
        for c in range(N_RIGID):
            for i in range(_NX):
                x[i] = Xn[j, i]
            x[c] += eps_x[c]
            _frame(x, U[k0 + j], kp, dist, dt, n_sub, k1, k2, k3, k4, xt, aux, R)
            for i in range(N_RIGID):
                Phi[j, i, c] = (x[i] - xb[i]) / eps_x[c]
        for c in range(6 if with_gam else 0):
            for i in range(6):
                acc[i] = 0.0
            acc[c] = eps_a
            _accel_to_dist(acc, kp, dist)
            for i in range(_NX):
                x[i] = Xn[j, i]
            _frame(x, U[k0 + j], kp, dist, dt, n_sub, k1, k2, k3, k4, xt, aux, R)
            for i in range(N_RIGID):
                Gam[j, i, c] = (x[i] - xb[i]) / eps_a


def linearize_horizon(X, U, k0, kp, dt, n_sub, with_gam=True):
    """Per-frame Jacobians along a simulated horizon ``X`` (n, N_STATE).

    Returns ``Phi`` (n-1, 12, 12) = d x_rigid[k+1] / d x_rigid[k] and ``Gam``
    (n-1, 12, 6) = d x_rigid[k+1] / d a_k, where ``a_k`` is an extra body-frame
    acceleration (p_dot, q_dot, r_dot, a_x, a_y, a_z) held over frame k. One-sided
    differences; the internal states are carried unperturbed (they are driven by the
    commands, not by the rigid-body state, except the first-harmonic flybar tilt).
    """
    n = X.shape[0]
    Phi = np.empty((n - 1, N_RIGID, N_RIGID))
    Gam = np.zeros((n - 1, N_RIGID, 6))
    eps_x = np.array([1e-5] * 6 + [1e-6] * 3 + [1e-5] * 3)
    _linearize(X, U, int(k0), kp, float(dt), int(n_sub), eps_x, 1e-4, Phi, Gam, bool(with_gam), _scratch())
    return Phi, Gam


@njit(cache=True, nogil=True)
def _linearize_gust(Xn, U, k0, kp, dt, n_sub, eps_w, Gw, scratch):
    k1, k2, k3, k4, xt, aux, R, _ = scratch
    n = Xn.shape[0]
    x = np.empty(_NX)
    xb = np.empty(_NX)
    dist = np.zeros(L.N_DIST)
    for j in range(n - 1):
        for i in range(L.N_DIST):
            dist[i] = 0.0
        for i in range(_NX):
            xb[i] = Xn[j, i]
        _frame(xb, U[k0 + j], kp, dist, dt, n_sub, k1, k2, k3, k4, xt, aux, R)
        for c in range(3):
            dist[6 + c] = eps_w
            for i in range(_NX):
                x[i] = Xn[j, i]
            _frame(x, U[k0 + j], kp, dist, dt, n_sub, k1, k2, k3, k4, xt, aux, R)
            dist[6 + c] = 0.0
            for i in range(N_RIGID):
                Gw[j, i, c] = (x[i] - xb[i]) / eps_w


def linearize_gust(X, U, k0, kp, dt, n_sub):
    """``Gw`` (n-1, 12, 3) = d x_rigid[k+1] / d w_k along a simulated horizon ``X`` (n, N_STATE): the response of
    one frame to a gust velocity ``w_k`` (NED, m/s) held over frame k, the kernel's gust input (``dist_B[6:9]``,
    :mod:`sitl.wind`). ``kp`` must have the wind effect on (:func:`sitl.dynamics.state_derivative` reads the gust
    only then; at a steady wind of zero the dynamics are those of the wind switched off). One-sided differences."""
    n = X.shape[0]
    Gw = np.zeros((n - 1, N_RIGID, 3))
    _linearize_gust(np.ascontiguousarray(X, float), U, int(k0), kp, float(dt), int(n_sub), 1e-3, Gw, _scratch())
    return Gw


@njit(cache=True, nogil=True)
def propagate_sensitivity(Phi, Gam, F):
    """Output sensitivities of a horizon.

    Returns ``Sx`` (n, 6, 12): d y_k / d x0, and, for forcing columns ``F``
    (n-1, 6, m) (column c of frame k is the body acceleration of column c held over
    frame k), ``Sf`` (n, 6, m): d y_k / d coefficient.
    """
    n = Phi.shape[0] + 1
    m = F.shape[2]
    Sx = np.zeros((n, 6, N_RIGID))
    Sf = np.zeros((n, 6, m))
    M = np.eye(N_RIGID)
    G = np.zeros((N_RIGID, m))
    for i in range(6):
        Sx[0, i, OUT_IDX_NB[i]] = 1.0
    for k in range(n - 1):
        M = Phi[k] @ M
        G = Phi[k] @ G + Gam[k] @ F[k]
        for i in range(6):
            for c in range(N_RIGID):
                Sx[k + 1, i, c] = M[OUT_IDX_NB[i], c]
            for c in range(m):
                Sf[k + 1, i, c] = G[OUT_IDX_NB[i], c]
    return Sx, Sf


@njit(cache=True, nogil=True)
def _simulate_many(X0, K0, n, U, A, n_pre, kp, dt, n_sub, Y, ok, scratch):
    Xs = np.empty((n, _NX))
    for h in range(X0.shape[0]):
        ok[h] = _simulate(X0[h], U, A, K0[h], n, n_pre, kp, dt, n_sub, Y[h], Xs, scratch)


def simulate_many(X0, K0, n, U, kp, dt, n_sub, n_pre=25, A=None):
    """:func:`simulate_horizon` for many horizons: X0 (h, 12), K0 (h,) -> Y (h, n, 6), ok (h,)."""
    if A is None:
        A = np.zeros((U.shape[0], 6))
    X0 = np.ascontiguousarray(X0, float)
    Y = np.empty((X0.shape[0], int(n), 6))
    ok = np.zeros(X0.shape[0], dtype=np.bool_)
    _simulate_many(X0, np.asarray(K0, np.int64), int(n), U, A, int(n_pre), kp, float(dt), int(n_sub), Y, ok,
                   _scratch())
    return Y, ok
