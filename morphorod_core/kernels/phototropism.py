"""Compiled twin of the point-lamp stimulus of ``step/sense.py`` / ``biology/phototropism.py``
(docs/model.md §6)."""

from __future__ import annotations

import math

from .rod import _jit


@_jit
def lamp_stimulus(nodes, R, far, lamps, inten, radius, half, out):
    """phototropism.light_vector + point_phototropic_stimulus for the last ``len(R)`` elements:
    the light vector at each element's midpoint (``far`` already weighted), the lamps' distance
    clamped to ``radius``, then ``g(|v|) c[v̂]`` in the element's directors into ``out`` (n, 2)."""
    n = R.shape[0]
    first = nodes.shape[0] - n - 1
    r2 = radius * radius
    for i in range(n):
        x0 = 0.5 * (nodes[first + i, 0] + nodes[first + i + 1, 0])
        x1 = 0.5 * (nodes[first + i, 1] + nodes[first + i + 1, 1])
        x2 = 0.5 * (nodes[first + i, 2] + nodes[first + i + 1, 2])
        v0, v1, v2 = far[0], far[1], far[2]
        for k in range(lamps.shape[0]):
            d0 = lamps[k, 0] - x0
            d1 = lamps[k, 1] - x1
            d2 = lamps[k, 2] - x2
            dd = d0 * d0 + d1 * d1 + d2 * d2
            if dd < r2:
                dd = r2
            if dd > 0.0:
                w = inten[k] / (dd * math.sqrt(dd))
                v0 += w * d0
                v1 += w * d1
                v2 += w * d2
        norm = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if norm == 0.0:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            continue
        g = 1.0 if half <= 0.0 else norm / (norm + half)
        u0, u1, u2 = v0 / norm, v1 / norm, v2 / norm
        s1 = u0 * R[i, 0, 0] + u1 * R[i, 1, 0] + u2 * R[i, 2, 0]
        s2 = u0 * R[i, 0, 1] + u1 * R[i, 1, 1] + u2 * R[i, 2, 1]
        out[i, 0] = -s2 * g
        out[i, 1] = s1 * g
