"""The LQG design of the helicopter's controllers, on the flight model's linearisation about hover.

The design model is :class:`HoverModel`: continuous ``dx/dt = A dx + B du`` about
the hover trim ``(x_trim, u_trim)``, with the inputs in normalised sticks
``(roll, pitch, collective, yaw)``, the state containing at least the NED
position, velocity, the Euler angles (names ``pos_I_m[0..2]``,
``vel_I_m_s[0..2]``, ``euler_rad[0..2]``) and whatever else the model carries
(body rates, flybar, collective compliance, servo lags...). :func:`hover_model`
makes it from :mod:`sitl` (trim, Jacobians, stick mapping).

:func:`design` computes the gains that the virtual pilot (:mod:`control.pilot`)
and the onboard stabiliser (:mod:`control.stabiliser`) fly with: a discrete LQR
with integral action on the position and heading errors, and a steady-state
Kalman filter on the same linear model that estimates velocities, body rates and
the rotor states from the noisy position and attitude, with the noise levels of
the parameter file's ``[sensors]``. Weights follow Bryson's rule from stated
tolerances (:class:`Weights`), not tuning to a particular seed.

The stand pilots' single-axis designs (:func:`stand_model`, :func:`design_axis`,
:data:`STAND_AXES`) are here too. Pure maths, run once before flight: no I/O, no
clock, deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg as sla

from sitl import layout
from sitl.errors import HeliSitlError
from sitl.linearize import jacobians
from sitl.params import load_params
from sitl.sensors import FRAME_S
from sitl.servo import lagged_commands
from sitl.sticks import sticks_to_commands
from sitl.trim import trim_hover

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


def reset_estimate(xhat: np.ndarray, d, x_trim: np.ndarray, euler_rad: np.ndarray) -> None:
    """A filter's start, in place, for a design ``d`` (its ``i_pos`` and ``i_eul`` state indices): at the local
    origin (the first fix) and on the first heading, with the roll and pitch of the first reading; every other
    deviation from trim zero. The pilot and the stabiliser start their filters alike."""
    xhat[:] = 0.0
    xhat[d.i_pos] = -x_trim[d.i_pos]
    xhat[d.i_eul[:2]] = euler_rad[:2] - x_trim[d.i_eul[:2]]
    xhat[d.i_eul[2]] = -x_trim[d.i_eul[2]]


def _zoh(A, B, dt):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def design(model: HoverModel, weights: Weights | None = None, dt_s: float = FRAME_S,
           delay_frames: int = 1) -> PilotDesign:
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


# --------------------------------------------------------------------------
# The design model from the flight model's linearisation (before flying only).
# --------------------------------------------------------------------------

def hover_model(params=None, stand: str = "free", hub_height_m: float | None = None) -> HoverModel:
    """Linearise the flight model about hover, with the normalised sticks as inputs.

    Uses :func:`sitl.trim.trim_hover` for the equilibrium and
    :func:`sitl.linearize.jacobians` (central differences of the model's state
    derivative, averaged fidelity) composed with the stick mapping's Jacobian. Only the dynamic
    states are kept: position, velocity, Euler angles and body rates, plus the collective-compliance states,
    the first-harmonic flybar tilt, the servo lags (``servo_delay``) and the servo positions and
    rates (``servo_dynamics``, linear about hover: its rate limits are not reached there) when those
    effects are on. The rotor speed (``rotor_speed``) is left out: the design takes it at its hover
    trim, where the governor holds it.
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
    p = params if params is not None else load_params()
    trim = trim_hover(p, stand=stand, hub_height_m=hub_height_m)
    keep = [layout.X_POS + i for i in range(3)] + [layout.X_VEL + i for i in range(3)]
    keep += [layout.X_EUL + i for i in range(3)] + [layout.X_OMG + i for i in range(3)]
    names = list(POS + VEL + EUL) + [f"omega_B_rad_s[{i}]" for i in range(3)]
    if p.effect_enabled("collective_compliance"):
        keep += [layout.X_TH0, layout.X_TH0D]
        names += ["theta_o_rad", "theta_o_dot_rad_s"]
    if p.effect_enabled("flybar") and str(p.get("effects.flybar.model")) == "first_harmonic":
        keep += [layout.X_BC, layout.X_BS]
        names += ["beta_c_rad", "beta_s_rad"]
    if p.effect_enabled("servo_delay"):
        lagged = lagged_commands(p["effects.servo_delay.axes"])
        keep += [layout.X_SERVO + i for i in lagged]
        names += [f"servo_cmd[{i}]" for i in lagged]
    if p.effect_enabled("servo_dynamics"):
        # The four servo loops (2nd-order, position and rate): below the rate limit, as at hover, they are
        # linear, and the sticks reach the swashplate only through them, so the design must carry them.
        keep += [layout.X_SPOS + i for i in range(4)] + [layout.X_SRATE + i for i in range(4)]
        names += [f"servo_pos[{i}]" for i in range(4)] + [f"servo_rate[{i}]" for i in range(4)]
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
        J[:, j] = (sticks_to_commands(dict(zip(STICKS, sp, strict=True)), p)
                   - sticks_to_commands(dict(zip(STICKS, sm, strict=True)), p))
    A = A_full[np.ix_(keep, keep)]
    B = (B_cmd @ J)[keep, :]
    x_trim = x0[keep].copy()
    if stand != "heave":
        x_trim[:3] = 0.0  # in flight the set point, not the trim, fixes the position
    return HoverModel(A, B, tuple(names), x_trim, s0, source=f"sitl linearisation about hover ({stand})")


# --------------------------------------------------------------------------
# Stand pilots: one axis, as in the paper's identification sessions (Fig. 11).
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
