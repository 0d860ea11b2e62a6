"""Compiled twin of the statolith RK4 under the interpolated vertical (``step/sense.py``,
``biology/statoliths.py``, docs/model.md §7)."""

from __future__ import annotations

import math

import numpy as np

from .rod import _jit


# ----------------------------------------------------------------------------- statoliths (§7)
@_jit
def relax_statoliths_lagrange(h0, times, samples, t0, dt, tau_a, max_ratio):
    """statoliths.relax_statoliths_moving with the shoot's vertical: the Lagrange interpolant
    through ``samples`` (k, N, 3) at ``times`` (k,), renormalized (step/sense.py).

    Classical RK4 in ``ceil(dt / (max_ratio τa))`` sub-steps, each renormalized to the sphere.
    """
    n = h0.shape[0]
    n_t = times.shape[0]
    h = h0.copy()
    n_sub = max(1, int(math.ceil(dt / (max_ratio * tau_a))))
    k = dt / n_sub
    w = np.empty(n_t)
    e_a = np.empty((n, 3))  # vertical at the start, middle and end of a sub-step
    e_b = np.empty((n, 3))
    e_c = np.empty((n, 3))
    hs = np.empty((n, 3))
    k1 = np.empty((n, 3))
    k2 = np.empty((n, 3))
    k3 = np.empty((n, 3))
    k4 = np.empty((n, 3))
    t = t0
    _vertical(times, samples, t, w, e_a)
    for _ in range(n_sub):
        _vertical(times, samples, t + 0.5 * k, w, e_b)
        _vertical(times, samples, t + k, w, e_c)
        _rate(e_a, h, tau_a, k1)
        for i in range(n):
            for j in range(3):
                hs[i, j] = h[i, j] + 0.5 * k * k1[i, j]
        _rate(e_b, hs, tau_a, k2)
        for i in range(n):
            for j in range(3):
                hs[i, j] = h[i, j] + 0.5 * k * k2[i, j]
        _rate(e_b, hs, tau_a, k3)
        for i in range(n):
            for j in range(3):
                hs[i, j] = h[i, j] + k * k3[i, j]
        _rate(e_c, hs, tau_a, k4)
        for i in range(n):
            for j in range(3):
                h[i, j] = h[i, j] + (k / 6.0) * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j]
                                                 + k4[i, j])
            s = math.sqrt(h[i, 0] * h[i, 0] + h[i, 1] * h[i, 1] + h[i, 2] * h[i, 2])
            for j in range(3):
                h[i, j] /= s
        t += k
        e_a, e_c = e_c, e_a  # the end of this sub-step is the start of the next
    return h


@_jit
def _lagrange(times, t, w):
    """sense.lagrange_weights into w."""
    m = times.shape[0]
    for i in range(m):
        wi = 1.0
        for j in range(m):
            if i != j:
                wi *= (t - times[j]) / (times[i] - times[j])
        w[i] = wi


@_jit
def _vertical(times, samples, t, w, out):
    _lagrange(times, t, w)
    n = samples.shape[1]
    for i in range(n):
        for j in range(3):
            acc = 0.0
            for s in range(times.shape[0]):
                acc += w[s] * samples[s, i, j]
            out[i, j] = acc
        nrm = math.sqrt(out[i, 0] * out[i, 0] + out[i, 1] * out[i, 1] + out[i, 2] * out[i, 2])
        for j in range(3):
            out[i, j] /= nrm


@_jit
def _rate(e, h, tau_a, out):
    for i in range(h.shape[0]):
        d = e[i, 0] * h[i, 0] + e[i, 1] * h[i, 1] + e[i, 2] * h[i, 2]
        for j in range(3):
            out[i, j] = (e[i, j] - d * h[i, j]) / tau_a
