"""Compiled twins of ``mechanics/rod.py`` (and the small rotation helpers of
``mechanics/rotations.py`` every kernel shares): residual, exact band Jacobian, band LU and solve
as LAPACK's ``dgbtf2``/``dgbtrs``, the Newton loop with trust region and backtracking, the
centreline. See the package docstring for the switch and the cache.
"""

from __future__ import annotations

import math

import numpy as np

try:  # pragma: no cover - exercised by whichever environment runs the tests
    import numba
except ImportError:  # pragma: no cover
    numba = None

_BAND = 8  # sub- and super-diagonals of the rod Jacobian (rod._BAND)
_KV = 2 * _BAND  # row of the diagonal in LAPACK band storage (kl rows on top for the fill-in)

# status codes of newton()
OK, NOT_CONVERGED, SINGULAR = 0, 1, 2


def _jit(fn):
    return numba.njit(cache=True, nogil=True)(fn) if numba is not None else fn


# ----------------------------------------------------------------------------- small 3-vector ops
@_jit
def _quat_log(x, y, z, w, out):
    """rotations.quat_log of one quaternion into out[0:3] (:func:`_t_qlog`)."""
    out[0], out[1], out[2] = _t_qlog((x, y, z, w))


@_jit
def _quat_exp(p0, p1, p2, out):
    """rotations.quat_exp of one rotation vector into out[0:4] (:func:`_t_qexp`)."""
    out[0], out[1], out[2], out[3] = _t_qexp(p0, p1, p2)


@_jit
def _quat_mul(p, q, out):
    """rotations.quat_mul p ⊗ q, (x, y, z, w)."""
    px, py, pz, pw = p[0], p[1], p[2], p[3]
    qx, qy, qz, qw = q[0], q[1], q[2], q[3]
    out[0] = pw * qx + px * qw + py * qz - pz * qy
    out[1] = pw * qy - px * qz + py * qw + pz * qx
    out[2] = pw * qz + px * qy - py * qx + pz * qw
    out[3] = pw * qw - px * qx - py * qy - pz * qz


