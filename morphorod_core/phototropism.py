"""Phototropic stimulus (docs/model.md §6, extension of the paper's generic directional cue).

``τLm ∂t wL = −wL + c[ℓ̂](t − τLr)``: ``ℓ̂`` is the unit vector toward a far light source, in the
director frame, and ``c[·]`` the map of ``gravitropism.direction_stimulus`` (bend toward ``ℓ̂``).
In darkness ``ℓ̂ = 0``, so the stimulus is zero. The light is given in world components; ``None``
means darkness. :func:`normalize_light` validates user input (``ValueError`` saying why).
"""

from __future__ import annotations

import numbers

import numpy as np

from .gravitropism import direction_stimulus

__all__ = ["normalize_light", "light_in_directors", "phototropic_stimulus"]


def normalize_light(direction):
    """Validate a light direction (world frame) and return it as a unit ``(3,)`` array, or ``None``.

    ``None`` (darkness) → ``None``. Raises ``ValueError`` with a specific message for: anything
    that is not 3 real numbers ("light direction must be 3 real numbers ..."), NaN/inf ("light
    direction must be finite ..."), and the zero vector ("zero light vector: pass None for
    darkness"). Tiny and huge vectors are normalized without under/overflow.
    """
    if direction is None:
        return None
    raw = np.asarray(direction)
    if raw.dtype.kind == "O":
        flat = list(raw.ravel())
        if not all(isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))
                   for x in flat):
            raise ValueError(f"light direction must be 3 real numbers, got {direction!r}")
        raw = raw.astype(float)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"light direction must be 3 real numbers, got {direction!r}")
    if raw.shape != (3,):
        raise ValueError(
            f"light direction must be 3 real numbers (shape (3,)), got shape {raw.shape}")
    v = raw.astype(float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"light direction must be finite, got {tuple(v.tolist())}")
    big = np.max(np.abs(v))
    if big == 0:
        raise ValueError("zero light vector: pass None for darkness")
    v = v / big  # largest component ±1: the norm neither underflows nor overflows
    return v / np.linalg.norm(v)


def light_in_directors(light_world, R):
    """Director components ``ℓ̂_j = ℓ̂ · d_j`` for frames ``R`` ``(n, 3, 3)`` → ``(n, 3)`` (§6).

    ``light_world``: unit world vector ``(3,)`` (see :func:`normalize_light`) or ``None``
    (darkness → zeros). ``R`` has columns ``d1, d2, d3`` (design.md), so this is ``Rᵀ ℓ̂``.
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"light_in_directors: R must have shape (n, 3, 3), got {R.shape}")
    if light_world is None:
        return np.zeros(R.shape[:-1])
    ell = np.asarray(light_world, dtype=float)
    if ell.shape != (3,):
        raise ValueError(f"light_in_directors: light must have shape (3,), got {ell.shape}")
    return np.einsum("i,...ij->...j", ell, R)


def phototropic_stimulus(light_world, R):
    """Phototropic stimulus ``c[ℓ̂]`` ``(n, 2)`` for frames ``R`` ``(n, 3, 3)`` (§6); zeros in darkness."""
    return direction_stimulus(light_in_directors(light_world, R))
