"""Linear stability of the straight vertical shoot (docs/model.md §10): operator and spectrum.

The reduced model (§4: length fixed, whole organ active, ``E = E0``) is linearized about the
straight vertical equilibrium. Small deflections in 3D split into two identical planar problems
(§10); in one vertical plane, with inclination ``θ(s, t)`` and rest curvature ``κ*(s, t)``:

* moment balance (§3): ``E I (θ_s − κ*)_s + q (ℓ − s) θ = 0``, ``θ(0) = 0``, ``θ_s(ℓ) = κ*(ℓ)``,
  a linear map ``κ* ↦ θ`` (and ``κ* ↦ θ_s``);
* differential growth (§6, director components, ``G = 1/τg`` everywhere):
  ``r τg ∂t u* = β w + η r ŵ`` with ``w → c[h] = −h`` and ``ŵ → −θ_s``, i.e. §10's
  ``τg ∂t κ* = −(β/r) w − η ŵ`` with ``w`` and ``ŵ`` the low-passed delayed ``θ`` and ``θ_s``;
* statoliths (§7), linearized: ``τa ∂t hθ = θ − hθ`` before the gravitropic delay (or ``hθ = θ``).

Discretization
--------------
*In s*: Chebyshev (Gauss) collocation on ``x = s/ℓ ∈ [0, 1]``. The moment balance is solved in
integral form, ``m(s) = ∫_s^ℓ q (ℓ − σ) θ dσ``, ``θ_s = κ* + m/(E I)``, ``θ(0) = 0``, so that
``(I − Q 𝒥 𝓜) θ̂ = 𝒥 κ̂`` with ``Q = q ℓ³ / (E I)``, ``κ̂ = ℓ κ*``, spectral integration matrices
``𝒥`` (from the base) and ``𝓜 = ∫_x^1 (1 − σ) · dσ``; no differentiation matrix is needed and
``θ_s`` comes out as ``κ̂ + Q 𝓜 θ̂``. The operator ``I − Q 𝒥 𝓜`` is singular exactly at
Greenhill's self-weight buckling load ``Q ≈ 7.837`` (:func:`greenhill_load`).

*In time*: the result is a linear retarded DDE ``x' = A0 x + Σ_k B_k x(t − τ_k)`` with two
discrete delays (``τr``, ``τ̃r``), state ``x = (κ̂, hθ, w, ŵ)`` at the collocation nodes. Its
rightmost eigenvalues are approximated by the pseudospectral discretization of the infinitesimal
generator on ``[−τmax, 0]`` (Breda, Maset & Vermiglio, SIAM J. Sci. Comput. 27 (2005) 482),
storing on the past nodes only the components that are actually delayed, and then refined by
Newton's method on the characteristic matrix. Eliminating the memory variables (their blocks are
multiples of the identity) gives the entire ``n_s × n_s`` matrix function

``Δ(λ) = λ τg P(λ) I − (βℓ/r) e^{−λτr} (1 + λτ̃m) S_g − η e^{−λτ̃r} (1 + λτa)(1 + λτm) S_p``,

``P = (1 + λτa)(1 + λτm)(1 + λτ̃m)``, ``S_g = −θ̂(κ̂)``, ``S_p = −ℓθ_s(κ̂)``, whose zeros are
exactly the eigenvalues of the DDE (§10's nonlinear eigenvalue problem). Newton follows the
eigenvalue ``μ(λ)`` of ``Δ(λ)`` closest to zero, ``λ ← λ − μ/μ'`` with
``μ' = yᴴ Δ'(λ) x / yᴴ x``: quadratic convergence also for the semisimple multiple roots of the
weightless case (where ``Δ`` is a multiple of the identity) and of the 3D problem.

The 3D linearization (:func:`spectrum` with ``dimension=3``) is assembled separately from the
director-frame definitions of §6 and §7 (``c[s] = (−s2, s1)``, ``e_j = z · d_j``) and the
vector moment balance; its eigenvalues are those of the planar problem, each twice (pendular and
circular modes).

Structure of the spectrum (useful for reading the results):

* With only gravitropism (η = 0) the characteristic matrix is ``λτgP(λ) I + c(λ) S_g``: the
  spectrum is the union, over the eigenvalues ``μ`` of the elastic map ``θ̂(κ̂)``, of the roots of a
  scalar DDE. ``θ̂(κ̂)`` is compact, so its ``μ_k → 0`` and the eigenvalues accumulate at ``λ = 0``
  from the left (slow, finely wrinkled curvature modes that leave the inclination unchanged and
  that gravitropism alone cannot straighten). The straight shoot is then marginally stable
  below ℓ*: the reported leading growth rate is a tiny negative number that tends to 0 as
  ``n_s`` grows. The instability is the crossing of the pair belonging to the largest (real)
  ``μ``; :func:`critical_length` continues that pair.
* With proprioception (η > 0) the accumulation point moves to the roots of the microgravity
  equation ``λ τg (1 + λτ̃m) + η e^{−λτ̃r} = 0`` and every eigenvalue converges spectrally in
  ``n_s``.

All eigenvalues are in 1/s; a leading pair ``λ = σ ± iω`` grows like ``e^{σ t}`` and oscillates
with angular frequency ``ω`` (period ``2π/ω``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping

import numpy as np
import scipy.linalg as sla
from numpy.polynomial import chebyshev as _cheb
from numpy.polynomial import polynomial as _poly

from ..parameters import ShootParams

__all__ = ["Spectrum", "spectrum", "leading_eigenvalues", "growth_rate", "greenhill_load",
           "greenhill_length", "elastic_operators", "linear_dde", "generator_matrix",
           "characteristic_matrix", "DEFAULT_N_S", "DEFAULT_N_DELAY"]

#: Chebyshev nodes in s for the Newton refinement (Table 1 values: the leading eigenvalue is
#: converged to round-off, ~1e-15 relative, at 16 nodes; 1e-12 at 12).
DEFAULT_N_S = 16
#: Chebyshev nodes on the delay interval for the generator (initial guesses for Newton).
DEFAULT_N_DELAY = 8
#: Chebyshev nodes in s for the generator (initial guesses only: the leading modes are smooth).
DEFAULT_N_S_GENERATOR = 8

_NEWTON_TOL = 1e-13
_NEWTON_MAXIT = 30


# ------------------------------------------------------------------------------------------------
# results
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Spectrum:
    """Rightmost eigenvalues of the linearized reduced model (1/s), sorted by real part.

    ``eigenvalues`` are Newton-refined zeros of the characteristic matrix, distinct, complex pairs
    adjacent (positive imaginary part first); ``multiplicities`` their geometric multiplicities
    (2 for every eigenvalue of the 3D problem); ``approximations`` the generator's eigenvalues
    that seeded them (accuracy of the pseudospectral discretization alone); ``residuals`` the
    smallest ``|μ|`` of the characteristic matrix at each eigenvalue, relative to its norm.
    """

    eigenvalues: np.ndarray
    multiplicities: np.ndarray
    approximations: np.ndarray
    residuals: np.ndarray

    @property
    def leading(self) -> complex:
        return complex(self.eigenvalues[0])

    @property
    def growth_rate(self) -> float:
        """Real part of the leading eigenvalue (1/s): > 0 means unstable."""
        return float(self.eigenvalues[0].real)

    @property
    def frequency(self) -> float:
        """Angular frequency |Im λ| of the leading eigenvalue (rad/s)."""
        return float(abs(self.eigenvalues[0].imag))


# ------------------------------------------------------------------------------------------------
# discretization in s (Chebyshev–Gauss nodes on (0, 1))
# ------------------------------------------------------------------------------------------------
@lru_cache(maxsize=64)
def _chebyshev_operators(n: int):
    """Chebyshev (Gauss) nodes ``x`` on (0, 1), integration from 0 ``J``, Fejér quadrature
    weights ``w`` (∫_0^1), and ``M`` with ``(M f)(x) = ∫_x^1 (1 − σ) f(σ) dσ``; spectrally
    accurate, read-only. Interior nodes keep ``J`` invertible (a node at the clamped base would
    give the collocated integration matrix a spurious null vector, hence a spurious λ = 0)."""
    if n < 3:
        raise ValueError(f"n_s must be >= 3, got {n}")
    k = np.arange(n)
    xi = -np.cos((2 * k + 1) * np.pi / (2 * n))
    x = (1.0 + xi) / 2.0
    vander = _cheb.chebvander(xi, n - 1)
    integrated = np.empty_like(vander)
    ends = np.empty(n)
    for m in range(n):
        c = np.zeros(n)
        c[m] = 1.0
        ci = _cheb.chebint(c, lbnd=-1.0) / 2.0
        integrated[:, m] = _cheb.chebval(xi, ci)
        ends[m] = _cheb.chebval(1.0, ci)
    J = np.linalg.solve(vander.T, integrated.T).T  # integrated @ inv(vander)
    w = np.linalg.solve(vander.T, ends)
    M = (w[None, :] - J) * (1.0 - x)[None, :]
    for a in (x, J, w, M):
        a.setflags(write=False)
    return x, J, w, M


def _load_parameter(params: Mapping) -> float:
    """Q = q ℓ³ / (E I) for the reduced model (E = E0)."""
    p = _as_params(params)
    return p.weight_per_length * p["length"] ** 3 / (p["youngs_modulus"] * p.second_moment)


def elastic_operators(Q: float, n_s: int = DEFAULT_N_S):
    """Nodes and the linear maps of the planar moment balance at load ``Q = q ℓ³ / (E I)``.

    Returns ``(x, T, D)`` with ``x = s/ℓ`` the Chebyshev–Gauss nodes, ``θ = T κ̂`` and
    ``ℓ θ_s = D κ̂`` for ``κ̂ = ℓ κ*`` (§10 moment balance; dimensionless).
    """
    x, J, _, M = _chebyshev_operators(int(n_s))
    A = np.eye(len(x)) - Q * (J @ M)
    T = np.linalg.solve(A, J)
    D = np.eye(len(x)) + Q * (M @ T)
    return x, T, D


def greenhill_load(n_s: int = 32) -> float:
    """Smallest load ``Q = q ℓ³ / (E I)`` at which the straight rod's elastic operator is
    singular: Greenhill's self-weight buckling (§3, ≈ 7.837; exactly (9/4) j²₋₁/₃,₁)."""
    _, J, _, M = _chebyshev_operators(int(n_s))
    mu = np.linalg.eigvals(J @ M)
    real = mu[np.abs(mu.imag) < 1e-9 * np.abs(mu).max()].real
    return float(1.0 / real.max())


