"""Vectorized SO(3) and unit-quaternion utilities (quaternions as ``(x, y, z, w)``).

Frames are stored as unit quaternions: singularity-free in any orientation (docs/model.md §2), unlike the
reference's Euler angles. Relative rotations between neighbouring frames go through exp/log maps,
which keeps frames orthonormal to round-off (docs/model.md §3).
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-4  # below this angle, Taylor series replace the closed forms


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]×`` of ``v`` (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (np.cross without its axis bookkeeping)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` of (..., 4) arrays in (x, y, z, w) order."""
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    px, py, pz, pw = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 1] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 2] = pw * qz + px * qy - py * qx + pz * qw
    out[..., 3] = pw * qw - px * qx - py * qy - pz * qz
    return out


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (inverse of a unit quaternion)."""
    q = np.array(q, dtype=float, copy=True)
    q[..., :3] *= -1.0
    return q


def quat_exp(phi: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector ``phi`` (..., 3)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.sqrt(np.einsum("...i,...i->...", phi, phi))
    half = 0.5 * theta
    small = theta < _SMALL
    safe = np.where(small, 1.0, theta)
    # sin(θ/2)/θ with its series 1/2 − θ²/48
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([phi * k[..., None], np.cos(half)[..., None]], axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (..., 3) of unit quaternions, angle in [0, π] (the shorter way round)."""
    q = np.asarray(q, dtype=float)
    sign = np.where(q[..., 3] < 0.0, -1.0, 1.0)[..., None]
    v = q[..., :3] * sign
    w = q[..., 3] * sign[..., 0]
    sn = np.sqrt(np.einsum("...i,...i->...", v, v))
    theta = 2.0 * np.arctan2(sn, w)
    small = sn < 0.5 * _SMALL
    safe = np.where(small, 1.0, sn)
    # θ / sin(θ/2), with its series 2/w (1 − sn²/(3w²)) for small sn (then w ≈ 1)
    k = np.where(small, (2.0 / w) * (1.0 - sn**2 / (3.0 * w**2)), theta / safe)
    return v * k[..., None]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) whose columns are the rotated x, y, z axes."""
    q = np.asarray(q, float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (yy + zz)
    out[..., 0, 1] = 2 * (xy - wz)
    out[..., 0, 2] = 2 * (xz + wy)
    out[..., 1, 0] = 2 * (xy + wz)
    out[..., 1, 1] = 1 - 2 * (xx + zz)
    out[..., 1, 2] = 2 * (yz - wx)
    out[..., 2, 0] = 2 * (xz - wy)
    out[..., 2, 1] = 2 * (yz + wx)
    out[..., 2, 2] = 1 - 2 * (xx + yy)
    return out


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q, float)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_from_two_vectors(a, b) -> np.ndarray:
    """The minimal rotation taking unit vector ``a`` onto unit vector ``b`` (3,) -> (4,)."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    c = np.dot(a, b)
    if c < -1.0 + 1e-12:  # antiparallel: half turn about any axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return np.array([*axis, 0.0])
    q = np.array([*np.cross(a, b), 1.0 + c])
    return q / np.linalg.norm(q)


def _coefficients(phi: np.ndarray):
    """θ, θ², and the flags for small angles."""
    theta2 = np.einsum("...i,...i->...", phi, phi)
    theta = np.sqrt(theta2)
    return theta, theta2, theta < _SMALL


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """J_r(φ): exp(φ + δ) ≈ exp(φ) exp(J_r(φ) δ)."""
    theta, theta2, small = _coefficients(phi)
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - theta2 / 120.0, (safe - np.sin(safe)) / safe**3)
    K = skew(phi)
    KK = K @ K
    return np.eye(3) - a[..., None, None] * K + b[..., None, None] * KK


def right_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """J_r(φ)⁻¹: log(exp(φ) exp(δ)) ≈ φ + J_r(φ)⁻¹ δ."""
    theta, theta2, small = _coefficients(phi)
    safe = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0 + theta2 / 720.0,
                 1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
    K = skew(phi)
    return np.eye(3) + 0.5 * K + c[..., None, None] * (K @ K)
