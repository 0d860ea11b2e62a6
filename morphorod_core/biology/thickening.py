"""Secondary growth (docs/model.md §11): a material point's radius vs. time since it left the zone.

``r = r0`` while the point grows (t ≤ t*), then ``r_f − (r_f − r0) exp(−(t − t*)/τr)``: closed form
in the exit time t* of §4 (as lignification, §5), so it needs no state. Off (``r_f = 0``, the
default) the stage never calls it; the reduced model and the tip pass ``t* = +inf`` and keep r0.
"""

from __future__ import annotations

import math

from .lignification import maturing

__all__ = ["enabled", "radius"]


def enabled(params) -> bool:
    """Thickening is on: ``thickening.final_radius > 0`` and not the reduced model (§4, §11)."""
    return params["thickening.final_radius"] > 0.0 and not params["reduced_model"]


def radius(exit_time, t, r0: float, r_final: float, tau_r: float):
    """r(S, t) of §11 in m, vectorized over ``exit_time`` (t*(S), s) and ``t`` (s).

    Written as ``r0 + (r_f − r0)(1 − e^{−age/τr})`` with ``expm1``: exactly r0 at t*, monotone
    non-decreasing in the age for r_f ≥ r0, tending to r_f.
    """
    r0, r_final, tau_r = float(r0), float(r_final), float(tau_r)
    if not (math.isfinite(r0) and r0 > 0 and math.isfinite(r_final) and r_final >= r0):
        raise ValueError(f"thickening radius: need 0 < r0 <= r_f (finite, m), got r0 = {r0!r}, "
                         f"r_f = {r_final!r}")
    if not (math.isfinite(tau_r) and tau_r > 0):
        raise ValueError(f"thickening radius: time constant must be finite and > 0 s, "
                         f"got {tau_r!r}")
    return maturing(exit_time, t, r0, r_final, tau_r)