def greenhill_length(params: Mapping, n_s: int = 32) -> float:
    """Length (m) at which the straight shoot buckles under its own weight (E = E0, §3)."""
    p = _as_params(params)
    q = p.weight_per_length
    if q <= 0:
        return math.inf
    return (greenhill_load(n_s) * p["youngs_modulus"] * p.second_moment / q) ** (1.0 / 3.0)


# ------------------------------------------------------------------------------------------------
# the linear model: chains of low-pass filters and delays feeding the rest curvature
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Chain:
    """One tropism: ``u*' ∋ gain · lowpass(post) ∘ delay ∘ lowpass(pre) [S u*]``."""

    gain: float  # already divided by τg (1/s)
    S: np.ndarray  # stimulus map on the nondimensional rest strains
    pre: tuple  # low-pass times before the delay (statoliths)
    delay: float
    post: tuple  # low-pass times after the delay (memory)

    @property
    def taus(self) -> tuple:
        return tuple(t for t in self.pre + self.post if t > 0.0)


@dataclass(frozen=True)
class _Model:
    n_u: int
    chains: tuple

    @property
    def taus(self) -> tuple:
        return tuple(t for c in self.chains for t in c.taus)


def _as_params(params) -> ShootParams:
    if isinstance(params, ShootParams):
        return params
    if isinstance(params, Mapping):
        return ShootParams(params)
    raise ValueError(f"expected ShootParams or a mapping of parameters, got {params!r}")


