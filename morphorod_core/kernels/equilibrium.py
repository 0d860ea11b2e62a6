"""Compiled twins of the warm start of ``mechanics/equilibrium.py``: linear and quadratic
extrapolation of the frames and moments, the largest frame turn."""

from __future__ import annotations

import math

import numpy as np

from .rod import _jit, _quat_exp, _quat_log, _quat_mul, _t_qexp, _t_qlog, _t_qmul


@_jit
def extrapolate(q_prev, q_cur, m_prev, m_cur, ratio):
    """equilibrium.guess: frames q_cur exp(ratio log(q_prev⁻¹ q_cur)) (base kept), moments
    linear."""
    n = q_cur.shape[0]
    q = np.empty_like(q_cur)
    m = np.empty_like(m_cur)
    qc = np.empty(4)
    rel = np.empty(4)
    d = np.empty(3)
    ex = np.empty(4)
    for k in range(n):
        qc[0], qc[1], qc[2], qc[3] = -q_prev[k, 0], -q_prev[k, 1], -q_prev[k, 2], q_prev[k, 3]
        _quat_mul(qc, q_cur[k], rel)
        _quat_log(rel[0], rel[1], rel[2], rel[3], d)
        _quat_exp(ratio * d[0], ratio * d[1], ratio * d[2], ex)
        _quat_mul(q_cur[k], ex, q[k])
        for i in range(3):
            m[k, i] = m_cur[k, i] + ratio * (m_cur[k, i] - m_prev[k, i])
    for i in range(4):
        q[0, i] = q_cur[0, i]
    return q, m


@_jit
def _t_rel_log(a, b, k):
    """log(a_k⁻¹ b_k) of rows k of two (n, 4) quaternion arrays, as a 3-tuple."""
    return _t_qlog(_t_qmul((-a[k, 0], -a[k, 1], -a[k, 2], a[k, 3]),
                           (b[k, 0], b[k, 1], b[k, 2], b[k, 3])))


@_jit
def max_turn(qa, qb):
    """equilibrium.max_turn: the largest rotation angle (rad) between corresponding node frames."""
    worst = 0.0
    for k in range(qa.shape[0]):
        d0, d1, d2 = _t_rel_log(qa, qb, k)
        worst = max(worst, math.sqrt(d0 * d0 + d1 * d1 + d2 * d2))
    return worst


@_jit
def extrapolate_quadratic(q_a, q_b, q_c, m_a, m_b, m_c, la, lb, lc, max_rotation):
    """equilibrium.extrapolate_quadratic: frames q_c exp(la log(q_c⁻¹ q_a)
    + lb log(q_c⁻¹ q_b)) (base kept), moments la m_a + lb m_b + lc m_c. Status 1 (nothing
    extrapolated) if a frame turned more than ``max_rotation`` from b to c, 2 from a to b."""
    n = q_c.shape[0]
    q = np.empty_like(q_c)
    m = np.empty_like(m_c)
    lim2 = max_rotation * max_rotation
    for k in range(n):
        b0, b1, b2 = _t_rel_log(q_c, q_b, k)
        if b0 * b0 + b1 * b1 + b2 * b2 > lim2:
            return q, m, 1
        c0, c1, c2 = _t_rel_log(q_b, q_a, k)
        if c0 * c0 + c1 * c1 + c2 * c2 > lim2:
            return q, m, 2
        a0, a1, a2 = _t_rel_log(q_c, q_a, k)
        ex = _t_qexp(la * a0 + lb * b0, la * a1 + lb * b1, la * a2 + lb * b2)
        q[k, 0], q[k, 1], q[k, 2], q[k, 3] = _t_qmul(
            (q_c[k, 0], q_c[k, 1], q_c[k, 2], q_c[k, 3]), ex)
        for i in range(3):
            m[k, i] = la * m_a[k, i] + lb * m_b[k, i] + lc * m_c[k, i]
    for i in range(4):
        q[0, i] = q_c[0, i]
    return q, m, 0
