"""Batch physics: N helicopters stepped in one compiled call, parallel over helicopters.

:func:`integrate_batch` runs :func:`sitl.dynamics.integrate` (the kernel every
:class:`~sitl.simulator.Simulator` uses) on each row of packed arrays, in a numba
``prange`` loop, so the N helicopters share nothing but the call: each has its own
state, commands, kernel parameters (dispersed airframes), disturbance, contact state,
event buffer and number of steps. Because the per-helicopter arithmetic is the very
same compiled function, a batch of N is identical to N separate simulators (the tests
check it to 1e-12; in practice the results are bit-identical).

:class:`Fleet` is the convenient form: it takes a list of simulators and makes their
packed arrays rows of its own (the simulators keep working as before, on views), so
stepping the fleet is one kernel call with no gathering or scattering; each simulator
gets its events and clock through its own bookkeeping
(:meth:`Simulator._after_integrate`), and the Dryden gust of the wind effect is drawn
per simulator at its own 20 ms frames, as :meth:`Simulator.step` draws it.
:func:`step_simulators` steps a list once. All simulators of one batch must share
fidelity, stand and physics step.

Pure and deterministic: no I/O, no clock, no random numbers (sensor noise and gusts
stay in each simulator's own generators).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sitl.dynamics import integrate
from sitl.errors import ParamError
from sitl.simulator import GUST_FRAME_S

#: Event rows kept per helicopter and call (as :class:`~sitl.simulator.Simulator`).
EVENTS_PER_CALL = 16


@njit(cache=True, parallel=True, error_model="numpy")
def integrate_batch(X, U, KP, fidelity, stand, armed, DIST, dt, n_steps, contact, landed, events, n_events, aux):
    """Advance row ``i`` of ``X`` in place by ``n_steps[i]`` RK4 steps of ``dt`` seconds.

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
    DIST : (N, 6) or (N, N_DIST) float array
        External body moment (N m) then force (N) per helicopter, optionally the gust
        velocity (NED, m/s; see :func:`sitl.dynamics.state_derivative`).
    dt : float
        Physics step, s.
    n_steps : (N,) int array
        Steps per helicopter; a row of 0 is left untouched (as :meth:`Simulator.step` of 0 s).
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
        if n_steps[i] > 0:
            n_events[i] = integrate(X[i], U[i], KP[i], fidelity, stand, armed[i], DIST[i], dt, n_steps[i], contact,
                                    landed[i], events[i], aux[i])
        else:
            n_events[i] = 0


class Fleet:
    """Simulators stepped together: their packed arrays become rows of one set of arrays.

    Parameters
    ----------
    sims : sequence of sitl.simulator.Simulator
        Same fidelity, stand and physics step ``dt_s``; their parameters, states,
        commands, disturbances, armed flags and clocks may all differ. Each keeps
        working on its own (inputs, outputs, :meth:`~Simulator.step`, reset) on its rows.
    """

    def __init__(self, sims):
        self.sims = list(sims)
        if not self.sims:
            raise ParamError("a fleet needs at least one simulator")
        first = self.sims[0]
        for s in self.sims[1:]:
            if (s._fid, s._stand, s.dt_s) != (first._fid, first._stand, first.dt_s):
                raise ParamError("a batch needs one fidelity, stand and physics step; got "
                                 f"{(first.fidelity, first.stand, first.dt_s)} and {(s.fidelity, s.stand, s.dt_s)}")
        self.dt_s = first.dt_s
        self._fid, self._stand, self._contact = first._fid, first._stand, first._contact
        self.X = np.array([s._x for s in self.sims])
        self.U = np.array([s._commands for s in self.sims])
        self.KP = np.array([s._kp for s in self.sims])
        self.DIST = np.array([s._dist for s in self.sims])
        self.landed = np.array([s._landed for s in self.sims], dtype=np.int64).reshape(-1, 1)
        self.aux = np.array([s._aux for s in self.sims])
        self.events = np.zeros((len(self.sims), EVENTS_PER_CALL, 3))
        self.n_events = np.zeros(len(self.sims), dtype=np.int64)
        for i, s in enumerate(self.sims):
            s._x, s._commands, s._kp, s._dist = self.X[i], self.U[i], self.KP[i], self.DIST[i]
            s._landed, s._aux, s._events_buf = self.landed[i], self.aux[i], self.events[i]

    def __len__(self) -> int:
        return len(self.sims)

    def step(self, duration_s: float) -> list:
        """Advance every simulator by ``duration_s`` (rounded to whole physics steps, as :meth:`Simulator.step`).

        Returns
        -------
        list of list of sitl.simulator.Event
            Each simulator's events, in the fleet's order.
        """
        if (isinstance(duration_s, bool) or not isinstance(duration_s, (int, float, np.integer, np.floating))
                or not math.isfinite(duration_s) or duration_s < 0):
            raise ParamError(f"step duration must be a non-negative number of seconds, got {duration_s!r}")
        n = int(round(duration_s / self.dt_s))
        sims = self.sims
        out = [[] for _ in sims]
        left = [n] * len(sims)        # Python ints: this loop runs once per simulator and frame
        windy = [i for i, s in enumerate(sims) if s.turbulence is not None]
        per_frame = int(round(GUST_FRAME_S / self.dt_s))
        armed = np.fromiter((1 if s.armed else 0 for s in sims), dtype=np.int64, count=len(sims))
        while any(left):
            steps = list(left)
            for i in windy:     # a new gust every GUST_FRAME_S of each one's own clock (Simulator._advance)
                if left[i] == 0:
                    continue
                s = sims[i]
                k = s._step_count
                frame = k // per_frame
                if frame != s._gust_frame:
                    s._dist[6:9] = s.turbulence.step()
                    s._gust_frame = frame
                steps[i] = min(left[i], per_frame - k % per_frame)
            integrate_batch(self.X, self.U, self.KP, self._fid, self._stand, armed, self.DIST, self.dt_s,
                            np.array(steps, dtype=np.int64), self._contact, self.landed, self.events, self.n_events,
                            self.aux)
            n_events = self.n_events.tolist()
            for i, m in enumerate(steps):
                if m == 0:
                    continue
                evs = sims[i]._after_integrate(m, n_events[i])
                left[i] -= m
                if evs:
                    out[i] += evs
                    if any(e.kind == "blowup" for e in evs):
                        left[i] = 0     # the kernel stopped at the blow-up, as one simulator's step does
        return out


def step_simulators(sims, duration_s: float) -> list:
    """Advance every simulator of ``sims`` by ``duration_s`` in one batch (a :class:`Fleet` of them).

    Returns each simulator's events, in the order of ``sims``. To step the same
    simulators repeatedly, make a :class:`Fleet` once and call its :meth:`Fleet.step`.
    """
    sims = list(sims)
    if not sims:
        return []
    return Fleet(sims).step(duration_s)


__all__ = ["Fleet", "integrate_batch", "step_simulators", "EVENTS_PER_CALL"]