def _readonly(*arrays):
    for a in arrays:
        a.setflags(write=False)
    return arrays


@lru_cache(maxsize=512)
def _stimulus_maps_planar(Q: float, n_s: int):
    """(S_g, S_p): κ̂ ↦ −θ̂ and κ̂ ↦ −ℓθ_s (cached: maps over other parameters reuse them)."""
    _, T, D = elastic_operators(Q, n_s)
    return _readonly(-T, -D)


@lru_cache(maxsize=64)
def _stimulus_maps_3d(Q: float, n_s: int):
    """Stimulus maps of the 3D linearization, assembled from the director-frame definitions.

    Unknowns at each node: rest strains ``(u*1, u*2)``; small rotation vector ``φ`` (world
    components) of the director frame about the reference ``d1 = x, d2 = y, d3 = z`` (§2), so
    ``d_j ≈ d_j0 + φ × d_j0``, ``u ≈ φ_s``. Moment balance (§3) ``m(s) = ∫_s^ℓ d3 × n dσ`` with
    ``n = −q (ℓ − σ) z``, bending ``m_a = E I (u_a − u*_a)``, torsion ``m_3 = K3 u3``.
    Gravitropic stimulus ``c[e] = (−e2, e1)``, ``e_j = z · d_j`` (§6, §7); proprioceptive
    ``−(u1, u2)``.
    """
    x, J, _, M = _chebyshev_operators(int(n_s))
    n = len(x)
    z = np.array([0.0, 0.0, 1.0])
    basis = np.eye(3)
    d0 = basis  # d1, d2, d3 at rest (rows)
    # (δd3) × n per unit q(ℓ−σ): δd3 = φ × z, n = −z
    K = np.array([np.cross(np.cross(basis[i], z), -z) for i in range(3)]).T  # K @ φ
    # director components of the moment: m_j = d_j0 · m (first order)
    Kd = d0 @ K
    # e_j = z · (φ × d_j0), j = 1, 2
    E = np.array([[z @ np.cross(basis[i], d0[j]) for i in range(3)] for j in range(2)])
    c = np.array([[0.0, -1.0], [1.0, 0.0]])  # c[s] = (−s2, s1)
    # φ_s = P_b (u* + m/EI) for bending, and 0 for torsion (m_3 = 0 here: Kd[2] = 0)
    if np.any(np.abs(Kd[2]) > 0):
        raise AssertionError("torsion should decouple at first order")  # pragma: no cover
    Pb = np.zeros((3, 2))  # u*_a enters the bending rotation components along d_a0
    Pb[:, 0] = d0[0]
    Pb[:, 1] = d0[1]
    # φ = kron(J, Pb)(u* + Q kron(M, Kd[:2]) φ)   (nondimensional: φ per κ̂ = ℓ u*)
    I3 = np.eye(3 * n)
    Jb = np.kron(J, Pb)  # (3n, 2n)
    Mm = np.kron(M, Kd[:2])  # (2n, 3n) director bending moments / (E I / ℓ)
    A = I3 - Q * (np.kron(J, Pb) @ Mm)
    Phi = np.linalg.solve(A, Jb)  # φ = Phi κ̂
    U = np.eye(2 * n) + Q * (Mm @ Phi)  # ℓ (u1, u2) = U κ̂
    Sg = np.kron(np.eye(n), c @ E) @ Phi
    Sp = -U
    return _readonly(Sg, Sp)


