"""Proprioceptive stimulus (docs/model.md §6).

``τ̃m ∂t ŵ = −ŵ − (u1, u2)(t − τ̃r)``: the stimulus is minus the flexural components of the
current curvature (Darboux vector ``u`` in the director frame, §2), so with ``η > 0`` the rest
curvature is driven against the visible curvature: proprioception straightens the shoot.
"""

from __future__ import annotations

import numpy as np

__all__ = ["proprioceptive_stimulus"]


def proprioceptive_stimulus(u):
    """``−(u1, u2)`` from the curvature ``u`` ``(n, 3)`` in the director frame → ``(n, 2)`` (§6)."""
    u = np.asarray(u, dtype=float)
    if u.shape[-1:] != (3,):
        raise ValueError(f"proprioceptive_stimulus: u must have shape (n, 3), got {u.shape}")
    return -u[..., :2]
