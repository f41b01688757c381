"""Simplification to the physical structure (paper sections 4.1-4.3).

Two ways from data to the physical transfer function are provided, and the
pipeline reports both:

1. **The paper's way** (:func:`simplify_tf`): take the continuous transfer
   function converted from the ARX fit, drop the numerator's small
   coefficients (keep only the constant term) and move the pole nearest
   the origin to the origin (roll, pitch, yaw), or factor the denominator
   into a slow and a fast quadratic (heave).

2. **The constrained fit** (:class:`StructuredOE`): fit the physical
   structure itself to the measured output by output error, i.e. minimise
   ``sum (y_measured - y_simulated)^2`` where the simulation is the exact
   zero-order-hold response of the structure to the measured input. Output
   error is the maximum-likelihood estimate when the only noise is white
   sensor noise (the tracker), and it is unbiased where direct least
   squares on the equation error is not. It is solved by variable
   projection: the gain, an input (or output) trim offset and the initial
   state enter the simulated output linearly and are eliminated by linear
   least squares for every trial of the nonlinear pole parameters, which
   is one number for roll, pitch and yaw and four for heave.

Structures (``kind``):

``"integrator_pole"``
    ``K / (s (s + a))``; eq. (30) for roll and pitch, and the yaw model
    ``(1/I_zz) / (s (s + K_g/I_zz))`` of section 4.2.
``"two_second_order"``
    ``K3K4 / ((s^2 + K1 s + K2)(s^2 + K5 s + K6))``; section 4.3.
``"second_order"``
    ``K / (s^2 + K1 s + K2)``: eq. (31) alone, heave without the collective
    compliance (for data in which the compliance mode is below the noise).
``"two_second_order_accel"``
    ``s^2 K3K4 / ((s^2 + K1 s + K2)(s^2 + K5 s + K6))``: the same heave
    structure seen by an accelerometer (vertical acceleration = s^2 height).

:class:`HeaveJointOE` fits the heave structure to the height and the vertical
acceleration at once (one set of K1, K2, K5, K6, K3K4), each channel weighted by
its own noise level: beyond the paper, which had the tracker only.

This module holds the paper's simplification and the switch :data:`COVARIANCE`, and
re-exports the rest, split by job: :mod:`sysid.structure_model` (the structures'
transfer functions, exact zero-order hold and simulated columns),
:mod:`sysid.structured_oe` (:class:`StructuredOE`), :mod:`sysid.heave_oe`
(:class:`HeaveJointOE`, :func:`nested_mode_test`) and :mod:`sysid.covariance` (the
fits' Gauss-Newton and sandwich covariances, the delta method).
"""

from __future__ import annotations

import numpy as np

from sysid.arx import IdentificationError
from sysid.covariance import (
    AR_MAX_ORDER,
    delta_method,
    gauss_newton_covariance,
    oe_covariance,
    residual_ar,
    sandwich_covariance,
    standard_errors,
    widen,
)
from sysid.heave_oe import HeaveJointOE, nested_mode_test
from sysid.structure_model import KINDS, expm_small, lstsq, structure_columns, structure_tf, zoh
from sysid.structured_oe import (
    DELAYS,
    GRID_SAMPLES,
    StructuredOE,
    check_record,
    choose_accel_delay,
    projected_residual,
    slow_pair_first,
)

__all__ = [
    "AR_MAX_ORDER", "COVARIANCE", "DELAYS", "GRID_SAMPLES", "KINDS", "HeaveJointOE", "StructuredOE",
    "check_record", "choose_accel_delay", "delta_method", "expm_small", "gauss_newton_covariance", "lstsq",
    "nested_mode_test", "oe_covariance", "projected_residual", "residual_ar", "sandwich_covariance",
    "simplify_tf", "slow_pair_first", "standard_errors", "structure_columns", "structure_tf", "widen", "zoh",
]

#: The exact zero-order hold under its former private name (tests/sysid/test_structure.py, docs).
_zoh = zoh

#: How the output-error fits' covariance is computed: ``"sandwich"`` (default; the Gauss-Newton
#: covariance widened where the residual is not white, :func:`sandwich_covariance`, with the
#: residual's autoregressive noise model) or
#: ``"gauss-newton"`` (white residual assumed; kept for the coverage study, scripts/std_coverage.py).
COVARIANCE = "sandwich"


# ----------------------------------------------------------------------
# The paper's simplification of an identified continuous H(s)
# ----------------------------------------------------------------------
def simplify_tf(num_s, den_s, kind: str) -> dict:
    """Simplify an identified continuous ``H(s)`` to the physical structure, as the paper does.

    Returns a dict with the structure's coefficients (``K``, ``a`` or
    ``K``, ``K1``, ``K2``, ``K5``, ``K6``), ``num``, ``den`` of the
    simplified form, and what was dropped.
    """
    num_s = np.trim_zeros(np.asarray(num_s, float), "f")
    den_s = np.asarray(den_s, float)
    den_s = den_s / den_s[0]
    poles = np.roots(den_s)
    if kind == "integrator_pole":
        if poles.size < 2:
            raise IdentificationError("integrator+pole needs a continuous model with at least two poles")
        real = poles[np.abs(poles.imag) < 1e-9 * np.maximum(1, np.abs(poles))].real
        if real.size < 2:
            raise IdentificationError(
                f"identified poles {np.round(poles, 4).tolist()} are complex: no integrator+pole structure"
            )
        order = np.argsort(np.abs(real))
        p0, p1 = real[order[0]], real[order[1]]
        K = float(num_s[-1]) if num_s.size else 0.0
        a = float(-p1)
        return {
            "form": "K/(s*(s+a))",
            "K": K,
            "a": a,
            "num": [K],
            "den": [1.0, a, 0.0],
            "pole_moved_to_origin": float(p0),
            "numerator_dropped": [float(v) for v in num_s[:-1]],
            "poles_dropped": [complex(p).real if abs(complex(p).imag) < 1e-12 else str(complex(p))
                              for p in np.delete(poles, np.where(np.isin(poles.real, [p0, p1]))[0])],
        }
    if kind == "two_second_order":
        if poles.size != 4:
            raise IdentificationError(f"heave structure needs 4 continuous poles, the model has {poles.size}")
        q_slow, q_fast = _pair_quadratics(poles)
        K = float(num_s[-1]) if num_s.size else 0.0
        return {
            "form": "K3K4/((s^2+K1*s+K2)*(s^2+K5*s+K6))",
            "K": K,
            "K1": q_slow[1],
            "K2": q_slow[2],
            "K5": q_fast[1],
            "K6": q_fast[2],
            "num": [K],
            "den": np.polymul(q_slow, q_fast).tolist(),
            "numerator_dropped": [float(v) for v in num_s[:-1]],
        }
    raise IdentificationError(f"unknown structure {kind!r}; one of {KINDS}")


def _pair_quadratics(poles):
    """Split four poles into a slow and a fast real quadratic (complex pairs kept together)."""
    poles = np.asarray(poles, complex)
    cplx = [p for p in poles if p.imag > 1e-9 * max(1, abs(p))]
    real = sorted([p.real for p in poles if abs(p.imag) <= 1e-9 * max(1, abs(p))], key=abs)
    quads = [np.real(np.poly([p, np.conj(p)])) for p in cplx]
    # Real poles pair up by magnitude: the two slowest together, the rest together.
    while len(real) >= 2:
        quads.append(np.real(np.poly([real.pop(0), real.pop(0)])))
    quads.sort(key=lambda q: abs(q[2]))
    return [float(v) for v in quads[0]], [float(v) for v in quads[1]]