def _build_model(params, n_s: int, statoliths: bool, dimension: int = 2) -> _Model:
    p = _as_params(params)
    Q = _load_parameter(p)
    tau_g = p["growth_time"]
    beta = p["gravitropism.sensitivity"]
    eta = p["proprioception.sensitivity"]
    gravity_on = p["gravity"] > 0.0 and beta > 0.0
    if dimension == 2:
        Sg, Sp = _stimulus_maps_planar(float(Q), int(n_s))
    elif dimension == 3:
        Sg, Sp = _stimulus_maps_3d(float(Q), int(n_s))
    else:
        raise ValueError(f"dimension must be 2 or 3, got {dimension!r}")
    chains = []
    if gravity_on:
        tau_a = p["statolith_time"] if statoliths else 0.0
        chains.append(_Chain(beta * p["length"] / p["radius"] / tau_g, Sg, (tau_a,),
                             p["gravitropism.reaction_time"], (p["gravitropism.memory_time"],)))
    if eta > 0.0:
        chains.append(_Chain(eta / tau_g, Sp, (), p["proprioception.reaction_time"],
                             (p["proprioception.memory_time"],)))
    return _Model(Sg.shape[0], tuple(chains))


# ------------------------------------------------------------------------------------------------
# ODE form of the DDE, and the pseudospectral generator
# ------------------------------------------------------------------------------------------------
def _dde_matrices(model: _Model):
    """``x' = A0 x + Σ_k B_k x(t − τ_k)``: returns ``A0``, delays (sorted, > 0), ``Bs``."""
    n_u = model.n_u
    sizes = [n_u]
    terms = []  # (row block, col block, delay, matrix)
    eye = np.eye(n_u)

    def lowpass(expr, tau):
        if tau <= 0.0:
            return expr
        b = len(sizes)
        sizes.append(n_u)
        terms.append((b, b, 0.0, -eye / tau))
        for d, blk, M in expr:
            terms.append((b, blk, d, M / tau))
        return [(0.0, b, eye)]

    for ch in model.chains:
        expr = [(0.0, 0, ch.S)]
        for tau in ch.pre:
            expr = lowpass(expr, tau)
        expr = [(d + ch.delay, blk, M) for d, blk, M in expr]
        for tau in ch.post:
            expr = lowpass(expr, tau)
        for d, blk, M in expr:
            terms.append((0, blk, d, ch.gain * M))
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    n = int(offsets[-1])
    A0 = np.zeros((n, n))
    delayed = {}
    for rb, cb, d, M in terms:
        target = A0 if d == 0.0 else delayed.setdefault(d, np.zeros((n, n)))
        target[offsets[rb]:offsets[rb + 1], offsets[cb]:offsets[cb + 1]] += M
    delays = tuple(sorted(delayed))
    return A0, delays, tuple(delayed[d] for d in delays)


