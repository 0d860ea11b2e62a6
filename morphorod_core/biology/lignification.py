"""Lignification (docs/model.md §5): Young's modulus of a material point vs. time since it left the zone.

``E = E0`` while the point grows (t ≤ t*), then ``E1 − (E1 − E0) exp(−(t − t*)/τℓ)``. Points that
start mature have negative exit times (§4), so they start partly lignified; the reduced model
and the tip pass ``t* = +inf`` and keep ``E0``. Both ``K1 = K2`` and ``K3`` scale with ``E``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["youngs_modulus"]


def youngs_modulus(exit_time, t, E0: float, E1: float, tau_l: float):
    """E(S, t) of §5, vectorized over ``exit_time`` (t*(S), s) and ``t`` (s); E0, E1 in Pa.

    Written as ``E0 + (E1 − E0)(1 − e^{−age/τℓ})`` with ``expm1``, so it is exactly E0 at t*.
    """
    E0, E1, tau_l = float(E0), float(E1), float(tau_l)
    if not (math.isfinite(E0) and E0 > 0 and math.isfinite(E1) and E1 > 0):
        raise ValueError(f"youngs_modulus: E0, E1 must be finite and > 0 Pa, got {E0!r}, {E1!r}")
    if not (math.isfinite(tau_l) and tau_l > 0):
        raise ValueError(f"youngs_modulus: lignification time must be finite and > 0 s, "
                         f"got {tau_l!r}")
    return maturing(exit_time, t, E0, E1, tau_l)


def maturing(exit_time, t, v0: float, v1: float, tau: float):
    """``v0 + (v1 − v0)(1 − e^{−age/τ})`` with ``expm1``, age = t − t* (0 before the exit time
    t*, and for t* = +inf: still in the zone): the first-order approach of a mature material
    property to its final value (§5 stiffness, §11 radius)."""
    t_star = np.asarray(exit_time, dtype=float)
    t = np.asarray(t, dtype=float)
    with np.errstate(invalid="ignore"):
        age = np.maximum(t - t_star, 0.0)  # t* = +inf → −inf → 0: still young
    age = np.where(np.isnan(age), 0.0, age)
    v = v0 - (v1 - v0) * np.expm1(-age / tau)
    return v[()] if v.ndim == 0 else v
