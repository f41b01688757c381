"""The helicopter's LQG controller: design on the linearised model, and its run-time law.

Used by the virtual pilot of the scenarios (:mod:`scenarios.pilot`, flying
from outside over MAVLink) and by the vehicle's onboard stabiliser
(:mod:`mavlink_bridge.modes`, :class:`Stabiliser` below). Pure maths: no I/O,
no clock, deterministic.

The pilot reads only what the vehicle sends (the 50 Hz tracker reading:
LOCAL_POSITION_NED position and ATTITUDE Euler angles, both noisy) and writes only
sticks. Its gains are designed beforehand from the model's linearisation about
hover (:func:`design`): a discrete LQR with integral action on the position and
heading errors, and a steady-state Kalman filter on the same linear model that
estimates velocities, body rates and the rotor states from the noisy position and
attitude, with the noise levels of the parameter file's ``[sensors]``. Weights
follow Bryson's rule from stated tolerances (:class:`Weights`), not tuning to a
particular seed.

The design model is :class:`HoverModel`: continuous ``dx/dt = A dx + B du`` about
the hover trim ``(x_trim, u_trim)``, with the inputs in normalised sticks
``(roll, pitch, collective, yaw)``, the state containing at least the NED
position, velocity, the Euler angles (names ``pos_I_m[0..2]``,
``vel_I_m_s[0..2]``, ``euler_rad[0..2]``) and whatever else the model carries
(body rates, flybar, collective compliance...).

Flight phases (:class:`VirtualPilot`): ``ground`` (disarmed or idle, collective
low) -> ``takeoff`` (climb along a ramp to the hover height) -> ``hold`` (hover
at a set point; :meth:`VirtualPilot.goto` moves it along a speed-limited ramp)
-> ``land`` (descend at a fixed rate until the skids are down) -> ``landed``
(collective low; the caller disarms).

Frames: the model is linearised at zero heading; the pilot works in a frame
turned by the reference heading, so any initial heading flies the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg as sla
from numba import njit

from sitl.errors import HeliSitlError
from sitl.sensors import FRAME_S

STICKS = ("roll", "pitch", "collective", "yaw")
POS = ("pos_I_m[0]", "pos_I_m[1]", "pos_I_m[2]")
VEL = ("vel_I_m_s[0]", "vel_I_m_s[1]", "vel_I_m_s[2]")
EUL = ("euler_rad[0]", "euler_rad[1]", "euler_rad[2]")

#: Stick limits of the normalised sticks (see Simulator.set_sticks).
STICK_LO = np.array([-1.0, -1.0, 0.0, -1.0])
STICK_HI = np.array([1.0, 1.0, 1.0, 1.0])


@dataclass(frozen=True)
class HoverModel:
    """Linear model about hover: ``d(dx)/dt = A dx + B du``.

    Attributes
    ----------
    A : ndarray (n, n), B : ndarray (n, 4)
        Continuous-time Jacobians; inputs are the normalised sticks in
        :data:`STICKS` order.
    state_names : tuple of str
        Names of the n states (see module docstring for the required ones).
    x_trim : ndarray (n,)
        State at trim (position zero; roll/pitch trim angles, rotor states).
    u_trim : ndarray (4,)
        Trim sticks.
    source : str
        Where the model came from (for reports).
    """

    A: np.ndarray
    B: np.ndarray
    state_names: tuple
    x_trim: np.ndarray
    u_trim: np.ndarray
    source: str = ""

    def index(self, name: str) -> int:
        try:
            return self.state_names.index(name)
        except ValueError:
            raise HeliSitlError(f"hover model has no state {name!r}; states: {self.state_names}") from None

    def reduced(self, keep) -> "HoverModel":
        """The model restricted to the named states (others dropped, assumed at trim)."""
        idx = [self.index(n) for n in keep]
        return replace(
            self,
            A=self.A[np.ix_(idx, idx)],
            B=self.B[idx, :],
            state_names=tuple(keep),
            x_trim=self.x_trim[idx],
        )


@dataclass(frozen=True)
class Weights:
    """Bryson's-rule tolerances for the LQR and noise levels for the Kalman filter.

    Each LQR weight is ``1 / tolerance**2``: the size of excursion we accept for
    that quantity. Noise defaults are the paper's tracker (0.5 in, 2 deg RMS).
    """

    pos_m: float = 0.15
    vel_m_s: float = 0.5
    att_rad: float = math.radians(6.0)
    yaw_rad: float = math.radians(5.0)
    rate_rad_s: float = 1.5
    other: float = 1e3  # rotor and compliance states: effectively unweighted
    int_pos_m_s: float = 0.3  # integral of position error
    int_yaw_rad_s: float = 0.3
    stick: tuple = (0.08, 0.08, 0.04, 0.15)  # roll, pitch, collective, yaw
    #: sensor noise (RMS) of the position and attitude readings
    pos_noise_m: float = 0.0127
    att_noise_rad: float = math.radians(2.0)
    #: process noise: unknown accelerations (RMS over one frame), for the Kalman filter
    accel_m_s2: float = 0.5
    ang_accel_rad_s2: float = 4.0
    other_noise: float = 1e-3

    @classmethod
    def from_params(cls, params, **overrides) -> "Weights":
        """Defaults with the sensor noise of the parameter file's ``[sensors]``."""
        kw = {"pos_noise_m": float(params["sensors.position_noise_m"]),
              "att_noise_rad": math.radians(float(params["sensors.attitude_noise_deg"]))}
        kw.update(overrides)
        return cls(**kw)