def linear_dde(params, n_s: int = DEFAULT_N_S, statoliths: bool = True, dimension: int = 2):
    """The linearized reduced model as a DDE ``x' = A0 x + Σ_k B_k x(t − τ_k)`` (time in s).

    The state stacks the nondimensional rest curvature ``ℓ κ*`` at the ``n_s`` Chebyshev nodes,
    then the statolith, gravitropic and proprioceptive memory fields (those that are present).
    Returns ``(A0, delays, Bs)``.
    """
    return _dde_matrices(_build_model(params, int(n_s), statoliths, dimension))


@lru_cache(maxsize=16)
def _delay_nodes(N: int):
    """Chebyshev extrema on [−1, 0] (θ_0 = 0) and their differentiation matrix."""
    k = np.arange(N + 1)
    t = np.cos(np.pi * k / N)  # 1 .. −1
    c = np.where((k == 0) | (k == N), 2.0, 1.0) * (-1.0) ** k
    X = t[:, None] - t[None, :]
    Dm = (c[:, None] / c[None, :]) / (X + np.eye(N + 1))
    Dm -= np.diag(Dm.sum(axis=1))
    theta = (t - 1.0) / 2.0  # [0, −1]
    return theta, 2.0 * Dm, c


def _lagrange_row(theta: np.ndarray, c: np.ndarray, point: float) -> np.ndarray:
    """Barycentric Lagrange basis on the Chebyshev extrema ``theta`` evaluated at ``point``."""
    diff = point - theta
    hit = np.abs(diff) < 1e-14
    if hit.any():
        row = np.zeros(len(theta))
        row[np.argmax(hit)] = 1.0
        return row
    wts = (1.0 / c) / diff  # barycentric weights of the 2nd kind are (−1)^k δ_k, δ = 1/2 at ends
    return wts / wts.sum()


