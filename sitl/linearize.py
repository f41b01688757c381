"""Linearisation of the nonlinear model at hover, and the per-axis SISO transfer functions.

The Jacobians are central differences of :func:`sitl.dynamics.state_derivative`
(the same kernel the simulator integrates). Each axis is linearised on its stand
(Fig. 11), with the states that axis couples to:

- roll:  phi, p (+ flybar tilt beta_c, beta_s if first-harmonic) (+ servo), input delta_phi (m), output phi (rad)
- pitch: theta, q (+ flybar tilt) (+ servo), input delta_theta (m), output theta (rad)
- yaw:   psi, r (+ servo), input tail moment M_dpsi (N m), output psi (rad)
- heave: z, w, theta_o, theta_o_dot (+ servo), input delta_o (deg), output height (m, up)
"""

from __future__ import annotations

import numpy as np

from sitl import layout as L
from sitl.dynamics import derivative
from sitl.params import Params, kernel_vector
from sitl.servo import lagged_commands
from sitl.trim import Trim, trim_hover


def jacobians(params: Params, trim: Trim, stand: str = "free", fidelity: str = "averaged"):
    """(A, B) = (df/dx, df/du) at the trim, by central differences."""
    kp = kernel_vector(params)
    fid = L.FIDELITIES.index(fidelity)
    st = L.STANDS.index(stand)
    x0, u0 = trim.state.copy(), trim.commands.copy()
    A = _central_difference(lambda x: derivative(x, u0, kp, fid, st, 1)[0], x0)
    B = _central_difference(lambda u: derivative(x0, u, kp, fid, st, 1)[0], u0)
    return A, B


def _central_difference(f, z0: np.ndarray) -> np.ndarray:
    """Jacobian of f at z0, one column per component, relative step 1e-6."""
    cols = []
    for j in range(z0.size):
        h = 1e-6 * max(1.0, abs(z0[j]))
        zp, zm = z0.copy(), z0.copy()
        zp[j] += h
        zm[j] -= h
        cols.append((f(zp) - f(zm)) / (2 * h))
    return np.column_stack(cols)


def _axis_states(params: Params, axis: str) -> list[int]:
    fb = params.effect_enabled("flybar") and params["effects.flybar.model"] == "first_harmonic"
    servo = params.effect_enabled("servo_delay")
    lagged = lagged_commands(params["effects.servo_delay.axes"])
    cc = params.effect_enabled("collective_compliance")
    u_idx = {"roll": L.U_DPHI, "pitch": L.U_DTHETA, "yaw": L.U_DPSI, "heave": L.U_DO}[axis]
    if axis in ("roll", "pitch"):
        k = 0 if axis == "roll" else 1
        idx = [L.X_EUL + k, L.X_OMG + k] + ([L.X_BC, L.X_BS] if fb else [])
    elif axis == "yaw":
        idx = [L.X_EUL + 2, L.X_OMG + 2]
    else:
        idx = [L.X_POS + 2, L.X_VEL + 2] + ([L.X_TH0, L.X_TH0D] if cc else [])
    if servo and u_idx in lagged:
        idx.append(L.X_SERVO + u_idx)
    return idx


AXES = {
    "roll": {"stand": "roll", "input": "delta_phi", "input_unit": "m (swashplate)", "output": "phi",
             "output_unit": "rad"},
    "pitch": {"stand": "pitch", "input": "delta_theta", "input_unit": "m (swashplate)", "output": "theta",
              "output_unit": "rad"},
    "yaw": {"stand": "yaw", "input": "M_dpsi", "input_unit": "N m (tail moment)", "output": "psi",
            "output_unit": "rad"},
    "heave": {"stand": "heave", "input": "delta_o", "input_unit": "deg (collective)", "output": "z (height, up)",
              "output_unit": "m"},
}


def axis_state_space(params: Params, axis: str, fidelity: str = "averaged"):
    """(A, B, C, D) of one axis on its stand, input and output as in :data:`AXES`."""
    stand = AXES[axis]["stand"]
    trim = trim_hover(params, stand=stand)
    A_full, B_full = jacobians(params, trim, stand=stand, fidelity=fidelity)
    idx = _axis_states(params, axis)
    u_idx = {"roll": L.U_DPHI, "pitch": L.U_DTHETA, "yaw": L.U_DPSI, "heave": L.U_DO}[axis]
    A = A_full[np.ix_(idx, idx)]
    B = B_full[idx, u_idx:u_idx + 1].copy()
    if axis == "yaw":
        B /= params["tail.M_dpsi_Nm_per_deg"]          # per N m of tail moment instead of per deg
    C = np.zeros((1, len(idx)))
    C[0, 0] = -1.0 if axis == "heave" else 1.0         # heave output: height, up
    return A, B, C, np.zeros((1, 1)), trim


def _trim_poly(c, tol=1e-9):
    c = np.atleast_1d(np.asarray(c, float))
    scale = max(np.max(np.abs(c)), 1e-300)
    nz = np.nonzero(np.abs(c) > tol * scale)[0]
    return c[nz[0]:] if len(nz) else np.zeros(1)


def transfer_function(params: Params, axis: str, fidelity: str = "averaged") -> dict:
    """Transfer function of one axis: num/den (descending powers of s), poles, gain."""
    from scipy import signal  # here, not at import: scipy.signal takes seconds to import

    A, B, C, D, trim = axis_state_space(params, axis, fidelity)
    num, den = signal.ss2tf(A, B, C, D)
    num = _trim_poly(num[0])
    den = np.asarray(den, float)
    lead = den[0]
    num, den = num / lead, den / lead
    den[np.abs(den) < 1e-9 * np.max(np.abs(den))] = 0.0
    poles = np.roots(den)
    info = dict(AXES[axis])
    info.update({
        "num": [float(v) for v in num],
        "den": [float(v) for v in den],
        "poles": [[float(p.real), float(p.imag)] for p in sorted(poles, key=lambda z: (abs(z), z.imag))],
        "trim": {"delta_o_deg": float(trim.commands[2]), "hub_height_m": trim.hub_height_m},
    })
    if axis == "heave":
        info["gain"] = float(num[-1])                        # K3K4
        info["factors"] = _heave_factors(poles)
    else:
        # simplified K / (s (s + a)): a the slowest nonzero pole, K from the velocity gain
        nz = [p for p in poles if abs(p) > 1e-7]
        a = float(-min(nz, key=abs).real) if nz else 0.0
        vel_gain = num[-1] / np.prod([-p for p in nz]).real if nz else num[-1]
        info["gain"] = float(vel_gain * a) if nz else float(num[-1])
        info["simplified"] = {"K": info["gain"], "a": a}
    return info


def _heave_factors(poles) -> list[list[float]]:
    """Group the four heave poles into two quadratics s^2 + b s + c (slow first)."""
    ps = sorted(poles, key=abs)
    out = []
    for pair in (ps[:2], ps[2:]):
        if len(pair) < 2:
            continue
        b = float(-(pair[0] + pair[1]).real)
        c = float((pair[0] * pair[1]).real)
        out.append([1.0, b, c])
    return out


def siso_transfer_functions(params: Params, fidelity: str = "averaged") -> dict:
    """The JSON of ``heli-sitl linearize``: trim and the four SISO transfer functions."""
    trim = trim_hover(params)
    out = {"trim": trim.as_dict()}
    for axis in AXES:
        out[axis] = transfer_function(params, axis, fidelity)
    return out