@dataclass
class PilotDesign:
    """Everything the pilot needs at run time, computed by :func:`design`.

    Attributes (shapes for n states, 4 inputs, d delay frames)
    ----------
    Ad, Bd : discrete model at ``dt_s`` (ZOH)
    K : LQR gain on ``[dx; du_prev (4 d); q (4)]`` -> du
    L : Kalman gain (n, 6) on the innovation of ``[pos; euler]``
    closed_loop_poles : eigenvalues of the discrete closed loop (|z| < 1)
    """

    model: HoverModel
    weights: Weights
    dt_s: float
    delay_frames: int
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    K: np.ndarray
    L: np.ndarray
    closed_loop_poles: np.ndarray
    estimator_poles: np.ndarray
    i_pos: np.ndarray = field(default=None)
    i_eul: np.ndarray = field(default=None)
    i_vel: np.ndarray = field(default=None)

    def summary(self) -> dict:
        """Numbers worth reporting: slowest poles, gain norms."""
        cl = np.abs(self.closed_loop_poles)
        est = np.abs(self.estimator_poles)
        return {
            "source": self.model.source,
            "n_states": len(self.model.state_names),
            "dt_s": self.dt_s,
            "delay_frames": self.delay_frames,
            "max_closed_loop_pole_abs": float(cl.max()),
            "slowest_closed_loop_time_constant_s": float(-self.dt_s / np.log(cl.max())),
            "max_estimator_pole_abs": float(est.max()),
        }