def generator_matrix(A0, delays, Bs, n_delay: int = DEFAULT_N_DELAY):
    """Pseudospectral (Breda–Maset–Vermiglio) discretization of the DDE's generator.

    Only the components that appear delayed are kept on the ``n_delay`` past Chebyshev nodes of
    ``[−τmax, 0]``. Time is scaled by ``τmax``: the eigenvalues of the returned matrix, divided by
    ``τmax``, approximate the rightmost eigenvalues in 1/s. Returns ``(matrix, τmax)``.
    """
    A0 = np.asarray(A0, dtype=float)
    n = A0.shape[0]
    if not delays:
        return A0.copy(), 1.0
    tau = max(delays)
    N = int(n_delay)
    if N < 1:
        raise ValueError(f"n_delay must be >= 1, got {n_delay}")
    used = np.zeros(n, dtype=bool)
    for B in Bs:
        used |= np.any(B != 0.0, axis=0)
    cols = np.flatnonzero(used)
    m = len(cols)
    theta, Dm, c = _delay_nodes(N)
    size = n + m * N
    G = np.zeros((size, size))
    G[:n, :n] = A0 * tau
    for d, B in zip(delays, Bs):
        row = _lagrange_row(theta, c, -d / tau)
        Bc = B[:, cols] * tau
        G[:n, cols] += row[0] * Bc
        for j in range(1, N + 1):
            if row[j] != 0.0:
                G[:n, n + (j - 1) * m: n + j * m] += row[j] * Bc
    # past nodes: y_i' = Σ_j D_ij y_j, with y_0 = x_0[cols]
    for i in range(1, N + 1):
        r = slice(n + (i - 1) * m, n + i * m)
        G[r, cols] += Dm[i, 0] * np.eye(m)
        for j in range(1, N + 1):
            G[r, n + (j - 1) * m: n + j * m] += Dm[i, j] * np.eye(m)
    return G, tau


# ------------------------------------------------------------------------------------------------
# the characteristic matrix (entire form) and Newton refinement
# ------------------------------------------------------------------------------------------------
def _char_terms(model: _Model):
    """``Δ(λ) = Σ_i p_i(λ) e^{−λ d_i} M_i`` as a list of (poly coefficients, delay, matrix)."""
    taus = model.taus
    full = np.array([1.0])
    for t in taus:
        full = _poly.polymul(full, [1.0, t])
    terms = [(_poly.polymul(full, [0.0, 1.0]), 0.0, None)]  # λ P(λ) I
    for ch in model.chains:
        others = np.array([1.0])
        own = list(ch.taus)
        rest = list(taus)
        for t in own:  # remove this chain's own factors once each
            rest.remove(t)
        for t in rest:
            others = _poly.polymul(others, [1.0, t])
        terms.append((-ch.gain * others, ch.delay, ch.S))
    return terms


def _char_eval(terms, n, lam: complex):
    D = np.zeros((n, n), dtype=complex)
    dD = np.zeros((n, n), dtype=complex)
    for coef, d, M in terms:
        e = np.exp(-lam * d)
        v = _poly.polyval(lam, coef) * e
        dv = (_poly.polyval(lam, _poly.polyder(coef)) - d * _poly.polyval(lam, coef)) * e
        if M is None:
            D[np.diag_indices(n)] += v
            dD[np.diag_indices(n)] += dv
        else:
            D += v * M
            dD += dv * M
    return D, dD


def characteristic_matrix(params, lam: complex, n_s: int = DEFAULT_N_S, statoliths: bool = True,
                          dimension: int = 2):
    """``Δ(λ)`` (entire form, §10 nonlinear eigenvalue problem) and ``Δ'(λ)``; λ in 1/s."""
    model = _build_model(params, int(n_s), statoliths, dimension)
    return _char_eval(_char_terms(model), model.n_u, complex(lam))


def _newton(terms, n, lam0: complex, scale: float):
    """Newton on the eigenvalue μ(λ) of Δ(λ) nearest zero.

    Returns (λ, converged, relative residual, geometric multiplicity)."""
    lam = complex(lam0)
    ok = False
    for _ in range(_NEWTON_MAXIT):
        D, dD = _char_eval(terms, n, lam)
        mu, vl, vr = sla.eig(D, left=True, right=True, check_finite=False)
        i = int(np.argmin(np.abs(mu)))
        x, y = vr[:, i], vl[:, i]
        dmu = (y.conj() @ dD @ x) / (y.conj() @ x)
        if dmu == 0 or not np.isfinite(dmu):
            break
        step = mu[i] / dmu
        lam -= step
        if abs(step) <= _NEWTON_TOL * max(abs(lam), scale):
            ok = True
            break
    D, _ = _char_eval(terms, n, lam)
    mu = np.abs(np.linalg.eigvals(D))
    norm = max(np.linalg.norm(D, 2), 1e-300)
    mult = int(np.sum(mu <= 1e-7 * norm))
    return lam, ok, float(mu.min() / norm), max(mult, 1)


