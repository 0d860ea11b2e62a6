"""Gravitropic stimulus and the shared direction-to-curvature map ``c[·]`` (docs/model.md §6).

For a unit stimulus vector ``s`` with director components ``(s1, s2, s3)``::

    c[s] = (−s2, s1),

the in-plane (``d1, d2``) part of ``d3 × s``. Used as a rest-curvature rate, ``u = (−s2, s1, 0)``
gives ``∂s d3 = u × d3 = s1 d1 + s2 d2``: the tangent turns toward ``s`` (its transverse part), so
the shoot bends toward the stimulus. The same map serves gravitropism (``s = h``, the statolith
vector of §7, which points up: shoots bend upward) and phototropism (``s = ℓ̂``, §6).
"""

from __future__ import annotations

import numpy as np

__all__ = ["direction_stimulus", "gravitropic_stimulus"]


def direction_stimulus(s):
    """``c[s] = (−s2, s1)`` for director components ``s`` of shape ``(n, 3)`` → ``(n, 2)`` (§6)."""
    s = np.asarray(s, dtype=float)
    if s.shape[-1:] != (3,):
        raise ValueError(f"direction_stimulus: s must have shape (n, 3), got {s.shape}")
    return np.stack([-s[..., 1], s[..., 0]], axis=-1)


def gravitropic_stimulus(h, gravity_on: bool):
    """Gravitropic stimulus ``c[h]`` from the statolith vectors ``h`` ``(n, 3)`` → ``(n, 2)`` (§6, §7).

    ``gravity_on = False`` (parameter ``gravity == 0``) gives zeros: no gravitropic stimulus
    (§7; see the ``statoliths`` module docstring for the convention).
    """
    c = direction_stimulus(h)
    if not gravity_on:
        c[...] = 0.0
    return c
