"""Step 1, the replay: the flight cut into horizons (:func:`prepare`), each horizon's initial state fitted to the
readings (Levenberg-Marquardt with the sensitivities of one per-frame linearisation) and the model replayed from it
(:func:`replay`). The compiled kernels that loop the simulator's integrator are in
:mod:`sysid.discrepancy.kernels`."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sitl import layout as L
from sitl.errors import SimulationError
from sitl.params import Params, kernel_vector
from sitl.sticks import commands_to_sticks
from sysid import shooting
from sysid.discrepancy.data import FRAME_S, DiscrepancyError, FlightData
from sysid.discrepancy.kernels import N_RIGID, linearize_horizon, propagate_sensitivity, simulate_horizon, simulate_many
from sysid.discrepancy.options import CH_INDEX, CHANNELS, Options
from sysid.shooting import body_rates, local_fit, subset

__all__ = ["Prepared", "REPLAY_PARTS", "ReplayResult", "active_channels", "fit_initial_states", "heldout_state",
           "hover_collective_stick", "initial_guess", "linearize_all", "measured_h", "measurement_offset", "prepare",
           "replay", "replay_heldout", "replay_part", "sampled_mask", "simulate", "smooth", "split_parts", "subset",
           "with_model"]


@dataclass
class Prepared:
    """The flight cut into horizons, on the model's input and output conventions."""

    data: FlightData
    params: Params
    U: np.ndarray          # (N, 4) pilot commands
    Ymeas: np.ndarray      # (N, 6) measured outputs, z shifted so that the ground is at z = 0
    K0: np.ndarray         # (h,) first frame of each horizon
    n: int                 # frames per horizon
    train: np.ndarray      # (h,) bool
    sigma: np.ndarray      # (6,) nominal tracker noise per output (from [sensors])
    dt: float
    n_sub: int
    z_shift_m: float
    options: Options
    active: np.ndarray | None = None   # (6,) bool, OUTPUT_CHANNELS order: channels the log measures
    attitude_only: bool = False
    output_offset: np.ndarray | None = None   # (6,) what the model's tracker adds to the outputs (sensor_bias)
    ground_std_m: float = 0.0   # standard error of the ground height the z readings are shifted by (ground_height)
    #: (6,) least noise floor per output: the accuracy of an estimator's outputs (an autopilot's EKF attitude and
    #: position carry no white noise to measure their floor by), from the log (FlightData.meta["estimator_floor"])
    floor: np.ndarray | None = None


def measurement_offset(params: Params) -> np.ndarray | None:
    """The constant the tracker of ``params`` adds to the replayed outputs (x, y, z m; roll, pitch, yaw rad):
    the effect sensor_bias (position offset and attitude bias, as sitl.sensors adds them), else None."""
    if not params.effect_enabled("sensor_bias"):
        return None
    b = "effects.sensor_bias."
    return np.array([params[b + "offset_north_m"], params[b + "offset_east_m"], params[b + "offset_down_m"],
                     math.radians(params[b + "roll_bias_deg"]), math.radians(params[b + "pitch_bias_deg"]),
                     math.radians(params[b + "yaw_bias_deg"])])


def with_model(prep: Prepared, params: Params) -> Prepared:
    """``prep`` on the input and output conventions of ``params``: the commands through its stick mapping, the
    readings compared with its tracker (sensor_bias)."""
    return replace(prep, U=prep.data.commands(params), output_offset=measurement_offset(params))