def _sort_key(lam: complex):
    return (-lam.real, -lam.imag)


def spectrum(params, k: int = 4, n_s: int = DEFAULT_N_S, n_delay: int = DEFAULT_N_DELAY,
             statoliths: bool = True, dimension: int = 2, n_s_generator: int | None = None,
             refine: bool = True) -> Spectrum:
    """The ``k`` rightmost distinct eigenvalues of the linearized reduced model (§10).

    ``n_s`` Chebyshev nodes in s for the Newton refinement, ``n_s_generator`` (default
    ``min(n_s, 8)``) and ``n_delay`` for the pseudospectral generator that supplies the initial
    guesses. ``statoliths=False`` senses gravity directly (h = e); ``dimension=3`` uses the 3D
    linearization (every eigenvalue double). ``refine=False`` returns the generator's
    eigenvalues (on ``n_s_generator``) without Newton.
    """
    p = _as_params(params)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    n_s = int(n_s)
    n_gen = int(n_s_generator) if n_s_generator is not None else min(n_s, DEFAULT_N_S_GENERATOR)
    gen_model = _build_model(p, n_gen, statoliths, dimension)
    A0, delays, Bs = _dde_matrices(gen_model)
    G, tau = generator_matrix(A0, delays, Bs, n_delay)
    approx = np.linalg.eigvals(G) / tau
    approx = approx[np.argsort(-approx.real, kind="stable")]
    if not refine:
        a = np.array(sorted(approx, key=_sort_key))[:k]
        return Spectrum(a, np.ones(len(a), dtype=int), a.copy(), np.full(len(a), np.nan))
    model = gen_model if n_gen == n_s else _build_model(p, n_s, statoliths, dimension)
    terms = _char_terms(model)
    scale = 1.0 / max(p["growth_time"], *(model.taus or (1.0,)), *(delays or (1.0,)))
    found = []  # (λ, mult, residual, approx)
    upper = [a for a in approx if a.imag >= -1e-12 * max(abs(a), scale)]
    n_cand = 0
    for a in upper:
        n_cand += 1
        lam, ok, res, mult = _newton(terms, model.n_u, complex(a.real, max(a.imag, 0.0)), scale)
        if not ok:
            continue
        if abs(lam.imag) <= 1e-10 * max(abs(lam), scale):
            lam = complex(lam.real, 0.0)
        lam = complex(lam.real, abs(lam.imag))
        if any(abs(lam - f[0]) <= 1e-8 * max(abs(lam), scale) for f in found):
            continue
        found.append((lam, mult, res, complex(a)))
        # stop once enough eigenvalues (counting conjugates) are found, with margin
        count = sum(1 if f[0].imag == 0 else 2 for f in found)
        if count >= k + 2 and n_cand >= k + 2:
            break
    rows = []
    for lam, mult, res, a in found:
        rows.append((lam, mult, res, a))
        if lam.imag != 0.0:
            rows.append((lam.conjugate(), mult, res, a.conjugate()))
    rows.sort(key=lambda r: _sort_key(r[0]))
    rows = rows[:k]
    return Spectrum(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                    np.array([r[3] for r in rows]), np.array([r[2] for r in rows]))


def leading_eigenvalues(params, k: int = 4, n_s: int = DEFAULT_N_S,
                        n_delay: int = DEFAULT_N_DELAY, statoliths: bool = True) -> np.ndarray:
    """The ``k`` rightmost eigenvalues (1/s) of the planar linearized reduced model (§10),
    sorted by decreasing real part (growth rate), complex pairs adjacent; ``Im λ`` is the angular
    frequency (rad/s). Newton-refined to ~1e-13 relative on ``n_s`` Chebyshev nodes in s."""
    return spectrum(params, k, n_s, n_delay, statoliths).eigenvalues


def growth_rate(params, n_s: int = DEFAULT_N_S, n_delay: int = DEFAULT_N_DELAY,
                statoliths: bool = True) -> float:
    """Real part (1/s) of the leading eigenvalue; > 0: the straight shoot is unstable."""
    return spectrum(params, 1, n_s, n_delay, statoliths).growth_rate