def _zoh(A, B, dt):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def design(model: HoverModel, weights: Weights | None = None, dt_s: float = FRAME_S, delay_frames: int = 1) -> PilotDesign:
    """Design the LQR and the Kalman filter for a hover model.

    Parameters
    ----------
    model : HoverModel
        Linearisation about hover.
    weights : Weights, optional
        Tolerances and noise levels; defaults if omitted.
    dt_s : float
        Frame period of the telemetry and of the stick updates, s (50 Hz).
    delay_frames : int
        Frames between a reading and the moment the sticks computed from it act
        on the helicopter (1: they act from the next physics frame on, which is
        what a pilot behind a 50 Hz link gets). Modelled exactly by holding the
        last ``delay_frames`` commands as states.

    Returns
    -------
    PilotDesign

    Raises
    ------
    HeliSitlError
        If the Riccati equations have no stabilising solution (the model is not
        stabilisable from the sticks or not detectable from the tracker).
    """
    w = weights or Weights()
    A, B = np.asarray(model.A, float), np.asarray(model.B, float)
    n = A.shape[0]
    if A.shape != (n, n) or B.shape != (n, 4):
        raise HeliSitlError(f"hover model needs A (n, n) and B (n, 4), got {A.shape}, {B.shape}")
    i_pos = np.array([model.index(s) for s in POS])
    i_vel = np.array([model.index(s) for s in VEL])
    i_eul = np.array([model.index(s) for s in EUL])
    Ad, Bd = _zoh(A, B, dt_s)
    d = int(delay_frames)
    m = 4
    # Augmented state z = [dx (n); u_{k-d} .. u_{k-1} (m d); q (4)], q = integrals of
    # (x, y, z, yaw) errors. The command u_k enters the delay line.
    nz = n + m * d + 4
    F = np.zeros((nz, nz))
    G = np.zeros((nz, m))
    F[:n, :n] = Ad
    if d == 0:
        G[:n, :] = Bd
    else:
        F[:n, n:n + m] = Bd  # the oldest held command acts now
        for j in range(d - 1):
            F[n + m * j:n + m * (j + 1), n + m * (j + 1):n + m * (j + 2)] = np.eye(m)
        G[n + m * (d - 1):n + m * d, :] = np.eye(m)
    iq = n + m * d
    for j, idx in enumerate((*i_pos, i_eul[2])):
        F[iq + j, idx] = dt_s
        F[iq + j, iq + j] = 1.0
    # Bryson's rule weights.
    qx = np.full(n, 1.0 / w.other**2)
    qx[i_pos] = 1.0 / w.pos_m**2
    qx[i_vel] = 1.0 / w.vel_m_s**2
    qx[i_eul[:2]] = 1.0 / w.att_rad**2
    qx[i_eul[2]] = 1.0 / w.yaw_rad**2
    for j, name in enumerate(model.state_names):
        if name.startswith("omega_B_rad_s"):
            qx[j] = 1.0 / w.rate_rad_s**2
    Q = np.zeros((nz, nz))
    Q[:n, :n] = np.diag(qx)
    Q[iq:iq + 3, iq:iq + 3] = np.eye(3) / w.int_pos_m_s**2
    Q[iq + 3, iq + 3] = 1.0 / w.int_yaw_rad_s**2
    R = np.diag(1.0 / np.asarray(w.stick, float) ** 2)
    try:
        P = sla.solve_discrete_are(F, G, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise HeliSitlError(f"LQR design failed ({exc}); is the hover model stabilisable?") from exc
    K = np.linalg.solve(R + G.T @ P @ G, G.T @ P @ F)
    cl = np.linalg.eigvals(F - G @ K)
    if np.max(np.abs(cl)) >= 1.0:
        raise HeliSitlError(f"LQR closed loop not stable (max |pole| = {np.max(np.abs(cl)):.4f})")
    # Kalman filter on dx with measurements [pos; euler].
    C = np.zeros((6, n))
    C[:3, i_pos] = np.eye(3)
    C[3:, i_eul] = np.eye(3)
    qw = np.full(n, w.other_noise**2)
    qw[i_vel] = (w.accel_m_s2 * dt_s) ** 2
    for j, name in enumerate(model.state_names):
        if name.startswith("omega_B_rad_s"):
            qw[j] = (w.ang_accel_rad_s2 * dt_s) ** 2
    qw[i_pos] = (0.5 * w.accel_m_s2 * dt_s**2) ** 2
    W = np.diag(qw)
    V = np.diag([w.pos_noise_m**2] * 3 + [w.att_noise_rad**2] * 3)
    try:
        S = sla.solve_discrete_are(Ad.T, C.T, W, V)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise HeliSitlError(f"Kalman design failed ({exc}); is the hover model detectable?") from exc
    # Filter form: predicted covariance S; gain on the innovation at the update.
    L = S @ C.T @ np.linalg.inv(C @ S @ C.T + V)
    est = np.linalg.eigvals(Ad - Ad @ L @ C)
    return PilotDesign(model, w, dt_s, d, Ad, Bd, C, K, L, cl, est, i_pos, i_eul, i_vel)


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


# ---- numeric core of one pilot frame (numba: a few microseconds instead of ~100 numpy calls)

@njit(cache=True)
def _wrap1(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _kf_update(xhat, y, L, meas_idx):
    """xhat += L (y - xhat[meas_idx]), the yaw innovation (last) wrapped."""
    innov = np.empty(6)
    for i in range(6):
        innov[i] = y[i] - xhat[meas_idx[i]]
    innov[5] = _wrap1(innov[5])
    for i in range(xhat.shape[0]):
        s = 0.0
        for j in range(6):
            s += L[i, j] * innov[j]
        xhat[i] += s


@njit(cache=True)
def _law(dx, Kx, Ku, Kq, q, u_hist, u_trim, offsets, coll_cap, lo, hi, u_out):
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
def _control(xhat, ref_e, vref_e, pos_idx, vel_idx, Kx, Ku, Kq, q, u_hist, u_trim, offsets, coll_cap, lo, hi, u_out):
    """LQR law with the delay line and integrators; writes saturated sticks, returns True if any saturated."""
    dx = xhat.copy()
    for k in range(3):
        dx[pos_idx[k]] -= ref_e[k]
        dx[vel_idx[k]] -= vref_e[k]
    return _law(dx, Kx, Ku, Kq, q, u_hist, u_trim, offsets, coll_cap, lo, hi, u_out)


@njit(cache=True)
def _integrate(q, xhat, ref_e, pos_idx, yaw_idx, yaw_trim, dt):
    for k in range(3):
        q[k] += dt * (xhat[pos_idx[k]] - ref_e[k])
    q[3] += dt * _wrap1(xhat[yaw_idx] + yaw_trim)


@njit(cache=True)
def _predict(xhat, u_hist, acting_model, u_trim, Ad, Bd, delay, tmp):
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
def _stab_observe(xhat, pos_ned, eul, p0, psi_e, y_trim, L, meas_idx, y):
    """Measurement update: y = [R_E(psi_e) (pos - p0), roll, pitch, yaw - psi_e] - y_trim, then _kf_update."""
    c, s = math.cos(psi_e), math.sin(psi_e)
    dx, dy = pos_ned[0] - p0[0], pos_ned[1] - p0[1]
    y[0] = (c * dx + s * dy) - y_trim[0]            # frame E: NED turned by psi_e
    y[1] = (-s * dx + c * dy) - y_trim[1]
    y[2] = (pos_ned[2] - p0[2]) - y_trim[2]
    y[3] = eul[0] - y_trim[3]
    y[4] = eul[1] - y_trim[4]
    y[5] = (eul[2] - psi_e) - y_trim[5]
    _kf_update(xhat, y, L, meas_idx)


@njit(cache=True)
def _stab_control(xhat, q, psi_e, pos_sp, vel_sp, yaw_sp, att0, att1, use_att, hold_z, coll_sp, use_coll,
                  p0, i_pos, i_vel, i_eul, yaw_trim, Kx, Ku, Kq, u_hist, u_trim, zero4, cap, lo, hi, airborne,
                  dt, dx, u_out):
    """One law frame of :meth:`Stabiliser.control`: turn frame E to the heading set point, the error
    ``dx`` (attitude modes: no horizontal position feedback; ``hold_z`` False: none vertical), the
    LQR law (``_law``), the integrators. Writes ``u_out``; returns the new ``psi_e``."""
    dpsi = _wrap1(yaw_sp - psi_e)
    if dpsi != 0.0:                                   # Stabiliser._turn
        c, s = math.cos(dpsi), math.sin(dpsi)
        for k in range(2):
            idx = i_pos if k == 0 else i_vel
            x, y = xhat[idx[0]], xhat[idx[1]]
            xhat[idx[0]], xhat[idx[1]] = c * x + s * y, -s * x + c * y
        x, y = q[0], q[1]
        q[0], q[1] = c * x + s * y, -s * x + c * y
        xhat[i_eul[2]] = _wrap1(xhat[i_eul[2]] - dpsi)
        psi_e = _wrap1(psi_e + dpsi)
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
    saturated = _law(dx, Kx, Ku, Kq, q, u_hist, u_trim, zero4, cap, lo, hi, u_out)
    if use_coll:
        u_out[2] = min(max(coll_sp, 0.0), 1.0)
    if airborne and not saturated:
        # the horizontal integrators hold while the set point moves (no wind-up from the tracking lag)
        if not use_att and abs(vref0) + abs(vref1) < 0.05:
            q[0] += dt * dx[i_pos[0]]
            q[1] += dt * dx[i_pos[1]]
        if hold_z and not use_coll:
            q[2] += dt * dx[i_pos[2]]
        q[3] += dt * _wrap1(xhat[i_eul[2]] + yaw_trim)
    if not airborne:
        xhat[i_vel[0]] = 0.0
        xhat[i_vel[1]] = 0.0
    return psi_e


@dataclass(frozen=True)
class FlightPlan:
    """Speeds and heights of the pilot's manoeuvres (m, m/s, s)."""

    hover_height_m: float = 1.0
    climb_rate_m_s: float = 0.4
    descent_rate_m_s: float = 0.3
    speed_m_s: float = 0.5
    accel_m_s2: float = 0.4       # set-point moves accelerate and brake at this rate
    spool_s: float = 1.0          # collective ramp-up on the ground before the climb
    liftoff_height_m: float = 0.05
    landed_hold_s: float = 1.0     # skids down and still this long -> landed


class VirtualPilot:
    """Flies the helicopter from tracker readings; one :meth:`step` per 50 Hz frame.

    Parameters
    ----------
    design : PilotDesign
        Gains from :func:`design`.
    plan : FlightPlan, optional

    Notes
    -----
    The pilot keeps its own clock from the readings' time stamps (time_boot_ms),
    never the wall clock, so it flies the same at any speedup. Its filter works
    in a frame ``E`` whose origin is the first reading's position and whose x axis
    points along the first reading's heading.
    """

    def __init__(self, design: PilotDesign, plan: FlightPlan | None = None):
        self.d = design
        self.plan = plan or FlightPlan()
        m = design.model
        self.n = len(m.state_names)
        self.x_trim = np.asarray(m.x_trim, float)
        self.u_trim = np.asarray(m.u_trim, float)
        self.phase = "ground"
        self.offsets = np.zeros(4)  # roll, pitch, collective, yaw
        self.xhat = np.zeros(self.n)
        self.u_hist = np.tile(self.u_trim, (max(design.delay_frames, 1), 1))
        self.q = np.zeros(4)
        self.p0 = None            # NED origin of frame E
        self.psi_ref = None       # heading of frame E
        self.ref_e = np.zeros(3)  # set point in use (ramped), frame E
        self.vref_e = np.zeros(3)
        self.target_e = np.zeros(3)
        self.ref_speed = self.plan.speed_m_s
        self._v_ref = 0.0
        self.t_last = None
        self.t_phase = None
        self._still_since = None
        self.last_sticks = np.zeros(4)
        self._R = self._RT = self._R_psi = None
        # gain blocks, so each frame is a few small products (no concatenation)
        n, k = self.n, design.delay_frames * 4
        self._Kx = design.K[:, :n].copy()
        self._Ku = design.K[:, n:n + k].copy()
        self._Kq = design.K[:, n + k:].copy()
        self._Lp = design.L[:, :3].copy()
        self._y_trim = np.concatenate([self.x_trim[design.i_pos], self.x_trim[design.i_eul]])
        self._i_meas = np.ascontiguousarray(np.concatenate([design.i_pos, design.i_eul]), dtype=np.int64)
        self._y = np.empty(6)
        self._u = np.zeros(4)
        self._zero4 = np.zeros(4)
        self._xtmp = np.empty(self.n)

    # -- commands ---------------------------------------------------------
    def takeoff(self, height_m: float | None = None) -> None:
        """Start the take-off: spool up, climb to ``height_m`` above the ground, hold."""
        if height_m is not None:
            self.plan = replace(self.plan, hover_height_m=float(height_m))
        self._set_phase("takeoff")

    def goto(self, north_m: float, east_m: float, down_m: float, speed_m_s: float | None = None) -> None:
        """Move the hover set point to a NED position along a straight, speed-limited ramp."""
        self._require_reading()
        self.target_e = self._to_e(np.array([north_m, east_m, down_m], float))
        self.ref_speed = float(speed_m_s or self.plan.speed_m_s)
        self._set_phase("hold")

    def land(self) -> None:
        """Descend at the plan's rate until the skids are down and still."""
        self._set_phase("land")
        self._still_since = None

    def set_offsets(self, offsets: dict | None) -> None:
        """Excitation added to the sticks: ``{"roll", "pitch", "yaw", "heave"}``, normalised units."""
        o = offsets or {}
        self.offsets = np.array([o.get("roll", 0.0), o.get("pitch", 0.0), o.get("heave", 0.0), o.get("yaw", 0.0)], float)

    def _set_phase(self, phase):
        self.phase = phase
        self.t_phase = self.t_last

    def _require_reading(self):
        if self.p0 is None:
            raise HeliSitlError("the pilot has had no tracker reading yet")

    # -- frames -----------------------------------------------------------
    def _rot(self):
        if self._R is None or self._R_psi != self.psi_ref:
            c, s = math.cos(self.psi_ref), math.sin(self.psi_ref)
            self._R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # E -> NED
            self._RT = self._R.T.copy()
            self._R_psi = self.psi_ref
        return self._R

    def _to_e(self, p_ned):
        self._rot()
        return self._RT @ (p_ned - self.p0)

    def _to_ned(self, p_e):
        return self._rot() @ p_e + self.p0

    @property
    def setpoint_ned(self):
        """The NED position the pilot is holding now (None before the first reading)."""
        return None if self.p0 is None else self._to_ned(self.ref_e)

    @property
    def ground_z_m(self):
        """NED z of the ground under the skids, from the first reading."""
        return None if self.p0 is None else float(self.p0[2])

    def estimate(self) -> dict:
        """The filter's current estimate: NED position, velocity (m, m/s) and Euler angles (rad)."""
        if self.p0 is None:
            return {}
        d = self.d
        x = self.xhat + self.x_trim
        eul = x[d.i_eul].copy()
        eul[2] = _wrap(eul[2] + self.psi_ref)
        return {
            "pos_ned_m": self._to_ned(x[d.i_pos]),
            "vel_ned_m_s": self._rot() @ x[d.i_vel],
            "euler_rad": eul,
        }

    # -- run time ---------------------------------------------------------
    def step(self, t_s: float, pos_ned_m, euler_rad) -> dict:
        """Take one tracker reading and return the sticks to send.

        Parameters
        ----------
        t_s : float
            Time stamp of the reading (vehicle time_boot_ms / 1000), s.
        pos_ned_m : array_like (3,)
            LOCAL_POSITION_NED x, y, z, m.
        euler_rad : array_like (3,)
            ATTITUDE roll, pitch, yaw, rad.

        Returns
        -------
        dict
            Normalised sticks ``roll, pitch, yaw`` in -1..1 and ``collective`` in 0..1.
        """
        d, p = self.d, self.plan
        pos = np.asarray(pos_ned_m, float)
        eul = np.asarray(euler_rad, float)
        if self.p0 is None:
            self.p0 = pos.copy()
            self.psi_ref = float(eul[2])
            self.xhat[:] = 0.0
            self.xhat[d.i_pos] = -self.x_trim[d.i_pos]
            self.xhat[d.i_eul[:2]] = eul[:2] - self.x_trim[d.i_eul[:2]]
            self.xhat[d.i_eul[2]] = -self.x_trim[d.i_eul[2]]
            if self.t_phase is None:
                self.t_phase = t_s
        dt = d.dt_s if self.t_last is None else min(max(t_s - self.t_last, 1e-6), 1.0)
        self.t_last = t_s
        if self.t_phase is None:
            self.t_phase = t_s

        # Kalman measurement update (frame E, deviations from trim, yaw wrapped).
        y = self._y
        y[:3] = self._to_e(pos)
        y[3:] = eul
        y[5] -= self.psi_ref
        y -= self._y_trim
        _kf_update(self.xhat, y, d.L, self._i_meas)

        height = self.p0[2] - pos[2]
        airborne = height > p.liftoff_height_m
        self._advance_reference(t_s, dt, airborne)

        u = self._u
        if self.phase in ("ground", "landed"):
            u[:] = 0.0
            acting_model = self.u_trim  # resting on the skids: the ground cancels the net force
            self.xhat[d.i_vel] = 0.0
        else:
            cap = np.inf
            if self.phase == "takeoff" and not airborne:
                # Spool-up on the skids: the collective follows a ramp to just above
                # trim, so the lift-off is gentle whatever the filter thinks.
                frac = min(1.0, (t_s - self.t_phase) / max(p.spool_s, 1e-6))
                cap = self.u_trim[2] * (0.5 + 0.55 * frac)
            offsets = self.offsets if self.phase == "hold" else self._zero4
            saturated = _control(self.xhat, self.ref_e, self.vref_e, d.i_pos, d.i_vel, self._Kx, self._Ku, self._Kq,
                                 self.q, self.u_hist, self.u_trim, offsets, cap, STICK_LO, STICK_HI, u)
            # Integral action only in the air and not against a saturated stick.
            if airborne and not saturated:
                _integrate(self.q, self.xhat, self.ref_e, d.i_pos, int(d.i_eul[2]), float(self.x_trim[d.i_eul[2]]), dt)
            acting_model = u if airborne else self.u_trim
            if not airborne:
                self.xhat[d.i_vel[:2]] = 0.0
            if self.phase == "land" and self._landed(t_s, height):
                self._set_phase("landed")
                u[:] = 0.0

        # Kalman time update with the command acting over the next frame.
        _predict(self.xhat, self.u_hist, acting_model, self.u_trim, d.Ad, d.Bd, d.delay_frames, self._xtmp)
        self.last_sticks = u.copy()
        return {"roll": float(u[0]), "pitch": float(u[1]), "collective": float(u[2]), "yaw": float(u[3])}

    def _advance_reference(self, t_s, dt, airborne):
        p = self.plan
        before = self.ref_e.copy()
        if self.phase == "takeoff":
            goal = np.array([self.ref_e[0], self.ref_e[1], -p.hover_height_m])
            if t_s - self.t_phase >= p.spool_s:
                self.ref_e = _ramp(self.ref_e, goal, p.climb_rate_m_s * dt)
            if np.allclose(self.ref_e, goal):
                self.target_e = goal.copy()
                self._set_phase("hold")
        elif self.phase == "hold":
            # trapezoidal speed profile: accelerate, cruise, brake to stop at the target
            dist = float(np.linalg.norm(self.target_e - self.ref_e))
            v_brake = math.sqrt(2.0 * p.accel_m_s2 * dist)
            self._v_ref = min(self.ref_speed, self._v_ref + p.accel_m_s2 * dt, v_brake)
            self.ref_e = _ramp(self.ref_e, self.target_e, max(self._v_ref, 1e-3) * dt)
            if dist == 0.0:
                self._v_ref = 0.0
        elif self.phase == "land":
            # Aim a little below the ground so the skids are pressed down at the end.
            goal = np.array([self.ref_e[0], self.ref_e[1], 0.3])
            self.ref_e = _ramp(self.ref_e, goal, p.descent_rate_m_s * dt)
        self.vref_e = (self.ref_e - before) / dt

    def _landed(self, t_s, height) -> bool:
        vz = self.xhat[self.d.i_vel[2]]
        if height < 0.03 and abs(vz) < 0.1:
            if self._still_since is None:
                self._still_since = t_s
            return t_s - self._still_since >= self.plan.landed_hold_s
        self._still_since = None
        return False


def _ramp(cur, goal, step):
    delta = goal - cur
    dist = math.sqrt(float(delta @ delta))
    if dist <= step or dist == 0.0:
        return goal.copy()
    return cur + delta * (step / dist)


# --------------------------------------------------------------------------
# The onboard stabiliser: the same LQG, with a general set point.
# --------------------------------------------------------------------------

@dataclass
class Setpoint:
    """What the onboard stabiliser holds for one 50 Hz frame (NED, rad, normalised sticks).

    Attributes
    ----------
    pos_ned_m : ndarray (3,)
        Position to hold, NED from the origin of the local frame, m.
    vel_ned_m_s : ndarray (3,)
        Feed-forward velocity of the set point, m/s.
    yaw_rad : float
        Heading to hold, rad (NED, from north).
    att_rad : ndarray (2,) or None
        Roll and pitch to hold, rad, as offsets from the hover trim attitude; with
        it the horizontal position and velocity are not controlled (attitude modes).
    collective : float or None
        Collective stick 0..1 to fly directly (None: the controller's).
    hold_z : bool
        Control the height (False: no vertical feedback, e.g. STABILIZE).
    """

    pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0
    att_rad: np.ndarray | None = None
    collective: float | None = None
    hold_z: bool = True


class Stabiliser:
    """The virtual pilot's LQG as an onboard controller: Kalman filter always on, law on demand.

    One :meth:`observe` per tracker reading (50 Hz), then either :meth:`control`
    (the controller flies) or nothing (the sticks fly), then :meth:`predict`
    with the sticks that act over the next frame. The filter therefore runs in
    every mode, so the estimate is converged when a mode engages in flight.

    Frames: the design model is linearised at zero heading, so the controller
    works in a frame ``E`` turned by the heading set point (origin: the first
    reading, which is on the ground). When the heading set point changes, the
    estimate's horizontal vectors and integrators are turned with it.

    Parameters
    ----------
    design : PilotDesign
        Gains from :func:`design`.
    plan : FlightPlan, optional
        Spool-up time and lift-off height (the take-off's collective ramp).
    """

    def __init__(self, design: PilotDesign, plan: FlightPlan | None = None):
        self.d = design
        self.plan = plan or FlightPlan()
        m = design.model
        self.n = len(m.state_names)
        self.x_trim = np.asarray(m.x_trim, float)
        self.u_trim = np.asarray(m.u_trim, float)
        n, k = self.n, design.delay_frames * 4
        self._Kx = design.K[:, :n].copy()
        self._Ku = design.K[:, n:n + k].copy()
        self._Kq = design.K[:, n + k:].copy()
        self._y_trim = np.concatenate([self.x_trim[design.i_pos], self.x_trim[design.i_eul]])
        self._i_meas = np.ascontiguousarray(np.concatenate([design.i_pos, design.i_eul]), dtype=np.int64)
        self._y = np.empty(6)
        self._u = np.zeros(4)
        self._zero4 = np.zeros(4)
        self._xtmp = np.empty(self.n)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate; the next reading is the new origin (on the ground)."""
        self.xhat = np.zeros(self.n)
        self.u_hist = np.tile(self.u_trim, (max(self.d.delay_frames, 1), 1))
        self.q = np.zeros(4)
        self.p0 = None
        self.psi_e = 0.0
        self.spool_t_s = None

    # -- frame E -----------------------------------------------------------
    def _to_e(self, v_ned):
        c, s = math.cos(self.psi_e), math.sin(self.psi_e)
        return np.array([c * v_ned[0] + s * v_ned[1], -s * v_ned[0] + c * v_ned[1], v_ned[2]])

    def _to_ned(self, v_e):
        c, s = math.cos(self.psi_e), math.sin(self.psi_e)
        return np.array([c * v_e[0] - s * v_e[1], s * v_e[0] + c * v_e[1], v_e[2]])

    # -- run time ----------------------------------------------------------
    def observe(self, pos_ned_m, euler_rad) -> None:
        """Kalman measurement update with one tracker reading (NED position m, Euler angles rad)."""
        d = self.d
        pos = np.asarray(pos_ned_m, float)
        eul = np.asarray(euler_rad, float)
        if self.p0 is None:
            self.p0 = pos.copy()
            self.psi_e = float(eul[2])
            self.xhat[:] = 0.0
            self.xhat[d.i_pos] = -self.x_trim[d.i_pos]
            self.xhat[d.i_eul[:2]] = eul[:2] - self.x_trim[d.i_eul[:2]]
            self.xhat[d.i_eul[2]] = -self.x_trim[d.i_eul[2]]
        _stab_observe(self.xhat, pos, eul, self.p0, self.psi_e, self._y_trim, d.L, self._i_meas, self._y)

    def estimate(self) -> dict:
        """The filter's estimate: NED position (m, from the local origin), velocity (m/s), Euler angles (rad)."""
        d = self.d
        x = self.xhat + self.x_trim
        eul = x[d.i_eul].copy()
        eul[2] = _wrap(eul[2] + self.psi_e)
        return {"pos_ned_m": self._to_ned(x[d.i_pos]) + self.p0, "vel_ned_m_s": self._to_ned(x[d.i_vel]),
                "euler_rad": eul}

    def position_ned_m(self) -> np.ndarray:
        """The estimate's NED position alone (m, from the local origin): ``estimate()["pos_ned_m"]``, cheaper."""
        i = self.d.i_pos
        x0, x1, x2 = (self.xhat[i[0]] + self.x_trim[i[0]], self.xhat[i[1]] + self.x_trim[i[1]],
                      self.xhat[i[2]] + self.x_trim[i[2]])
        c, s = math.cos(self.psi_e), math.sin(self.psi_e)
        return np.array([c * x0 - s * x1 + self.p0[0], s * x0 + c * x1 + self.p0[1], x2 + self.p0[2]])

    @property
    def ground_z_m(self) -> float:
        """NED z of the first reading (the helicopter on its skids)."""
        return float(self.p0[2])

    def height_m(self) -> float:
        """Estimated height of the first reading's point above the ground, m."""
        return float(-(self.xhat[self.d.i_pos[2]] + self.x_trim[self.d.i_pos[2]]))

    def control(self, sp: Setpoint, dt_s: float, airborne: bool, spool_frac: float = 1.0) -> np.ndarray:
        """Sticks (roll, pitch, collective, yaw) that hold ``sp`` over the next frame.

        ``airborne`` enables the integrators; ``spool_frac`` (0..1) caps the
        collective on the skids along the take-off ramp (0.5 .. 1.05 of trim).
        Frame E turns to the heading set point first (the estimate's horizontal
        vectors and the integrators with it); in the attitude modes (``sp.att_rad``)
        the horizontal position and velocity errors are zero, without ``sp.hold_z``
        the vertical ones. The arithmetic is :func:`_stab_control`.
        """
        d = self.d
        cap = np.inf
        if not airborne and spool_frac < 1.0:
            cap = self.u_trim[2] * (0.5 + 0.55 * spool_frac)
        att = sp.att_rad
        u = self._u
        self.psi_e = _stab_control(
            self.xhat, self.q, float(self.psi_e), np.asarray(sp.pos_ned_m, float), np.asarray(sp.vel_ned_m_s, float),
            float(sp.yaw_rad), 0.0 if att is None else float(att[0]), 0.0 if att is None else float(att[1]),
            att is not None, bool(sp.hold_z), 0.0 if sp.collective is None else float(sp.collective),
            sp.collective is not None, self.p0, d.i_pos, d.i_vel, d.i_eul, float(self.x_trim[d.i_eul[2]]),
            self._Kx, self._Ku, self._Kq, self.u_hist, self.u_trim, self._zero4, cap, STICK_LO, STICK_HI,
            bool(airborne), float(dt_s), self._xtmp, u)
        return u.copy()

    def predict(self, sticks, on_ground: bool) -> None:
        """Kalman time update with the sticks acting over the next frame (on the ground: trim, at rest)."""
        d = self.d
        acting = self.u_trim if on_ground else np.asarray(sticks, float)
        if on_ground:
            self.xhat[d.i_vel] = 0.0
        _predict(self.xhat, self.u_hist, acting, self.u_trim, d.Ad, d.Bd, d.delay_frames, self._xtmp)


# --------------------------------------------------------------------------
# The design model from the flight model's linearisation (before flying only).
# --------------------------------------------------------------------------

def hover_model(params=None, stand: str = "free", hub_height_m: float | None = None) -> HoverModel:
    """Linearise the flight model about hover, with the normalised sticks as inputs.

    Uses :func:`sitl.trim.trim_hover` for the equilibrium and
    :func:`sitl.linearize.jacobians` (central differences of the model's state
    derivative, averaged fidelity) composed with the stick mapping's Jacobian. Only the dynamic states are kept: position,
    velocity, Euler angles and body rates, plus the collective-compliance states,
    the first-harmonic flybar tilt and the servo lags when those effects are on.
    This runs once, before flight; the pilot never touches the model while flying.

    Parameters
    ----------
    params : sitl.params.Params, optional
        Model parameters (default: the shipped file).
    stand : str
        Trim stand (``free`` for flight).
    hub_height_m : float, optional
        Hub height of the trim (default: trim_hover's, out of ground effect).
    """
    from sitl import layout as L
    from sitl.linearize import jacobians
    from sitl.params import load_params
    from sitl.servo import lagged_commands
    from sitl.sticks import sticks_to_commands
    from sitl.trim import trim_hover

    p = params if params is not None else load_params()
    trim = trim_hover(p, stand=stand, hub_height_m=hub_height_m)
    keep = [L.X_POS + i for i in range(3)] + [L.X_VEL + i for i in range(3)]
    keep += [L.X_EUL + i for i in range(3)] + [L.X_OMG + i for i in range(3)]
    names = list(POS + VEL + EUL) + [f"omega_B_rad_s[{i}]" for i in range(3)]
    if p.effect_enabled("collective_compliance"):
        keep += [L.X_TH0, L.X_TH0D]
        names += ["theta_o_rad", "theta_o_dot_rad_s"]
    if p.effect_enabled("flybar") and str(p.get("effects.flybar.model")) == "first_harmonic":
        keep += [L.X_BC, L.X_BS]
        names += ["beta_c_rad", "beta_s_rad"]
    if p.effect_enabled("servo_delay"):
        lagged = lagged_commands(p["effects.servo_delay.axes"])
        keep += [L.X_SERVO + i for i in lagged]
        names += [f"servo_cmd[{i}]" for i in lagged]
    x0 = np.asarray(trim.state, float).copy()
    s0 = np.array([trim.sticks[k] for k in STICKS], float)
    # The project's linearisation (df/dx, df/du with u the pilot commands), composed
    # with the Jacobian of the (affine) stick mapping, so the inputs are sticks.
    A_full, B_cmd = jacobians(p, trim, stand=stand, fidelity="averaged")
    J = np.zeros((4, 4))
    for j in range(4):
        sp, sm = s0.copy(), s0.copy()
        sp[j] += 0.5
        sm[j] -= 0.5
        J[:, j] = sticks_to_commands(dict(zip(STICKS, sp)), p) - sticks_to_commands(dict(zip(STICKS, sm)), p)
    A = A_full[np.ix_(keep, keep)]
    B = (B_cmd @ J)[keep, :]
    x_trim = x0[keep].copy()
    if stand != "heave":
        x_trim[:3] = 0.0  # in flight the set point, not the trim, fixes the position
    return HoverModel(A, B, tuple(names), x_trim, s0, source=f"sitl linearisation about hover ({stand})")



# --------------------------------------------------------------------------
# Stand pilot: one axis, as in the paper's identification sessions (Fig. 11).
# --------------------------------------------------------------------------

#: Per stand: (states kept in the design model, measured state, stick, tolerance of the
#: measured state for Bryson's rule, stick tolerance).
STAND_AXES = {
    "roll": (("euler_rad[0]", "omega_B_rad_s[0]", "beta_c_rad", "beta_s_rad"), "euler_rad[0]", "roll",
             math.radians(5.0), 0.08),
    "pitch": (("euler_rad[1]", "omega_B_rad_s[1]", "beta_c_rad", "beta_s_rad"), "euler_rad[1]", "pitch",
              math.radians(5.0), 0.08),
    "yaw": (("euler_rad[2]", "omega_B_rad_s[2]"), "euler_rad[2]", "yaw", math.radians(5.0), 0.15),
    "heave": (("pos_I_m[2]", "vel_I_m_s[2]", "theta_o_rad", "theta_o_dot_rad_s"), "pos_I_m[2]", "collective",
              0.05, 0.04),
}


@dataclass
class AxisDesign:
    """SISO LQG of one stand axis (see :func:`design_axis`)."""

    stand: str
    model: HoverModel
    measured: int
    stick: int
    dt_s: float
    Ad: np.ndarray
    Bd: np.ndarray
    K: np.ndarray
    L: np.ndarray
    closed_loop_poles: np.ndarray
    noise: float


def stand_model(params=None, stand: str = "roll") -> HoverModel:
    """Linearisation on a stand, restricted to the states of its axis (:data:`STAND_AXES`).

    On the heave stand the trim height is kept in ``x_trim`` (the stand pilot's set point).
    """
    if stand not in STAND_AXES:
        raise HeliSitlError(f"no stand {stand!r}; stands: {', '.join(STAND_AXES)}")
    full = hover_model(params, stand=stand)
    keep = [n for n in STAND_AXES[stand][0] if n in full.state_names]
    return full.reduced(keep)


def design_axis(model: HoverModel, stand: str, dt_s: float = FRAME_S, noise: float | None = None,
                weights: Weights | None = None) -> AxisDesign:
    """LQR with integral action and a Kalman filter for one stand axis.

    The measured state is the stand's angle (ATTITUDE) or height (LOCAL_POSITION_NED);
    the stick is that axis's. One frame of command delay is modelled, as in :func:`design`.
    """
    w = weights or Weights()
    names, meas_name, stick_name, tol, stick_tol = STAND_AXES[stand]
    i_m = model.index(meas_name)
    j_u = STICKS.index(stick_name)
    n = len(model.state_names)
    Ad, Bd_all = _zoh(np.asarray(model.A, float), np.asarray(model.B, float), dt_s)
    Bd = Bd_all[:, j_u:j_u + 1]
    # z = [dx (n); u_prev (1); q (1)]
    F = np.zeros((n + 2, n + 2))
    F[:n, :n] = Ad
    F[:n, n:n + 1] = Bd
    F[n + 1, i_m] = dt_s
    F[n + 1, n + 1] = 1.0
    G = np.zeros((n + 2, 1))
    G[n, 0] = 1.0
    Q = np.zeros((n + 2, n + 2))
    Q[i_m, i_m] = 1.0 / tol**2
    for j, nm in enumerate(model.state_names):
        if nm.startswith(("omega_B", "vel_I")):
            Q[j, j] = 1.0 / (8.0 * tol) ** 2
    Q[n + 1, n + 1] = 1.0 / (2.0 * tol) ** 2
    R = np.array([[1.0 / stick_tol**2]])
    P = sla.solve_discrete_are(F, G, Q, R)
    K = np.linalg.solve(R + G.T @ P @ G, G.T @ P @ F)
    cl = np.linalg.eigvals(F - G @ K)
    if np.max(np.abs(cl)) >= 1.0:
        raise HeliSitlError(f"stand {stand}: LQR closed loop not stable")
    if noise is None:
        noise = w.pos_noise_m if stand == "heave" else w.att_noise_rad
    C = np.zeros((1, n))
    C[0, i_m] = 1.0
    qw = np.full(n, w.other_noise**2)
    for j, nm in enumerate(model.state_names):
        if nm.startswith("omega_B"):
            qw[j] = (w.ang_accel_rad_s2 * dt_s) ** 2
        elif nm.startswith("vel_I"):
            qw[j] = (w.accel_m_s2 * dt_s) ** 2
    S = sla.solve_discrete_are(Ad.T, C.T, np.diag(qw), np.array([[noise**2]]))
    L = S @ C.T @ np.linalg.inv(C @ S @ C.T + noise**2)
    return AxisDesign(stand, model, i_m, j_u, dt_s, Ad, Bd, K, L, cl, noise)


class StandPilot:
    """Holds one stand axis at its trim (angle zero, or the heave stand's trim height).

    The other sticks stay at the stand trim. Excitation offsets on the stand's
    axis ride on top, so the helicopter stays near the operating point the
    linear identification assumes, as the paper's pilot did by hand.
    """

    def __init__(self, design: AxisDesign, ramp_s: float = 2.0):
        self.d = design
        self.u_trim = np.asarray(design.model.u_trim, float)
        self.x_trim = np.asarray(design.model.x_trim, float)
        self.n = len(design.model.state_names)
        self.xhat = np.zeros(self.n)
        self.u_prev = self.u_trim[design.stick]
        self.q = 0.0
        self.offset = 0.0
        self.ramp_s = ramp_s
        self.t0 = None
        self.ref = 0.0
        self.y0 = None
        self.active = False
        self.last_sticks = np.zeros(4)

    def set_offsets(self, offsets: dict | None) -> None:
        axis = "heave" if self.d.stand == "heave" else self.d.stand
        self.offset = float((offsets or {}).get(axis, 0.0))

    def start(self) -> None:
        """Spool up and start holding the axis."""
        self.active = True
        self.t0 = None

    def step(self, t_s: float, pos_ned_m, euler_rad) -> dict:
        d = self.d
        meas = float(pos_ned_m[2]) if d.stand == "heave" else float(euler_rad[("roll", "pitch", "yaw").index(d.stand)])
        if self.y0 is None:
            self.y0 = meas
            self.xhat[d.measured] = meas - self.x_trim[d.measured] if d.stand != "yaw" else 0.0
            self.psi0 = meas
        if d.stand == "yaw":
            meas = _wrap(meas - self.psi0)
        if not self.active:
            self.last_sticks = np.zeros(4)
            return dict(zip(STICKS, (0.0, 0.0, 0.0, 0.0)))
        if self.t0 is None:
            self.t0 = t_s
        frac = min(1.0, (t_s - self.t0) / self.ramp_s)
        y = meas - self.x_trim[d.measured]
        innov = y - self.xhat[d.measured]
        if d.stand == "yaw":
            innov = _wrap(innov)
        self.xhat = self.xhat + (d.L[:, 0] * innov)
        # Reference: zero deviation from trim (for heave, rise from the rest height to trim).
        if d.stand == "heave":
            ref = (self.y0 - self.x_trim[d.measured]) * (1.0 - frac)
        else:
            ref = 0.0
        dx = self.xhat.copy()
        dx[d.measured] -= ref
        z = np.concatenate([dx, [self.u_prev - self.u_trim[d.stick]], [self.q]])
        u_axis = self.u_trim[d.stick] + float(-(d.K @ z)[0]) + (self.offset if frac >= 1.0 else 0.0)
        sticks = self.u_trim.copy()
        if frac < 1.0 and d.stand != "heave":
            sticks[2] = self.u_trim[2] * frac  # spool the collective up on the stand
        sticks[d.stick] = u_axis
        sticks = np.clip(sticks, STICK_LO, STICK_HI)
        if frac >= 1.0 and np.isclose(sticks[d.stick], u_axis):
            self.q += d.dt_s * dx[d.measured]
        # time update with the command that acts next frame
        self.xhat = d.Ad @ self.xhat + d.Bd[:, 0] * (self.u_prev - self.u_trim[d.stick])
        self.u_prev = sticks[d.stick]
        self.last_sticks = sticks
        return dict(zip(STICKS, (float(v) for v in sticks)))
