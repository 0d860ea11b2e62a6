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
from ..parameters import excerpt

__all__ = ["normalize_light", "light_in_directors", "phototropic_stimulus", "normalize_lamps",
           "light_vector", "point_phototropic_stimulus", "MAX_LAMPS"]


def normalize_light(direction):
    """Validate a light direction (world frame) and return it as a unit ``(3,)`` array, or ``None``.

    ``None`` (darkness) → ``None``. Raises ``ValueError`` with a specific message for: anything
    that is not 3 real numbers ("light direction must be 3 real numbers ..."), NaN/inf ("light
    direction must be finite ..."), a subnormal component (as for every parameter) and the zero
    vector ("zero light vector: pass None for darkness"). Tiny and huge vectors are normalized without under/overflow.
    """
    if direction is None:
        return None
    raw = np.asarray(direction)
    if raw.dtype.kind == "O":
        flat = list(raw.ravel())
        if not all(isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))
                   for x in flat):
            raise ValueError(f"light direction must be 3 real numbers, got {excerpt(direction)}")
        try:
            raw = raw.astype(float)
        except OverflowError:  # an int beyond the float range
            raise ValueError(f"light direction must be 3 real numbers in the float range, got "
                             f"{excerpt(direction)}") from None
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"light direction must be 3 real numbers, got {excerpt(direction)}")
    if raw.shape != (3,):
        raise ValueError(
            f"light direction must be 3 real numbers (shape (3,)), got shape {raw.shape}")
    v = raw.astype(float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"light direction must be finite, got {tuple(v.tolist())}")
    tiny = (v != 0.0) & (np.abs(v) < np.finfo(float).tiny)
    if np.any(tiny):  # as for every parameter: a subnormal has lost its digits
        raise ValueError(f"light direction components must be 0 or normal floats (|x| >= "
                         f"{np.finfo(float).tiny:.4g}), got {tuple(v.tolist())}")
    big = np.max(np.abs(v))
    if big == 0:
        raise ValueError("zero light vector: pass None for darkness")
    v = v / big  # largest component ±1: the norm neither underflows nor overflows
    v[np.abs(v) < np.finfo(float).tiny] = 0.0  # a ratio below 2e-308 is no direction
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


#: Most lamps a shoot takes (an LED array of 32 × 32); beyond it the stimulus cost dominates a step.
MAX_LAMPS = 1024


def normalize_lamps(positions, intensities=1.0, on=None):
    """Validate point lamps (docs/model.md §6) → ``(positions (K, 3), intensities (K,), on (K,))``.

    ``positions``: ``(K, 3)`` world coordinates in m (``None`` or empty: no lamps);
    ``intensities``: one number or ``(K,)``, each ``>= 0`` (W/sr: a lamp gives the irradiance
    ``I/d²`` at distance ``d``); ``on``: ``(K,)`` booleans (default all on). ``ValueError`` naming
    what is wrong; the inputs are copied.
    """
    if positions is None:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool)
    pos = _real_array(positions, "lamp positions")
    if pos.size == 0:
        pos = pos.reshape(0, 3)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"lamp positions must have shape (K, 3) (m, world frame), got shape "
                         f"{pos.shape}")
    n = pos.shape[0]
    if n > MAX_LAMPS:
        raise ValueError(f"at most {MAX_LAMPS} lamps, got {n}")
    if not np.all(np.isfinite(pos)) or np.max(np.abs(pos), initial=0.0) > 1e6:
        raise ValueError("lamp positions must be finite and within 1e6 m of the origin")
    inten = _real_array(intensities, "lamp intensities")
    if inten.ndim == 0:
        inten = np.full(n, float(inten))
    if inten.shape != (n,):
        raise ValueError(f"lamp intensities must be one number or {n} numbers (one per lamp), "
                         f"got shape {inten.shape}")
    if not np.all(np.isfinite(inten)) or np.any(inten < 0.0) or np.any(inten > 1e12):
        raise ValueError(f"lamp intensities must be finite, in [0, 1e12] W/sr, got "
                         f"{inten.tolist()}")
    if on is None:
        state = np.ones(n, bool)
    else:
        raw = np.asarray(on)
        if raw.dtype.kind == "O":
            if not all(isinstance(x, (bool, np.bool_)) for x in raw.ravel()):
                raise ValueError(f"lamp on/off must be booleans, got {on!r}")
            raw = raw.astype(bool)
        if raw.dtype.kind != "b":
            raise ValueError(f"lamp on/off must be booleans, got {on!r}")
        if raw.ndim == 0:
            raw = np.full(n, bool(raw))
        if raw.shape != (n,):
            raise ValueError(f"lamp on/off must be one boolean or {n} (one per lamp), got shape "
                             f"{raw.shape}")
        state = raw.copy()
    return pos.copy(), inten.copy(), state


