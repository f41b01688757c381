"""Dryden turbulence (effect ``wind``; not in the paper), MIL-F-8785C / MIL-HDBK-1797 forms.

The gust components along the mean wind (u, horizontal), across it (v, horizontal, 90 deg
to the right) and down (w) have the one-sided power spectral densities (per rad/s) of
MIL-F-8785C, with Taylor's frozen turbulence convected past the helicopter at speed V:

    Phi_u(w) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2)
    Phi_v(w) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2    (same for w)

i.e. unit white noise through the shaping filters
H_u = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s) and
H_v = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2, T = L / V.

:class:`DrydenTurbulence` samples these processes exactly at a fixed interval: each filter's
state is advanced by its matrix exponential with the exact discrete noise covariance
(stationary covariance P minus Phi P Phi^T), and starts from the stationary distribution, so
the samples have the continuous process's statistics at every instant, with no warm-up.
Every draw comes from the ``numpy.random.Generator`` it is given; the physics kernel
receives the gust as an input (``dist_B[6:9]``), so it stays pure and deterministic.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov


def _shaping_filter(sigma_m_s: float, L_m: float, V_m_s: float, second_order: bool):
    """(A, B, C) of the Dryden shaping filter, driven by white noise of one-sided PSD 1 per rad/s."""
    T = L_m / V_m_s
    if not second_order:
        k = sigma_m_s * math.sqrt(2.0 * L_m / (math.pi * V_m_s))
        return np.array([[-1.0 / T]]), np.array([[1.0]]), np.array([[k / T]])
    k = sigma_m_s * math.sqrt(L_m / (math.pi * V_m_s))
    A = np.array([[0.0, 1.0], [-1.0 / T**2, -2.0 / T]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[k / T**2, k * math.sqrt(3.0) / T]])
    return A, B, C


def _sqrt_psd(M: np.ndarray) -> np.ndarray:
    """A square root S S^T = M of a symmetric positive semi-definite matrix (zero allowed)."""
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


class DrydenTurbulence:
    """Gust velocity (NED, m/s) sampled every ``dt_s``; ``rng`` is the only source of randomness.

    ``heading_rad``: direction the mean wind blows towards (the u axis), from north.
    """

    def __init__(self, sigma_m_s, length_m, V_m_s: float, dt_s: float, heading_rad: float,
                 rng: np.random.Generator):
        self.rng = rng
        self.dt_s = float(dt_s)
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        # columns: u (along the mean wind), v (90 deg right of it), w (down), in NED
        self.axes_I = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        # the three shaping filters (1 + 2 + 2 states) stacked block-diagonally
        Phi, Lq, C = np.zeros((5, 5)), np.zeros((5, 5)), np.zeros((3, 5))
        P = np.zeros((5, 5))
        i0 = 0
        for i in range(3):
            A, B, Ci = _shaping_filter(float(sigma_m_s[i]), float(length_m[i]), float(V_m_s), i > 0)
            n = len(A)
            sl = slice(i0, i0 + n)
            # white noise of one-sided PSD 1 per rad/s has intensity pi: E n(t) n(t + tau) = pi delta(tau)
            Pi = solve_continuous_lyapunov(A, -math.pi * B @ B.T)     # stationary state covariance
            Phi_i = expm(A * self.dt_s)
            Phi[sl, sl] = Phi_i
            Lq[sl, sl] = _sqrt_psd(Pi - Phi_i @ Pi @ Phi_i.T)        # exact discrete noise covariance
            P[sl, sl] = Pi
            C[i, sl] = Ci[0]
            i0 += n
        self._Phi, self._Lq, self._C = Phi, Lq, C
        self._x = _sqrt_psd(P) @ rng.standard_normal(5)              # stationary from the start
        self.gust_I_m_s = self.axes_I @ (self._C @ self._x)

    def step(self) -> np.ndarray:
        """Advance one interval and return the gust velocity in I (NED, m/s)."""
        self._x = self._Phi @ self._x + self._Lq @ self.rng.standard_normal(5)
        self.gust_I_m_s = self.axes_I @ (self._C @ self._x)
        return self.gust_I_m_s.copy()


def dryden_from_params(params, dt_s: float, rng: np.random.Generator) -> DrydenTurbulence:
    """The turbulence of the ``effects.wind`` parameters, its u axis along the steady horizontal wind."""
    g = params.get
    wN, wE = g("effects.wind.north_m_s"), g("effects.wind.east_m_s")
    heading = math.atan2(wE, wN) if (wN != 0.0 or wE != 0.0) else 0.0
    return DrydenTurbulence(
        (g("effects.wind.sigma_u_m_s"), g("effects.wind.sigma_v_m_s"), g("effects.wind.sigma_w_m_s")),
        (g("effects.wind.length_u_m"), g("effects.wind.length_v_m"), g("effects.wind.length_w_m")),
        g("effects.wind.convection_speed_m_s"), dt_s, heading, rng)
