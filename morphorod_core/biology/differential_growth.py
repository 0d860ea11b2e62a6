"""Differential growth: the rest-curvature increment over one step (docs/model.md §6).

In the growth zone the flexural rest strains evolve as (director frame, fixed material point)::

    r ∂t u*_a = G(S, t) · [ α v_a + β w_a + η r ŵ_a + βL wL_a + βT wT_a ],   a = 1, 2,   u*_3 = 0,

with ``G`` the local relative elemental growth rate of §4 (``χ/τg`` for the uniform profile),
``v`` the endogenous oscillator, ``w``, ``ŵ``, ``wL`` the gravitropic, proprioceptive and
phototropic memory variables, ``wT`` the touch memory (§13). Integrated over ``[t0, t1]`` in
the staggered step of design.md (step 4, after the memory update of step 3)::

    Δu*_a = (1/r) ∫G dt · (β w̄_a + η r ŵ̄_a + βL w̄L_a) + (α/r) (∫G dt / Δt) ∫_{t0}^{t1} v_a dt,

- ``w̄`` are the trapezoidal averages ``(w(t0) + w(t1))/2`` of the memory variables (second
  order; the caller forms them);
- ``∫G dt`` over the step is given per element by the caller (``regr_integral``, from the exact
  growth clock of §4; ``Δt/τg`` in the reduced model);
- the oscillator is integrated exactly (``oscillator.oscillator_integral``) against ``G``, which
  is constant over a step for a material point that stays in (or out of) the growth zone. Only
  in the one step where a point leaves the zone is ``G`` not constant; there the oscillator term
  uses the step average of ``G`` (``∫G dt / Δt``), a local O(Δt²) error made once per point.
"""

from __future__ import annotations

import numpy as np

from .oscillator import oscillator_integral

__all__ = ["rest_curvature_increment"]


def _term(w, name: str, n: int):
    if w is None:
        return None
    w = np.asarray(w, dtype=float)
    if w.shape != (n, 2):
        raise ValueError(f"rest_curvature_increment: {name} must have shape ({n}, 2), got {w.shape}")
    return w


def rest_curvature_increment(regr_integral, radius, t0, t1, *,
                             w_grav=None, w_prop=None, w_light=None, w_touch=None,
                             beta=0.0, eta=0.0, beta_light=0.0, beta_touch=0.0,
                             alpha=0.0, period=1.0, sense=1):
    """Increment ``Δu*`` ``(n, 3)`` of the rest curvature over ``[t0, t1]`` (§6; module docstring).

    ``regr_integral``: ``(n,)`` per-element ``∫_{t0}^{t1} G dt`` (0 outside the growth zone).
    ``radius``: ``r``, scalar or ``(n,)``. ``w_grav``, ``w_prop``, ``w_light``: ``(n, 2)``
    trapezoidal step averages of the gravitropic ``w``, proprioceptive ``ŵ`` and phototropic
    ``wL`` memory variables (and ``w_touch``, the touch memory wT of §13, with ``beta_touch``
    βT), or ``None`` for a term that is absent. ``beta``, ``eta``,
    ``beta_light``, ``alpha``: sensitivities β, η, βL, α; ``period``, ``sense``: τe, σ of the
    oscillator (only used when ``alpha != 0``). Column 2 (``Δu*_3``) is always 0.
    """
    g = np.asarray(regr_integral, dtype=float)
    if g.ndim != 1:
        raise ValueError(
            f"rest_curvature_increment: regr_integral must have shape (n,), got {g.shape}")
    n = g.shape[0]
    r = np.asarray(radius, dtype=float)
    if np.any(~(r > 0)):
        raise ValueError("rest_curvature_increment: radius must be > 0")
    r = np.broadcast_to(r, (n,))
    dt = float(t1) - float(t0)
    if not dt >= 0:
        raise ValueError(f"rest_curvature_increment: need t1 >= t0, got {t0!r}, {t1!r}")
    w_grav = _term(w_grav, "w_grav", n)
    w_prop = _term(w_prop, "w_prop", n)
    w_light = _term(w_light, "w_light", n)
    w_touch = _term(w_touch, "w_touch", n)

    drive = np.zeros((n, 2))  # β w̄ + η r ŵ̄ + βL w̄L, per element
    if w_grav is not None and beta != 0:
        drive += beta * w_grav
    if w_prop is not None and eta != 0:
        drive += (eta * r)[:, None] * w_prop
    if w_light is not None and beta_light != 0:
        drive += beta_light * w_light
    if w_touch is not None and beta_touch != 0:  # touch, §13: off (0) by default
        drive += beta_touch * w_touch

    out = np.zeros((n, 3))
    out[:, :2] = (g / r)[:, None] * drive
    if alpha != 0 and dt > 0:
        vint = oscillator_integral(t0, t1, period, sense)  # (2,)
        out[:, :2] += (alpha * g / (r * dt))[:, None] * vint[None, :]
    return out