@_jit
def _quat_to_matrix(q, R):
    """rotations.quat_to_matrix of one quaternion into R (3, 3)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    R[0, 0] = 1 - 2 * (yy + zz)
    R[0, 1] = 2 * (xy - wz)
    R[0, 2] = 2 * (xz + wy)
    R[1, 0] = 2 * (xy + wz)
    R[1, 1] = 1 - 2 * (xx + zz)
    R[1, 2] = 2 * (yz - wx)
    R[2, 0] = 2 * (xz - wy)
    R[2, 1] = 2 * (yz + wx)
    R[2, 2] = 1 - 2 * (xx + yy)


@_jit
def _chord_coefficients(p0, p1, p2):
    """rod._chord_coefficients: θ², w2(θ), g(θ)."""
    theta2 = p0 * p0 + p1 * p1 + p2 * p2
    theta = math.sqrt(theta2)
    if theta < 1e-2:
        w2 = 1.0 / 24.0 - theta2 / 1920.0 + theta2 * theta2 / 322560.0
        g = -1.0 / 960.0 + theta2 / 80640.0
    else:
        t = theta
        s, c = math.sin(0.5 * t), math.cos(0.5 * t)
        t2 = t * t
        w2 = (1.0 - 2.0 * s / t) / t2
        g = (-2.0 - c) / (t2 * t2) + 6.0 * s / (t2 * t2 * t)
    return theta2, w2, g


# ----------------------------------------------------------------------------- value tuples
# The per-element routines work on value tuples (a 3×3 matrix is a row-major 9-tuple):
# scratch-array views cost ~25 ns per 3×3 product in reference counting and aliasing,
# tuples ~2 ns.
@_jit
def _t_qmul(p, q):
    """_quat_mul on 4-tuples."""
    px, py, pz, pw = p
    qx, qy, qz, qw = q
    return (pw * qx + px * qw + py * qz - pz * qy, pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw, pw * qw - px * qx - py * qy - pz * qz)


@_jit
def _t_qlog(q):
    """_quat_log (rotations.quat_log) of a 4-tuple."""
    x, y, z, w = q
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    sn = math.sqrt(x * x + y * y + z * z)
    theta = 2.0 * math.atan2(sn, w)
    if sn < 0.5e-4:
        k = (2.0 / w) * (1.0 - sn * sn / (3.0 * (w * w)))
    else:
        k = theta / sn
    return x * k, y * k, z * k


@_jit
def _t_qexp(p0, p1, p2):
    """_quat_exp (rotations.quat_exp) as a 4-tuple."""
    theta = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    half = 0.5 * theta
    if theta < 1e-4:
        k = 0.5 - theta * theta / 48.0
    else:
        k = math.sin(half) / theta
    return p0 * k, p1 * k, p2 * k, math.cos(half)


@_jit
def _t_qmat(q):
    """_quat_to_matrix of a 4-tuple."""
    x, y, z, w = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy))


@_jit
def _t_mm(a, b):
    """a @ b."""
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
            a[0] * b[2] + a[1] * b[5] + a[2] * b[8], a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
            a[3] * b[1] + a[4] * b[4] + a[5] * b[7], a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
            a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


@_jit
def _t_mm_bt(a, b):
    """a @ bᵀ (the same products, summed in the same order, as a @ bᵀ written out)."""
    return _t_mm(a, _t_tr(b))


@_jit
def _t_lin(a, sa, b, sb):
    """sa a + sb b."""
    return (sa * a[0] + sb * b[0], sa * a[1] + sb * b[1], sa * a[2] + sb * b[2],
            sa * a[3] + sb * b[3], sa * a[4] + sb * b[4], sa * a[5] + sb * b[5],
            sa * a[6] + sb * b[6], sa * a[7] + sb * b[7], sa * a[8] + sb * b[8])


@_jit
def _t_so3(p0, p1, p2, a, b):
    """I + a [p]× + b [p]×² (the form of J_r and J_r⁻¹)."""
    x00, x11, x22 = -(p1 * p1 + p2 * p2), -(p0 * p0 + p2 * p2), -(p0 * p0 + p1 * p1)
    x01, x02, x12 = p0 * p1, p0 * p2, p1 * p2
    return (1.0 + b * x00, -a * p2 + b * x01, a * p1 + b * x02,
            a * p2 + b * x01, 1.0 + b * x11, -a * p0 + b * x12,
            -a * p1 + b * x02, a * p0 + b * x12, 1.0 + b * x22)


@_jit
def _t_right_jacobian(p0, p1, p2):
    """rotations.right_jacobian: I − a [φ]× + b [φ]×² (series below 1e-4 rad)."""
    theta2 = p0 * p0 + p1 * p1 + p2 * p2
    theta = math.sqrt(theta2)
    if theta < 1e-4:
        a = 0.5 - theta2 / 24.0
        b = 1.0 / 6.0 - theta2 / 120.0
    else:
        a = (1.0 - math.cos(theta)) / (theta * theta)
        b = (theta - math.sin(theta)) / (theta * theta * theta)
    return _t_so3(p0, p1, p2, -a, b)


@_jit
def _t_right_jacobian_inv(p0, p1, p2):
    """rotations.right_jacobian_inv: I + ½ [φ]× + c [φ]×² (series below 1e-4 rad)."""
    theta2 = p0 * p0 + p1 * p1 + p2 * p2
    theta = math.sqrt(theta2)
    if theta < 1e-4:
        c = 1.0 / 12.0 + theta2 / 720.0
    else:
        c = 1.0 / (theta * theta) - (1.0 + math.cos(theta)) / (2.0 * theta * math.sin(theta))
    return _t_so3(p0, p1, p2, 0.5, c)


@_jit
def _t_tr(a):
    """aᵀ."""
    return (a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8])


@_jit
def _t_scale(a, s):
    """s a."""
    return (s * a[0], s * a[1], s * a[2], s * a[3], s * a[4], s * a[5], s * a[6], s * a[7],
            s * a[8])


@_jit
def _t_scale_rows(a, s0, s1, s2):
    """diag(s0, s1, s2) a."""
    return (s0 * a[0], s0 * a[1], s0 * a[2], s1 * a[3], s1 * a[4], s1 * a[5], s2 * a[6],
            s2 * a[7], s2 * a[8])


@_jit
def _t_skew(v0, v1, v2):
    """[v]×."""
    return (0.0, -v2, v1, v2, 0.0, -v0, -v1, v0, 0.0)


@_jit
def _t_store(out, e, a):
    """out[e] = a for out (n, 3, 3)."""
    out[e, 0, 0], out[e, 0, 1], out[e, 0, 2] = a[0], a[1], a[2]
    out[e, 1, 0], out[e, 1, 1], out[e, 1, 2] = a[3], a[4], a[5]
    out[e, 2, 0], out[e, 2, 1], out[e, 2, 2] = a[6], a[7], a[8]


# ----------------------------------------------------------------------------- residual
@_jit
def residual(q, m, h, u_rest, K, n_mid, m_ref, res, phi, Rm):
    """rod.residual: fills res (N, 6), phi (N, 3), Rm (N, 3, 3); returns (max |r|, Σ r²)."""
    n = h.shape[0]
    norm = 0.0
    merit = 0.0
    qb = (q[0, 0], q[0, 1], q[0, 2], q[0, 3])
    for e in range(n):
        qa = qb
        qb = (q[e + 1, 0], q[e + 1, 1], q[e + 1, 2], q[e + 1, 3])
        p0, p1, p2 = _t_qlog(_t_qmul((-qa[0], -qa[1], -qa[2], qa[3]), qb))
        R = _t_qmat(_t_qmul(qa, _t_qexp(0.5 * p0, 0.5 * p1, 0.5 * p2)))
        phi[e, 0], phi[e, 1], phi[e, 2] = p0, p1, p2
        _t_store(Rm, e, R)
        M0 = 0.5 * (m[e, 0] + m[e + 1, 0])
        M1 = 0.5 * (m[e, 1] + m[e + 1, 1])
        M2 = 0.5 * (m[e, 2] + m[e + 1, 2])
        he = h[e]
        # R_midᵀ M̄
        mu0 = R[0] * M0 + R[3] * M1 + R[6] * M2
        mu1 = R[1] * M0 + R[4] * M1 + R[7] * M2
        mu2 = R[2] * M0 + R[5] * M1 + R[8] * M2
        r0 = p0 - he * (u_rest[e, 0] + mu0 / K[e, 0])
        r1 = p1 - he * (u_rest[e, 1] + mu1 / K[e, 1])
        r2 = p2 - he * (u_rest[e, 2] + mu2 / K[e, 2])
        theta2, w2, _ = _chord_coefficients(p0, p1, p2)
        c0 = w2 * p0 * p2
        c1 = w2 * p1 * p2
        c2 = w2 * p2 * p2 + (1.0 - w2 * theta2)
        d0 = R[0] * c0 + R[1] * c1 + R[2] * c2
        d1 = R[3] * c0 + R[4] * c1 + R[5] * c2
        d2 = R[6] * c0 + R[7] * c1 + R[8] * c2
        f0, f1, f2 = n_mid[e, 0], n_mid[e, 1], n_mid[e, 2]
        r3 = (m[e + 1, 0] - m[e, 0] + he * (d1 * f2 - d2 * f1)) / m_ref
        r4 = (m[e + 1, 1] - m[e, 1] + he * (d2 * f0 - d0 * f2)) / m_ref
        r5 = (m[e + 1, 2] - m[e, 2] + he * (d0 * f1 - d1 * f0)) / m_ref
        res[e, 0], res[e, 1], res[e, 2] = r0, r1, r2
        res[e, 3], res[e, 4], res[e, 5] = r3, r4, r5
        merit += r0 * r0
        merit += r1 * r1
        merit += r2 * r2
        merit += r3 * r3
        merit += r4 * r4
        merit += r5 * r5
        norm = max(norm, abs(r0), abs(r1), abs(r2), abs(r3), abs(r4), abs(r5))
    if merit != merit:  # a NaN anywhere
        norm = math.nan
    return norm, merit


# ----------------------------------------------------------------------------- Jacobian
@_jit
def _scatter(ab, row, col, M):
    """Block (3×3 tuple M) at matrix rows row.., columns col.. into the band storage of
    :func:`band_jacobian` (``ab[j, kl + ku + i − j] = A[i, j]``)."""
    for j in range(3):
        k = _KV + row - col - j
        ab[col + j, k] = M[j]
        ab[col + j, k + 1] = M[3 + j]
        ab[col + j, k + 2] = M[6 + j]


@_jit
def band_jacobian(phi, Rm, m, h, K, n_mid, m_ref, ab):
    """rod._jacobian_blocks scattered into band storage ``ab`` (6N, 3·8+1), zeroed here.

    ``ab`` is LAPACK's band storage transposed (``ab[j, kl + ku + i − j] = A[i, j]``), so each
    matrix column is contiguous, as in LAPACK's Fortran order.
    """
    n = h.shape[0]
    ab[:, :] = 0.0
    eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    neg_eye = (-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
    for e in range(n):
        p0, p1, p2 = phi[e, 0], phi[e, 1], phi[e, 2]
        Jri = _t_right_jacobian_inv(p0, p1, p2)
        h0, h1, h2 = 0.5 * p0, 0.5 * p1, 0.5 * p2
        Jrh = _t_right_jacobian(h0, h1, h2)
        E = _t_qmat(_t_qexp(h0, h1, h2))
        # mid-frame perturbation ε = A δ_e + B δ_{e+1}: A = Eᵀ − ½ J_r(φ/2) J_r⁻¹(φ)ᵀ,
        # B = ½ J_r(φ/2) J_r⁻¹(φ)
        A = _t_lin(_t_tr(E), 1.0, _t_mm_bt(Jrh, Jri), -0.5)
        B = _t_scale(_t_mm(Jrh, Jri), 0.5)
        R = (Rm[e, 0, 0], Rm[e, 0, 1], Rm[e, 0, 2], Rm[e, 1, 0], Rm[e, 1, 1], Rm[e, 1, 2],
             Rm[e, 2, 0], Rm[e, 2, 1], Rm[e, 2, 2])
        M0 = 0.5 * (m[e, 0] + m[e + 1, 0])
        M1 = 0.5 * (m[e, 1] + m[e + 1, 1])
        M2 = 0.5 * (m[e, 2] + m[e + 1, 2])
        mu0 = R[0] * M0 + R[3] * M1 + R[6] * M2
        mu1 = R[1] * M0 + R[4] * M1 + R[7] * M2
        mu2 = R[2] * M0 + R[5] * M1 + R[8] * M2
        he = h[e]
        hc0, hc1, hc2 = he / K[e, 0], he / K[e, 1], he / K[e, 2]
        # G = h K⁻¹ [μ]×; G A and G B
        Smu = _t_skew(mu0, mu1, mu2)
        GA = _t_scale_rows(_t_mm(Smu, A), hc0, hc1, hc2)
        GB = _t_scale_rows(_t_mm(Smu, B), hc0, hc1, hc2)
        # HN = (h / m_ref) [n]× R_mid
        HN = _t_scale(_t_mm(_t_skew(n_mid[e, 0], n_mid[e, 1], n_mid[e, 2]), R), he / m_ref)
        theta2, w2, g = _chord_coefficients(p0, p1, p2)
        Sc = _t_skew(w2 * p0 * p2, w2 * p1 * p2, w2 * p2 * p2 + (1.0 - w2 * theta2))
        # ∂c/∂φ (rod._chord_jacobian): w2 φ3 I + w2 φ e3ᵀ − 2 w2 e3 φᵀ + g v φᵀ, v = φ φ3 − θ² e3
        u0, u1, u2 = g * (p0 * p2), g * (p1 * p2), g * (p2 * p2 - theta2)
        d = w2 * p2
        C = (d + u0 * p0, u0 * p1, w2 * p0 + u0 * p2,
             u1 * p0, d + u1 * p1, w2 * p1 + u1 * p2,
             -2.0 * w2 * p0 + u2 * p0, -2.0 * w2 * p1 + u2 * p1,
             d + w2 * p2 - 2.0 * w2 * p2 + u2 * p2)
        # D_e = HN ([c]× A + Cphi Jriᵀ), D_e1 = HN ([c]× B − Cphi Jri)
        DE = _t_mm(HN, _t_lin(_t_mm(Sc, A), 1.0, _t_mm_bt(C, Jri), 1.0))
        DE1 = _t_mm(HN, _t_lin(_t_mm(Sc, B), 1.0, _t_mm(C, Jri), -1.0))
        # ∂r1/∂m̃ for each of m̃_e and m̃_{e+1}: −½ m_ref h K⁻¹ R_midᵀ
        s = -0.5 * m_ref
        dmu = (s * hc0 * R[0], s * hc0 * R[3], s * hc0 * R[6],
               s * hc1 * R[1], s * hc1 * R[4], s * hc1 * R[7],
               s * hc2 * R[2], s * hc2 * R[5], s * hc2 * R[8])
        # rows 6e + (0..5); columns δ_e = 6e−3, m_e = 6e, δ_{e+1} = 6e+3, m_{e+1} = 6e+6
        r0 = 6 * e
        if e > 0:  # δ_0 ≡ 0
            _scatter(ab, r0, r0 - 3, _t_lin(_t_tr(Jri), -1.0, GA, -1.0))
            _scatter(ab, r0 + 3, r0 - 3, DE)
        _scatter(ab, r0, r0, dmu)
        _scatter(ab, r0 + 3, r0, neg_eye)
        _scatter(ab, r0, r0 + 3, _t_lin(Jri, 1.0, GB, -1.0))
        _scatter(ab, r0 + 3, r0 + 3, DE1)
        if e < n - 1:  # M_N ≡ 0
            _scatter(ab, r0, r0 + 6, dmu)
            _scatter(ab, r0 + 3, r0 + 6, eye)


# ----------------------------------------------------------------------------- band LU (LAPACK)
# On the flat buffer with unsigned running offsets and a column's 8 multipliers in registers:
# 2-D signed indexing (a negative-index fix-up per access, which also blocks vectorization) and
# reloading the multipliers (the compiler cannot prove the update does not overwrite them)
# cost 2/3 of the time. The arithmetic and its order are dgbtf2's, so the factors are LAPACK's.
_U = numba.uint64 if numba is not None else int


@_jit
def band_lu(ab, kl, ku, piv):
    """In-place LU with partial pivoting of a band matrix (LAPACK dgbtf2; storage transposed as
    in :func:`band_jacobian`, so ``ab.T`` is what ``dgbtrf`` returns; C-contiguous).

    Returns 0, or j + 1 if the pivot of column j is exactly zero (LAPACK's info)."""
    n = ab.shape[0]
    a = ab.reshape(-1)
    ld = _U(ab.shape[1])
    kv = kl + ku
    down = ld - _U(1)  # from row i of column c to row i of column c + 1
    info = 0
    ju = 0
    for j in range(n):
        km = min(kl, n - 1 - j)
        dj = _U(j) * ld + _U(kv)  # the diagonal of column j
        jp = 0
        big = abs(a[dj])
        for p in range(1, km + 1):
            v = abs(a[dj + _U(p)])
            if v > big:
                big = v
                jp = p
        piv[j] = j + jp
        ujp = _U(jp)
        if a[dj + ujp] == 0.0:
            if info == 0:
                info = j + 1
            continue
        ju = max(ju, min(j + ku + jp, n - 1))
        if jp != 0:  # swap rows j and j + jp in columns j..ju
            r = dj
            for c in range(j, ju + 1):
                tmp = a[r + ujp]
                a[r + ujp] = a[r]
                a[r] = tmp
                r += down
        rp = 1.0 / a[dj]
        if km == 8:  # all but the last 8 columns of the rod's band (kl = 8)
            l1 = a[dj + _U(1)] * rp
            l2 = a[dj + _U(2)] * rp
            l3 = a[dj + _U(3)] * rp
            l4 = a[dj + _U(4)] * rp
            l5 = a[dj + _U(5)] * rp
            l6 = a[dj + _U(6)] * rp
            l7 = a[dj + _U(7)] * rp
            l8 = a[dj + _U(8)] * rp
            a[dj + _U(1)], a[dj + _U(2)], a[dj + _U(3)], a[dj + _U(4)] = l1, l2, l3, l4
            a[dj + _U(5)], a[dj + _U(6)], a[dj + _U(7)], a[dj + _U(8)] = l5, l6, l7, l8
            r = dj
            for c in range(j + 1, ju + 1):  # rank-1 update of columns j+1..ju (dger)
                r += down
                y = a[r]
                if y != 0.0:
                    a[r + _U(1)] -= l1 * y
                    a[r + _U(2)] -= l2 * y
                    a[r + _U(3)] -= l3 * y
                    a[r + _U(4)] -= l4 * y
                    a[r + _U(5)] -= l5 * y
                    a[r + _U(6)] -= l6 * y
                    a[r + _U(7)] -= l7 * y
                    a[r + _U(8)] -= l8 * y
        elif km > 0:
            for p in range(1, km + 1):
                a[dj + _U(p)] *= rp
            r = dj
            for c in range(j + 1, ju + 1):
                r += down
                y = a[r]
                if y != 0.0:
                    for p in range(1, km + 1):
                        a[r + _U(p)] -= a[dj + _U(p)] * y
    return info


@_jit
def band_solve(ab, kl, ku, piv, b):
    """Solve with the factors of :func:`band_lu` in place (LAPACK dgbtrs, no transpose); unsigned
    offsets as in :func:`band_lu`."""
    n = ab.shape[0]
    a = ab.reshape(-1)
    ld = _U(ab.shape[1])
    kv = kl + ku
    for j in range(n - 1):  # L y = P b
        lm = min(kl, n - 1 - j)
        uj = _U(j)
        ul = _U(piv[j])
        bj = b[ul]
        if ul != uj:
            b[ul] = b[uj]
            b[uj] = bj
        if bj != 0.0:
            dj = uj * ld + _U(kv)
            if lm == 8:
                b[uj + _U(1)] -= a[dj + _U(1)] * bj
                b[uj + _U(2)] -= a[dj + _U(2)] * bj
                b[uj + _U(3)] -= a[dj + _U(3)] * bj
                b[uj + _U(4)] -= a[dj + _U(4)] * bj
                b[uj + _U(5)] -= a[dj + _U(5)] * bj
                b[uj + _U(6)] -= a[dj + _U(6)] * bj
                b[uj + _U(7)] -= a[dj + _U(7)] * bj
                b[uj + _U(8)] -= a[dj + _U(8)] * bj
            else:
                for p in range(1, lm + 1):
                    b[uj + _U(p)] -= a[dj + _U(p)] * bj
    for j in range(n - 1, -1, -1):  # U x = y
        uj = _U(j)
        bj = b[uj]
        if bj != 0.0:
            dj = uj * ld + _U(kv)
            bj /= a[dj]
            b[uj] = bj
            off = dj - uj  # column j's row i is at off + i
            for i in range(max(0, j - kv), j):
                b[_U(i)] -= a[off + _U(i)] * bj


# ----------------------------------------------------------------------------- Newton
@_jit
def newton(q, m, h, u_rest, K, n_mid, m_ref, tol, max_iter, max_rotation_step):
    """rod._newton without the stability machinery, in place on copies of q (N+1, 4), m (N+1, 3).

    Returns (q, m, phi, Rm, iterations, residual norm, status) with status OK, NOT_CONVERGED
    (also for a non-finite residual) or SINGULAR (then ``iterations`` is the zero pivot + 1).
    """
    n = h.shape[0]
    size = 6 * n
    q = q.copy()
    m = m.copy()
    m[n, :] = 0.0
    res = np.empty((n, 6))
    phi = np.empty((n, 3))
    Rm = np.empty((n, 3, 3))
    q_t = np.empty_like(q)
    m_t = np.empty_like(m)
    res_t = np.empty((n, 6))
    phi_t = np.empty((n, 3))
    Rm_t = np.empty((n, 3, 3))
    ab = np.zeros((size, 3 * _BAND + 1))  # LAPACK band storage, transposed
    piv = np.empty(size, np.int64)
    dx = np.empty(size)
    dth = np.zeros((n + 1, 3))
    dm = np.zeros((n + 1, 3))
    norm, merit = residual(q, m, h, u_rest, K, n_mid, m_ref, res, phi, Rm)
    it = 0
    while not norm < tol:
        if it >= max_iter or not math.isfinite(norm):
            return q, m, phi, Rm, it, norm, NOT_CONVERGED
        it += 1
        band_jacobian(phi, Rm, m, h, K, n_mid, m_ref, ab)
        info = band_lu(ab, _BAND, _BAND, piv)
        if info != 0:
            return q, m, phi, Rm, info, norm, SINGULAR
        for e in range(n):
            for i in range(6):
                dx[6 * e + i] = -res[e, i]
        band_solve(ab, _BAND, _BAND, piv, dx)
        # rod._split: dx → rotation increments (δ_0 = 0) and scaled moments (M_N = 0)
        dm[0, :] = dx[0:3]
        for k in range(1, n):
            for i in range(3):
                dth[k, i] = dx[6 * k - 3 + i]
                dm[k, i] = dx[6 * k + i]
        for i in range(3):
            dth[n, i] = dx[6 * n - 3 + i]
        big = 0.0
        for k in range(n + 1):
            for i in range(3):
                big = max(big, abs(dth[k, i]))
        step = min(1.0, max_rotation_step / max(big, 1e-300))
        while True:
            for k in range(n + 1):
                x0, x1, x2, x3 = _t_qmul((q[k, 0], q[k, 1], q[k, 2], q[k, 3]),
                                         _t_qexp(step * dth[k, 0], step * dth[k, 1],
                                                 step * dth[k, 2]))
                s = math.sqrt(x0 ** 2 + x1 ** 2 + x2 ** 2 + x3 ** 2)
                q_t[k, 0], q_t[k, 1], q_t[k, 2], q_t[k, 3] = x0 / s, x1 / s, x2 / s, x3 / s
                for i in range(3):
                    m_t[k, i] = m[k, i] + step * m_ref * dm[k, i]
            norm_t, merit_t = residual(q_t, m_t, h, u_rest, K, n_mid, m_ref, res_t, phi_t,
                                       Rm_t)
            if merit_t < (1.0 - 1e-4 * step) * merit or step < 1e-6:
                break
            step *= 0.5
        q, q_t = q_t, q
        m, m_t = m_t, m
        res, res_t = res_t, res
        phi, phi_t = phi_t, phi
        Rm, Rm_t = Rm_t, Rm
        norm, merit = norm_t, merit_t
        if step < 1e-6 and norm < math.sqrt(tol):
            break  # stagnation in a flat valley (rod._newton)
    return q, m, phi, Rm, it, norm, OK


# ----------------------------------------------------------------------------- geometry
@_jit
def centerline(phi, Rm, h, base):
    """rod.centerline from the element frames: p_{e+1} = p_e + h_e R_mid,e c(φ_e)."""
    n = h.shape[0]
    p = np.empty((n + 1, 3))
    p[0, 0], p[0, 1], p[0, 2] = base[0], base[1], base[2]
    a0 = a1 = a2 = 0.0  # running sum from the base, added to it last (as the numpy cumsum)
    for e in range(n):
        p0, p1, p2 = phi[e, 0], phi[e, 1], phi[e, 2]
        theta2, w2, _ = _chord_coefficients(p0, p1, p2)
        c0 = w2 * p0 * p2
        c1 = w2 * p1 * p2
        c2 = w2 * p2 * p2 + (1.0 - w2 * theta2)
        R = Rm[e]
        he = h[e]
        a0 += he * (R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2)
        a1 += he * (R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2)
        a2 += he * (R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2)
        p[e + 1, 0] = a0 + base[0]
        p[e + 1, 1] = a1 + base[1]
        p[e + 1, 2] = a2 + base[2]
    return p


@_jit
def positions_from_frames(q, h, base):
    """rod.centerline from the node quaternions directly (element frames computed on the
    fly: φ = log(q_e⁻¹ q_{e+1}), R_mid = R(q_e exp(φ/2))), for the contact solve's many trial
    evaluations."""
    n = h.shape[0]
    p = np.empty((n + 1, 3))
    p[0, 0], p[0, 1], p[0, 2] = base[0], base[1], base[2]
    a0 = a1 = a2 = 0.0
    for e in range(n):
        qa = (q[e, 0], q[e, 1], q[e, 2], q[e, 3])
        qb = (q[e + 1, 0], q[e + 1, 1], q[e + 1, 2], q[e + 1, 3])
        p0, p1, p2 = _t_qlog(_t_qmul((-qa[0], -qa[1], -qa[2], qa[3]), qb))
        R = _t_qmat(_t_qmul(qa, _t_qexp(0.5 * p0, 0.5 * p1, 0.5 * p2)))
        theta2, w2, _ = _chord_coefficients(p0, p1, p2)
        c0 = w2 * p0 * p2
        c1 = w2 * p1 * p2
        c2 = w2 * p2 * p2 + (1.0 - w2 * theta2)
        he = h[e]
        a0 += he * (R[0] * c0 + R[1] * c1 + R[2] * c2)
        a1 += he * (R[3] * c0 + R[4] * c1 + R[5] * c2)
        a2 += he * (R[6] * c0 + R[7] * c1 + R[8] * c2)
        p[e + 1, 0] = a0 + base[0]
        p[e + 1, 1] = a1 + base[1]
        p[e + 1, 2] = a2 + base[2]
    return p
