"""Batch physics: N helicopters stepped in one compiled call, parallel over helicopters.

:func:`integrate_batch` runs :func:`sitl.dynamics.integrate` (the kernel every
:class:`~sitl.simulator.Simulator` uses) on each row of packed arrays, in a numba
``prange`` loop, so the N helicopters share nothing but the call: each has its own
state, commands, kernel parameters (dispersed airframes), disturbance, contact state
and event buffer. Because the per-helicopter arithmetic is the very same compiled
function, a batch of N is identical to N separate simulators (the tests check it
to 1e-12; in practice the results are bit-identical).

:func:`step_simulators` is the convenient form: it gathers a list of simulators into
the packed arrays, steps them together and hands each its state, events and clock
back through the simulator's own bookkeeping (:meth:`Simulator._after_integrate`).
All simulators of one call must share fidelity, stand and physics step.

Pure and deterministic: no I/O, no clock, no random numbers (sensor noise stays in
each simulator's own generator).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sitl.dynamics import integrate
from sitl.errors import ParamError

#: Event rows kept per helicopter and call (as :class:`~sitl.simulator.Simulator`).
EVENTS_PER_CALL = 16


@njit(cache=True, parallel=True)
def integrate_batch(X, U, KP, fidelity, stand, armed, DIST, dt, n_steps, contact, landed, events, n_events, aux):
    """Advance every row of ``X`` in place by ``n_steps`` RK4 steps of ``dt`` seconds.

    Parameters
    ----------
    X : (N, N_STATE) float array
        Packed states (:data:`sitl.layout.STATE_FIELDS`), updated in place.
    U : (N, 4) float array
        Pilot commands (delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg).
    KP : (N, N_KERNEL) float array
        Kernel parameter vectors (:func:`sitl.params.kernel_vector`), one per helicopter.
    fidelity, stand : int
        Codes of :mod:`sitl.layout`, shared by the batch.
    armed : (N,) int array
        0/1 per helicopter.
    DIST : (N, 6) float array
        External body moment (N m) then force (N) per helicopter.
    dt : float
        Physics step, s.
    n_steps : int
    contact : int
        1 if the skid contact is active (free flight, heave stand).
    landed : (N, 1) int array
        Contact state per helicopter, updated in place.
    events : (N, k, 3) float array
        Event rows per helicopter (see :func:`sitl.dynamics.integrate`).
    n_events : (N,) int array
        Receives the number of events written per helicopter.
    aux : (N, N_AUX) float array
        Auxiliary outputs at each final state.
    """
    for i in prange(X.shape[0]):
        n_events[i] = integrate(X[i], U[i], KP[i], fidelity, stand, armed[i], DIST[i], dt, n_steps, contact,
                                landed[i], events[i], aux[i])


def step_simulators(sims, duration_s: float) -> list:
    """Advance every simulator of ``sims`` by ``duration_s`` in one batch call.

    Parameters
    ----------
    sims : sequence of sitl.simulator.Simulator
        Same fidelity, stand and physics step ``dt_s``; their parameters, states,
        commands, disturbances and armed flags may all differ.
    duration_s : float
        Simulated time, s (rounded to whole physics steps, as :meth:`Simulator.step`).

    Returns
    -------
    list of list of sitl.simulator.Event
        Each simulator's events, in the order of ``sims``.
    """
    sims = list(sims)
    if not sims:
        return []
    first = sims[0]
    for s in sims[1:]:
        if (s._fid, s._stand, s.dt_s) != (first._fid, first._stand, first.dt_s):
            raise ParamError("a batch needs one fidelity, stand and physics step; got "
                             f"{(first.fidelity, first.stand, first.dt_s)} and {(s.fidelity, s.stand, s.dt_s)}")
    if not math.isfinite(duration_s) or duration_s < 0:
        raise ParamError(f"step duration must be a non-negative number, got {duration_s!r}")
    n_steps = int(round(duration_s / first.dt_s))
    if n_steps == 0:
        return [[] for _ in sims]
    n = len(sims)
    X = np.array([s._x for s in sims])
    U = np.array([s._commands for s in sims])
    KP = np.array([s._kp for s in sims])
    DIST = np.array([s._dist for s in sims])
    armed = np.array([1 if s.armed else 0 for s in sims], dtype=np.int64)
    landed = np.array([s._landed for s in sims], dtype=np.int64).reshape(n, 1)
    events = np.zeros((n, EVENTS_PER_CALL, 3))
    n_events = np.zeros(n, dtype=np.int64)
    aux = np.array([s._aux for s in sims])
    integrate_batch(X, U, KP, first._fid, first._stand, armed, DIST, first.dt_s, n_steps, first._contact,
                    landed, events, n_events, aux)
    out = []
    for i, s in enumerate(sims):
        s._x[:] = X[i]
        s._landed[0] = landed[i, 0]
        s._aux[:] = aux[i]
        s._events_buf[:] = events[i]
        out.append(s._after_integrate(n_steps, int(n_events[i])))
    return out


__all__ = ["integrate_batch", "step_simulators", "EVENTS_PER_CALL"]