def prepare(data: FlightData, params: Params, options: Options | None = None) -> Prepared:
    """Cut ``data`` into horizons where the helicopter is airborne and the rotor runs."""
    opt = options or Options()
    if not isinstance(data, FlightData):
        raise DiscrepancyError("data must be a FlightData")
    U = data.commands(params)
    Y = data.measured().copy()
    cg_h = params["ground.cg_height_landed_m"]
    n = int(round(opt.horizon_s / FRAME_S))
    if n < 10:
        raise DiscrepancyError("horizon_s must be at least 0.2 s")
    attitude_only = not data.has_position
    if attitude_only:
        # No position: a constant pseudo-reading with a weak weight (a prior on the translation the attitude
        # hardly sees), out of ground effect; airborne = armed with the collective near hover for a while.
        Y[:, 0:2] = 0.0
        Y[:, 2] = -(cg_h + opt.pseudo_height_m)
        z_shift = 0.0
        airborne = data.armed & (data.sticks[:, 2] >= opt.airborne_collective_fraction * hover_collective_stick(params))
        run = np.zeros(data.n, int)
        for k in range(data.n):
            run[k] = run[k - 1] + 1 if airborne[k] and k else int(airborne[k])
        lift = int(round(opt.liftoff_s / FRAME_S))
        ok_frame = airborne & (run > lift)
        gate = "armed, collective stick at least {:g} x hover for {:g} s".format(opt.airborne_collective_fraction,
                                                                                  opt.liftoff_s)
    else:
        ground_z, ground_std = ground_height(data, Y[:, 2], params["sensors.position_noise_m"])
        z_shift = -cg_h - ground_z
        Y[:, 2] += z_shift
        height = -Y[:, 2] - cg_h
        ok_frame = data.armed & (smooth(height, 13) > opt.min_height_m)
        gate = "armed and above the ground"
    K0 = []
    for k0 in range(max(opt.pre_roll_frames, 6), data.n - n - 6, n):
        if (data.armed[k0 - opt.pre_roll_frames:k0 + n].all()
                and ok_frame[k0 - (opt.pre_roll_frames if attitude_only else 0):k0 + n].all()
                and np.abs(Y[k0:k0 + n, 3:5]).max() < opt.max_tilt_rad
                and data.sampled[k0:k0 + n].sum() >= max(n // 6, 3)):
            K0.append(k0)
    K0 = np.array(K0, np.int64)
    if K0.size < 4 and data.sampled.mean() < 1.0 / 6.0:
        gate += f", with an attitude sample on a sixth of the frames (this log: {100 * data.sampled.mean():.0f} %)"
    if K0.size < 4:
        raise DiscrepancyError(
            f"only {K0.size} airborne horizon(s) of {opt.horizon_s:g} s in the flight; the workflow needs at least 4 "
            f"(is the helicopter flying, {gate}?)")
    block = np.arange(K0.size) // max(1, opt.block_horizons)
    train = (block % 2) == 0
    if train.all() or not train.any():
        train = np.arange(K0.size) % 2 == 0
    sig_p = opt.pseudo_position_sigma_m if attitude_only else params["sensors.position_noise_m"]
    sig_a = math.radians(params["sensors.attitude_noise_deg"])
    sigma = np.array([sig_p] * 3 + [sig_a] * 3)
    sigma = np.maximum(sigma, np.array([1e-4] * 3 + [1e-4] * 3))
    dt = float(params["sim.dt_averaged_s"])
    active = np.array([not attitude_only] * 3 + [True] * 3)
    est = data.meta.get("estimator_floor")
    floor = None if not est else np.array([est["position_m"]] * 3 + [math.radians(est["attitude_deg"])] * 3)
    return Prepared(data, params, U, Y, K0, n, train, sigma, dt, int(round(FRAME_S / dt)), z_shift, opt,
                    active, attitude_only, measurement_offset(params), 0.0 if attitude_only else ground_std, floor)


#: Frames of the smoothing window whose lowest point is the ground when a log does not start at rest.
GROUND_WINDOW_FRAMES = 13
#: A take-off from the log's first frame (:func:`ground_height`): the collective stick raised by this much (of
#: its 0..1 range) while below this fraction of the log's median collective stick.
TAKEOFF_STICK_RISE = 0.05
TAKEOFF_STICK_FRACTION = 0.9


def ground_height(data: FlightData, z_m: np.ndarray, noise_m: float) -> tuple[float, float]:
    """The tracker's z of the skids' resting height (m, down), and its standard error (m).

    The resting frames before take-off, from the log's start up to the lift-off: their median, whose standard
    error is 1.2533 noise / sqrt(N) for white noise. At rest: disarmed, or the collective stick below 0.2, or, in
    a log that starts at its lowest point, a take-off: the collective stick raised from the first frame by
    :data:`TAKEOFF_STICK_RISE` or more while still below :data:`TAKEOFF_STICK_FRACTION` of the log's median
    collective stick (a pilot, the virtual ones too, raises the collective over a second or more before the
    skids leave the ground; in still air the helicopter cannot lift off well below its hover collective, which
    the median of a flight is close to; a log that starts hovering holds its stick level). In a
    strong wind the helicopter lifts off earlier (translational lift: at 6 m/s, half a second before the stick
    reaches 0.2); the run ends where the height smoothed over :data:`GROUND_WINDOW_FRAMES` frames has risen more
    than three of its standard errors above the median of the first 13. A log that does not start at rest
    (fewer than 5 frames): the lowest point of the height smoothed over :data:`GROUND_WINDOW_FRAMES` frames, with
    the standard error of one such mean, noise / sqrt(13) (the lowest of many windows leans low by about that
    much again). The default model has the ground effect on, so this error is one error in the hub height of
    every horizon of the flight (docs/discrepancy.md, "The ground height");
    :func:`sysid.discrepancy.workflow.refine_on_long_horizons` carries it into a named effect's sigma.
    """
    w = GROUND_WINDOW_FRAMES
    se_w = noise_m / math.sqrt(w)
    col = data.sticks[:, 2]
    n_rest = _leading_run((~data.armed) | (col < 0.2))   # the resting run from the log's start
    if n_rest < 5:
        zs = smooth(z_m, w)
        if z_m.size >= w and float(np.max(zs)) - float(np.median(z_m[:w])) <= 3.0 * se_w:
            # the log starts at its lowest point: on the skids while the collective comes up towards the hover
            n_up = _leading_run((~data.armed) | (col < TAKEOFF_STICK_FRACTION * float(np.median(col[data.armed]))))
            if n_up >= 5 and float(np.max(col[:n_up]) - col[0]) >= TAKEOFF_STICK_RISE:
                n_rest = n_up
        if n_rest < 5:
            return float(np.max(zs)), se_w
    risen = np.flatnonzero(np.median(z_m[:min(n_rest, w)]) - smooth(z_m[:n_rest], w) > 3.0 * se_w)
    n_rest = max(int(risen[0]), 5) if risen.size else n_rest
    return float(np.median(z_m[:n_rest])), 1.2533 * noise_m / math.sqrt(n_rest)


def _leading_run(mask: np.ndarray) -> int:
    """How many frames from the start ``mask`` holds for."""
    return int(np.argmin(mask)) if not mask.all() else mask.size


def hover_collective_stick(params: Params) -> float:
    """The model's hover collective stick (0..1): the attitude-only airborne rule's reference."""
    from sitl.trim import trim_hover

    try:
        return float(commands_to_sticks(trim_hover(params).commands, params)["collective"])
    except SimulationError:  # a model without a hover trim (it does not converge): fall back to mid-stick
        return 0.5


def sampled_mask(prep: Prepared, idx=None) -> np.ndarray:
    """(h, n) bool: frames of each horizon that carry an attitude sample of the log's own."""
    K0 = prep.K0 if idx is None else prep.K0[idx]
    return np.stack([prep.data.sampled[k0:k0 + prep.n] for k0 in K0]) if len(K0) else np.zeros((0, prep.n), bool)


def active_channels(prep: Prepared) -> tuple:
    act = prep.active if prep.active is not None else np.ones(6, bool)
    return tuple(c for c in CHANNELS if act[CH_INDEX[c]])


def smooth(y, w):
    k = np.ones(w) / w
    pad = np.pad(np.asarray(y, float), (w // 2, w // 2), mode="edge")
    return np.convolve(pad, k, mode="valid")


def initial_guess(prep: Prepared) -> np.ndarray:
    """Rigid-body states at the horizon starts from local quadratic fits to the readings
    (:func:`sysid.shooting.local_fit`; body rates by eq. 1)."""
    off = prep.output_offset if prep.output_offset is not None else 0.0   # the model's tracker offset removed
    val, slope = local_fit(prep.Ymeas - off, prep.K0)
    X0 = np.zeros((prep.K0.size, N_RIGID))
    X0[:, 0:3] = val[:, :3]
    X0[:, 3:6] = slope[:, :3]
    X0[:, 6:9] = val[:, 3:]
    X0[:, 9:12] = body_rates(val[:, 3:], slope[:, 3:])  # eq. (1)
    return X0


def measured_h(prep: Prepared, idx=None) -> np.ndarray:
    K0 = prep.K0 if idx is None else prep.K0[idx]
    return np.stack([prep.Ymeas[k0:k0 + prep.n] for k0 in K0])


@dataclass
class ReplayResult:
    """Multiple-shooting replay of one model on the prepared horizons."""

    kp: np.ndarray
    X0: np.ndarray        # (h, 12) fitted initial states
    Y: np.ndarray         # (h, n, 6) replayed outputs
    ok: np.ndarray        # (h,) horizon converged and finite
    Sx: np.ndarray        # (h, n, 6, 12) output sensitivities to the initial state
    Phi: np.ndarray | None = None
    Gam: np.ndarray | None = None
    X: np.ndarray | None = None   # (h, n, N_STATE) replayed states (for the library)

    def residual(self, prep: Prepared) -> np.ndarray:
        return measured_h(prep) - self.Y


#: A batch of horizons handed an executor (:func:`simulate`, :func:`linearize_all`) is split into this many parts
#: when it has at least SPLIT_MIN_HORIZONS; every horizon is computed on its own, so the result is the same as in
#: one piece. Only calls from the workflow's own thread take an executor (a candidate's fit inside the executor
#: runs its horizons in one piece: a job that waits for jobs behind it on the same workers could wait forever).
SPLIT_PARTS = 2
SPLIT_MIN_HORIZONS = 8


def split_parts(n: int, executor, min_n: int = SPLIT_MIN_HORIZONS) -> list | None:
    """The parts (index arrays) of ``n`` horizons to map over ``executor``, or None: in one piece (no executor, or
    fewer than ``min_n`` horizons)."""
    if executor is None or n < min_n:
        return None
    return [p for p in np.array_split(np.arange(n), SPLIT_PARTS) if p.size]


def _simulate_part(job):
    """:func:`simulate_many` of one part (picklable job: its arguments)."""
    return simulate_many(*job)


def simulate(prep, kp, X0, idx=None, executor=None):
    """Replay ``kp`` on horizons ``idx`` (all: None) from initial states ``X0``: outputs (h, n, 6) and ok (h,).
    ``executor``: the horizons go through its ``map`` in parts (:data:`SPLIT_PARTS`)."""
    K0 = prep.K0 if idx is None else prep.K0[idx]
    rest = (prep.n, prep.U, kp, prep.dt, prep.n_sub, prep.options.pre_roll_frames)
    parts = split_parts(len(K0), executor)
    if parts is None:
        Y, ok = simulate_many(X0, K0, *rest)
    else:
        done = list(executor.map(_simulate_part, [(X0[p], K0[p]) + rest for p in parts]))
        Y, ok = np.concatenate([d[0] for d in done]), np.concatenate([d[1] for d in done])
    if prep.output_offset is not None:
        Y = Y + prep.output_offset
    return Y, ok


def fit_initial_states(prep, kp, X0, Sx, iterations, idx=None, executor=None):
    """Levenberg-Marquardt on the horizon initial states of ``kp`` with fixed sensitivities
    (:func:`sysid.shooting.fit_initial_states` on horizons ``idx``, weights 1 / the tracker noise); a horizon
    whose next step would lower its cost by less than ``options.fit_min_decrease`` (linearised) is not replayed
    again. ``executor``: the replays' (:func:`simulate`)."""
    hz = np.arange(X0.shape[0]) if idx is None else np.asarray(idx)
    Ym = measured_h(prep, idx)
    return shooting.fit_initial_states(lambda X, rows: simulate(prep, kp, X, hz[rows], executor),
                                       lambda Y, rows: Ym[rows] - Y, 1.0 / prep.sigma, X0, Sx, iterations,
                                       prep.options.fit_min_decrease)


def _lin_substeps(prep, kp) -> int:
    """RK4 steps per frame for the sensitivities: half the replay's, unless a fast mode needs them all.

    Sensitivities only steer the Levenberg-Marquardt steps and the elimination of the
    initial states; the residuals always come from the full-resolution replay.
    """
    n = max(1, prep.n_sub // 2)
    h = FRAME_S / n
    fast = 0.0
    if kp[L.KERNEL_INDEX["servo_on"]] > 0.5:
        fast = max(fast, 1.0 / kp[L.KERNEL_INDEX["servo_tau_s"]])
    if kp[L.KERNEL_INDEX["compliance_on"]] > 0.5:
        fast = max(fast, math.sqrt(kp[L.KERNEL_INDEX["K6_per_s2"]]), kp[L.KERNEL_INDEX["K5_per_s"]])
    return n if fast * h < 1.0 else prep.n_sub


def _linearize_part(job):
    """:func:`linearize_all` of one part (picklable job: (prep, kp, X0, idx, with_gam))."""
    return linearize_all(*job)


def linearize_all(prep, kp, X0, idx=None, with_gam=False, executor=None):
    """Phi, Gam and states along each horizon; Sx from them. ``executor``: the horizons go through its ``map`` in
    parts (:data:`SPLIT_PARTS`)."""
    parts = split_parts(prep.K0.size if idx is None else len(idx), executor)
    if parts is not None:
        hz = np.arange(prep.K0.size) if idx is None else np.asarray(idx)
        done = list(executor.map(_linearize_part, [(prep, kp, X0[p], hz[p], with_gam) for p in parts]))
        return tuple(np.concatenate([d[j] for d in done]) for j in range(4))
    K0 = prep.K0 if idx is None else prep.K0[idx]
    h, n = len(K0), prep.n
    Phi = np.zeros((h, n - 1, N_RIGID, N_RIGID))
    Gam = np.zeros((h, n - 1, N_RIGID, 6))
    Sx = np.zeros((h, n, 6, N_RIGID))
    Xs = np.zeros((h, n, L.N_STATE))
    F0 = np.zeros((n - 1, 6, 1))
    n_lin = _lin_substeps(prep, kp)
    for i, k0 in enumerate(K0):
        _, X, ok = simulate_horizon(X0[i], prep.U, k0, n, kp, prep.dt, prep.n_sub, prep.options.pre_roll_frames)
        if not ok:
            X = np.nan_to_num(X)
            Phi[i] = np.eye(N_RIGID)
            Gam[i] = 0.0
        else:
            Phi[i], Gam[i] = linearize_horizon(X, prep.U, k0, kp, prep.dt * prep.n_sub / n_lin, n_lin, with_gam)
        Sx[i], _ = propagate_sensitivity(Phi[i], Gam[i], F0)
        Xs[i] = X
    return Phi, Gam, Sx, Xs


def replay(prep: Prepared, params: Params, X0_start=None, Sx=None, iterations=None, executor=None) -> ReplayResult:
    """Fit the horizon initial states of ``params`` and replay it (step 1 of the workflow).

    The output sensitivities come from one per-frame linearisation along the start
    trajectory (``Sx`` may be passed to reuse an earlier one); the Levenberg-Marquardt
    iterations then only need replays. The per-frame matrices for the library are
    computed later, on the horizons that need them (:func:`sparse_regression`).
    ``executor``: the horizons go through its ``map`` in :data:`REPLAY_PARTS` parts (every horizon is fitted on
    its own, so the result is the same as without).
    """
    kp = kernel_vector(params)
    opt = prep.options
    X0 = initial_guess(prep) if X0_start is None else X0_start.copy()
    iterations = opt.gn_iterations + 2 if iterations is None else iterations
    parts = np.array_split(np.arange(prep.K0.size), REPLAY_PARTS if executor is not None else 1)
    jobs = [(prep, kp, X0[i], None if Sx is None else Sx[i], i, iterations) for i in parts if i.size]
    done = list((executor.map if executor is not None else map)(replay_part, jobs))
    X0, Y, ok, Sx = (np.concatenate([d[j] for d in done]) for j in range(4))
    return ReplayResult(kp, X0, Y, ok, Sx)


#: Parts of a replay's horizons mapped over the workflow's executor (:func:`replay`).
REPLAY_PARTS = 4


def replay_part(job):
    """:func:`replay` on the horizons ``idx`` (picklable job: (prep, kp, X0, Sx or None, idx, iterations)):
    X0, Y, ok, Sx of those horizons."""
    prep, kp, X0, Sx, idx, iterations = job
    if Sx is None:
        _, _, Sx, _ = linearize_all(prep, kp, X0, idx)
    X0, Y, ok = fit_initial_states(prep, kp, X0, Sx, iterations, idx)
    return X0, Y, ok, Sx


def replay_heldout(prep: Prepared, params: Params, executor=None) -> ReplayResult:
    """:func:`replay` of the held-out horizons only (the training ones are left out: ``ok`` False, outputs NaN).

    Every horizon is fitted on its own, so the held-out horizons' results are :func:`replay`'s, and what is computed
    from them alone (:func:`~sysid.discrepancy.scoring.compare_models`,
    :func:`~sysid.discrepancy.fit.evaluate_model` on held-out horizons) is the same."""
    te = np.flatnonzero(~prep.train)
    part = replay(replace(prep, K0=prep.K0[te], train=prep.train[te]), params, executor=executor)
    h, n = prep.K0.size, prep.n
    X0, Y, ok, Sx = initial_guess(prep), np.full((h, n, 6), np.nan), np.zeros(h, bool), np.zeros((h, n, 6, N_RIGID))
    X0[te], Y[te], ok[te], Sx[te] = part.X0, part.Y, part.ok, part.Sx
    return ReplayResult(part.kp, X0, Y, ok, Sx)


def heldout_state(data: FlightData, params: Params, options: Options, horizon_s: float, executor=None):
    """(prep, base) of ``horizon_s`` horizons with only the held-out horizons replayed (:func:`replay_heldout`), for
    the before/after report of a named effect (:func:`~sysid.discrepancy.scoring.compare_models`); None when the
    flight has too few."""
    try:
        ph = prepare(data, params, replace(options, horizon_s=horizon_s))
    except DiscrepancyError:
        return None
    return ph, replay_heldout(ph, params, executor)
