"""Exact exponential integrator for the memory variables of the tropisms (docs/model.md §6).

Each tropism carries a memory variable ``w`` that low-pass filters its (delayed) stimulus ``s``::

    τ ẇ = −w + s(t)                                   (docs/model.md §6: τm, τ̃m, τLm)

The equation is linear, so over one step ``[t0, t0 + dt]`` with ``s`` linear in time from ``s0``
to ``s1`` the solution is known in closed form (docs/model.md §6)::

    w1 = E w0 + (φ1 − E) s0 + (1 − φ1) s1,      x = dt/τ,  E = e^{−x},  φ1 = (1 − E)/x.

It is exact for piecewise-linear input whose kinks fall on step boundaries and second order in
``dt`` for smooth input. The weights are evaluated without cancellation for every ``x``:
``1 − E`` through ``expm1``; ``1 − φ1 = (x − 1 + E)/x`` by its Taylor series for small ``x``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["relax", "relax_weights"]

# Below this x = dt/τ the weight 1 − φ1(x) is summed from its series (the closed form loses
# digits to cancellation there); 18 terms reach round-off for x < 0.5 (0.5^18/19! ~ 3e-23).
_SERIES_BELOW = 0.5
_SERIES_TERMS = 18


# c_k = (−1)^{k+1}/(k+1)!, k = 1..K
_SERIES_COEFFS = tuple((-1.0) ** (k + 1) / float(np.prod(np.arange(2, k + 2, dtype=float)))
                       for k in range(1, _SERIES_TERMS + 1))


def _one_minus_phi1_series(x: np.ndarray) -> np.ndarray:
    """1 − (1 − e^{−x})/x = Σ_{k≥1} (−1)^{k+1} x^k / (k+1)!, Horner form, for small x."""
    acc = np.zeros_like(x)
    for c in reversed(_SERIES_COEFFS):  # x·(c_1 + x·(c_2 + …)): a fixed 18 terms, not per point
        acc = c + x * acc
    return x * acc


def relax_weights(dt, tau):
    """Weights ``(E, a, b)`` of the exact update ``w1 = E w0 + a s0 + b s1`` (module docstring).

    ``E = e^{−dt/τ}``, ``a = φ1 − E``, ``b = 1 − φ1``, ``φ1 = (1 − E)/(dt/τ)``, each to a few ulps. ``tau == 0`` (no memory)
    gives ``(0, 0, 1)``; ``dt == 0`` gives ``(1, 0, 0)``. Broadcasts ``dt`` against ``tau``.
    """
    dt = np.asarray(dt, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if np.any(dt < 0) or np.any(~np.isfinite(dt)):
        raise ValueError("relax: dt must be finite and >= 0")
    if np.any(tau < 0) or np.any(np.isnan(tau)):
        raise ValueError("relax: tau must be >= 0")
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(tau > 0, dt / np.where(tau > 0, tau, 1.0), np.inf)
        x = np.where(dt == 0, 0.0, x)  # dt = 0 is the identity even for tau = 0
        one_minus_E = -np.expm1(-x)  # 1 − E, accurate for small x; 1 at x = inf
        E = np.exp(-x)
        small = x < _SERIES_BELOW
        xs = np.where(small, x, 0.0)
        xl = np.where(small, 1.0, x)
        phi1 = one_minus_E / xl
        b = np.where(small, _one_minus_phi1_series(xs), 1.0 - phi1)
        # a = φ1 − E; for small x that difference cancels, but (1 − E) − b does not (a ≈ x/2)
        a = np.where(small, one_minus_E - b, phi1 - E)
    return E, a, b


def relax(w0, s0, s1, dt, tau):
    """State at ``t0 + dt`` of ``τ ẇ = −w + s(t)``, ``s`` linear from ``s0`` to ``s1`` (§6).

    Exact exponential integrator (docs/model.md §6): exact for a stimulus
    that is linear over the step, second order for a smooth one. ``tau == 0`` means no memory and
    returns ``s1`` (``w`` follows the stimulus instantly). Numerically safe for ``dt/τ → 0``
    (series) and ``dt/τ → ∞`` (``E`` underflows to 0, ``w1 → s1``). All arguments broadcast, so
    ``w0, s0, s1`` may be ``(n, k)`` arrays and ``tau`` a scalar or a per-point ``(n, 1)`` array.
    Returns a new array.
    """
    E, a, b = relax_weights(dt, tau)
    w0 = np.asarray(w0, dtype=float)
    s0 = np.asarray(s0, dtype=float)
    s1 = np.asarray(s1, dtype=float)
    # tau = 0: (E, a, b) = (0, 0, 1) exactly, so the result is s1 exactly
    return E * w0 + a * s0 + b * s1