def _real_array(value, what):
    raw = np.asarray(value)
    if raw.dtype.kind == "O":
        if not all(isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))
                   for x in raw.ravel()):
            raise ValueError(f"{what} must be real numbers, got {value!r}")
        raw = raw.astype(float)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{what} must be real numbers, got {value!r}")
    return raw.astype(float)


def light_vector(x, far=None, far_irradiance=1.0, lamps=None, intensities=None, radius=0.0):
    """Light vector ``v(x) = E∞ ℓ̂∞ + Σ_k I_k (L_k − x)/|L_k − x|³`` at points ``x`` ``(n, 3)`` (§6).

    Its direction is the perceived light direction, its norm the received irradiance (W/m²);
    vectorized over points and lamps. A lamp closer than ``radius`` (the stem radius: the lamp is
    inside the stem) counts as at distance ``radius`` (the clamp of §6); exactly at ``x`` it gives
    nothing (no direction). No shading, no attenuation beyond the inverse square.
    """
    x = np.asarray(x, dtype=float)
    v = np.zeros(x.shape)
    if far is not None and far_irradiance > 0.0:
        v += far_irradiance * np.asarray(far, float)
    if lamps is not None and len(lamps):
        lamps = np.asarray(lamps, dtype=float)
        d2 = np.zeros((x.shape[0], lamps.shape[0]))  # squared distances (n, K), by coordinate
        for j in range(3):  # three (n, K) differences, no (n, K, 3) temporary
            diff = lamps[:, j] - x[:, j, None]
            d2 += diff * diff
        if radius > 0.0:  # d >= radius > 0: finite weights, and L − x = 0 at the lamp itself
            np.maximum(d2, radius * radius, out=d2)
            wgt = intensities / (d2 * np.sqrt(d2))
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                wgt = np.where(d2 > 0.0, intensities / (d2 * np.sqrt(d2)), 0.0)
        v += wgt @ lamps - wgt.sum(axis=1)[:, None] * x  # Σ_k w_k (L_k − x): one matmul
    return v


def point_phototropic_stimulus(v, R, half_saturation=0.0):
    """Stimulus ``g(|v|) c[v̂]`` ``(n, 2)`` from light vectors ``v`` ``(n, 3)`` (world) and frames ``R``.

    ``v̂ = v/|v|`` (zero where ``v = 0``: darkness); ``g = |v|/(|v| + I½)`` is the saturating
    (Michaelis–Menten) sensitivity of §6, ``g = 1`` in the light when ``half_saturation = 0``.
    """
    norm = np.sqrt(np.einsum("ni,ni->n", v, v))
    unit = np.divide(v, norm[:, None], out=np.zeros(v.shape), where=norm[:, None] > 0.0)
    c = direction_stimulus(np.einsum("ni,nij->nj", unit, np.asarray(R, float)))
    if half_saturation > 0.0:
        c *= (norm / (norm + half_saturation))[:, None]
    return c
