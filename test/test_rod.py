"""Rod statics (docs/model.md §3) against closed forms and independent high-accuracy solutions."""

import functools

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from morphorod_core import ShootParams, SolverError
from morphorod_core.mechanics.rod import (RodLoads, centerline, darboux, solve_equilibrium,
                                straight_state)
from morphorod_core.mechanics.rotations import quat_from_two_vectors, quat_to_matrix

P = ShootParams.paper_constant()
EI = P["youngs_modulus"] * P.second_moment
Q = P.weight_per_length
L_CRIT = (7.837 * EI / Q) ** (1.0 / 3.0)  # Greenhill self-weight buckling (§3)
HORIZONTAL = quat_from_two_vectors([0, 0, 1], [1, 0, 0])
UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


def stiffness(n, ei=EI):
    return np.tile([ei, ei, ei * P.torsion_ratio], (n, 1))


def solve(n, length, q=Q, base=UPRIGHT, u_rest=None, tip=(0, 0, 0), ramp=1, guess=None,
          tol=1e-12):
    """Equilibrium of a uniform rod under weight q, with load continuation in `ramp` stages."""
    h = np.full(n, length / n)
    u_rest = np.zeros((n, 3)) if u_rest is None else u_rest
    state = straight_state(n, base) if guess is None else guess
    for lam in np.linspace(0, 1, ramp + 1)[1:]:
        loads = RodLoads(np.tile([0.0, 0.0, -q * lam], (n, 1)), np.asarray(tip, float) * lam)
        state, info = solve_equilibrium(state, h, u_rest, stiffness(n), loads, tol=tol,
                                        check_stability=True)
    return centerline(state.quaternions, h), state, info


def planar_cantilever_tip(length, q=Q):
    """Independent reference: shooting on EI θ'' = q (ℓ − s) cos θ, θ(0) = 0, θ'(ℓ) = 0."""
    def rhs(s, y):
        th, dth, x, z = y
        return [dth, q * (length - s) * np.cos(th) / EI, np.cos(th), np.sin(th)]

    def end(a):
        sol = solve_ivp(rhs, (0, length), [0.0, a, 0.0, 0.0], rtol=1e-12, atol=1e-14)
        return sol.y[:, -1]

    a = brentq(lambda a: end(a)[1], -10.0 / length, 0.0, xtol=1e-14)
    _, _, x, z = end(a)
    return np.array([x, 0.0, z])


def test_small_load_cantilever_matches_linear_theory():
    length = 0.01  # q ℓ³ / EI ≈ 0.016: linear regime
    p, _, _ = solve(32, length, base=HORIZONTAL)
    linear = Q * length**4 / (8 * EI)
    assert abs(-p[-1, 2] - linear) / linear < 5e-3
    assert abs(p[-1, 1]) < 1e-15


def test_large_deflection_cantilever_matches_elastica():
    length = P["length"]  # 6.8 cm horizontal: the tip sags by more than 40 % of the length
    ref = planar_cantilever_tip(length)
    assert -ref[2] > 0.4 * length
    p, _, info = solve(128, length, base=HORIZONTAL, ramp=4)
    assert info.converged and info.residual < 1e-12
    err = np.linalg.norm(p[-1] - ref) / np.linalg.norm(ref)
    assert err < 1e-3


def test_spatial_convergence_is_second_order():
    length = P["length"]
    ref = planar_cantilever_tip(length)
    errors = []
    for n in (8, 16, 32, 64):
        p, _, _ = solve(n, length, base=HORIZONTAL, ramp=4)
        errors.append(np.linalg.norm(p[-1] - ref))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.8), orders
    assert np.all(orders < 2.3), orders


def _tip_offset(length, n=48, stages=10):
    """Tip offset under self-weight with a 10 nN lateral imperfection (load continuation).

    Past buckling the near-straight equilibrium is a saddle; the solver's stability check must
    leave it for the buckled branch (without it the offset would stay sub-millimetre).
    """
    p, _, _ = solve(n, length, tip=(1e-8, 0.0, 0.0), ramp=stages, tol=1e-10)
    return np.hypot(p[-1, 0], p[-1, 1])


def test_self_weight_buckling_critical_length_bracketed():
    below = _tip_offset(0.99 * L_CRIT)
    above = _tip_offset(1.01 * L_CRIT)
    # below: the imperfection gives a ~0.1 mm offset; 1 % above: it buckles by centimetres
    assert below < 2e-4
    assert above > 2e-2
    assert _tip_offset(0.9 * L_CRIT) < 0.2 * below
    assert _tip_offset(1.05 * L_CRIT) > above


def test_constant_rest_curvature_without_load_is_exact_arc_and_helix():
    n, length = 40, 0.05
    kappa, tau = 30.0, 12.0
    u_rest = np.tile([kappa, 0.0, 0.0], (n, 1))
    p, state, _ = solve(n, length, q=0.0, u_rest=u_rest)
    s = np.linspace(0, length, n + 1)
    # rotation about d1 = x: d3(s) = (0, −sin κs, cos κs)
    arc = np.stack([0 * s, -(1 - np.cos(kappa * s)) / kappa, np.sin(kappa * s) / kappa], axis=1)
    assert np.max(np.abs(p - arc)) < 1e-13
    # helix: constant Darboux vector u = (κ, 0, τ); centreline from the exact rotation exp(s [u]×)
    u = np.array([kappa, 0.0, tau])
    p, state, _ = solve(n, length, q=0.0, u_rest=np.tile(u, (n, 1)))
    w = np.linalg.norm(u)
    a = u / w
    z = np.array([0.0, 0.0, 1.0])
    par = a * (a @ z)
    perp = z - par
    cross = np.cross(a, z)
    helix = (par[None] * s[:, None]
             + (np.sin(w * s)[:, None] * perp + (1 - np.cos(w * s))[:, None] * cross) / w)
    assert np.max(np.abs(p - helix)) < 1e-13
    assert np.allclose(darboux(state.quaternions, np.full(n, length / n)), u, atol=1e-9)


@pytest.mark.parametrize("base_dir", [(0, 0, 1), (1, 0, 0), (0.3, -0.5, -0.8)])
def test_directors_orthonormal_in_any_orientation(base_dir):
    base = quat_from_two_vectors([0, 0, 1], base_dir)
    u_rest = np.tile([15.0, -8.0, 4.0], (64, 1))
    _, state, _ = solve(64, 0.06, base=base, u_rest=u_rest, ramp=3)
    R = quat_to_matrix(state.quaternions)
    err = np.abs(np.einsum("nki,nkj->nij", R, R) - np.eye(3))
    assert err.max() < 1e-12
    assert np.allclose(R[0, :, 2], np.asarray(base_dir) / np.linalg.norm(base_dir))


def test_drooping_below_horizontal_solves():
    """A clamp pointing 30° below the horizontal: Euler-angle codes fail here, quaternions don't."""
    d = np.array([np.cos(np.radians(30)), 0.0, -np.sin(np.radians(30))])
    p, _, info = solve(64, P["length"], base=quat_from_two_vectors([0, 0, 1], d), ramp=4)
    assert info.converged
    assert p[-1, 2] < -0.7 * P["length"] * np.sin(np.radians(30))


def test_failure_raises_specific_error():
    n = 16
    h = np.full(n, 0.05 / n)
    loads = RodLoads(np.tile([0.0, 0.0, -1e3], (n, 1)), np.zeros(3))
    with pytest.raises(SolverError, match="did not converge") as exc:
        solve_equilibrium(straight_state(n, HORIZONTAL), h, np.zeros((n, 3)), stiffness(n),
                          loads, max_iter=2)
    assert exc.value.iterations == 2


def test_jacobian_is_exact_against_finite_differences():
    """Newton's quadratic convergence (and the saddle escape) rely on the exact band Jacobian."""
    from morphorod_core.mechanics import rod
    from morphorod_core.mechanics.rotations import quat_exp, quat_mul

    n, length = 5, 0.05
    h = np.full(n, length / n)
    K = np.tile([EI, 1.3 * EI, EI / 1.5], (n, 1))
    rng = np.random.default_rng(0)
    q = quat_exp(rng.standard_normal((n + 1, 3)) * 0.7)
    q[0] = UPRIGHT
    M = rng.standard_normal((n + 1, 3)) * 1e-5
    M[-1] = 0.0
    u_rest = rng.standard_normal((n, 3)) * 5.0
    loads = RodLoads(np.tile([1e-3, 0.0, -Q], (n, 1)), np.array([1e-5, 0.0, 2e-5]))
    n_mid = rod.contact_force_mid(h, loads)
    m_ref = EI / length
    x = rod.RodState(q, M)
    res, phi, Rm = rod.residual(x, h, u_rest, K, n_mid, m_ref)
    pat = rod._Pattern.get(n)
    rows = np.repeat(np.arange(6 * n).reshape(n, 6)[:, :, None], 12, axis=2).reshape(-1)
    dense = np.zeros((6 * n, 6 * n))
    dense[rows[pat.mask], pat.band_cols] = rod._jacobian_blocks(
        phi, Rm, x, h, K, n_mid, m_ref).reshape(-1)[pat.mask]
    eps = 1e-7
    fd = np.zeros_like(dense)
    for j in range(6 * n):  # columns of a 30 x 30 test matrix
        dx = np.zeros(6 * n)
        dx[j] = eps
        dth, dm = rod._split(dx, n)
        xp = rod.RodState(quat_mul(q, quat_exp(dth)), M + m_ref * dm)
        fd[:, j] = (rod.residual(xp, h, u_rest, K, n_mid, m_ref)[0] - res).reshape(-1) / eps
    assert np.abs(dense - fd).max() < 1e-6 * np.abs(fd).max()


# ------------------------------------------------------------------ the stable start at every N
PASSIVE = {"gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 0.0,
           "phototropism.sensitivity": 0.0, "oscillator.sensitivity": 0.0,
           "perturbation.load": (0, 0, 0), "perturbation.tip_force": (0, 0, 0)}


@functools.lru_cache(maxsize=None)
def heavy_cantilever_elastica(length, angle, q=Q):
    """Every planar equilibrium of a heavy cantilever clamped at ``angle`` above the horizontal
    (shooting on EI θ'' = q (ℓ − s) cos θ, θ(0) = angle, θ'(ℓ) = 0, roots of θ'(ℓ) bracketed on
    a grid) → the tip (x, z) of the one of least energy ∫ EI θ'²/2 + q z ds: the stable one."""
    def rhs(s, y):
        th, dth, x, z, e = y
        return [dth, q * (length - s) * np.cos(th) / EI, np.cos(th), np.sin(th),
                0.5 * EI * dth**2 + q * z]

    def end(a):
        return solve_ivp(rhs, (0, length), [angle, a, 0.0, 0.0, 0.0], rtol=1e-10,
                         atol=1e-13).y[:, -1]

    grid = np.linspace(-40.0, 40.0, 41) / length
    ends = [end(a)[1] for a in grid]
    roots = [brentq(lambda a: end(a)[1], a0, a1, xtol=1e-14)
             for a0, a1, f0, f1 in zip(grid, grid[1:], ends, ends[1:]) if f0 * f1 < 0]
    best = min((end(a) for a in roots), key=lambda y: y[4])
    return np.array([best[2], best[3]]), len(roots)


@pytest.mark.parametrize("n", [512, 2048])
def test_the_first_equilibrium_is_the_stable_one_at_every_n(n):
    """Issue 17.13: past 400 elements the start was the curled-back saddle (tip (−0.26, +0.63)ℓ)."""
    from morphorod_core import Shoot
    length = 0.136
    ref, n_roots = heavy_cantilever_elastica(length, np.pi / 4)
    assert n_roots >= 2  # the stable branch and at least one unstable one exist here
    shoot = Shoot(ShootParams.paper_constant(length=length, base_direction=(1, 0, 1), **PASSIVE),
                  n_elements=n)
    tip = shoot.tip[[0, 2]]
    assert np.linalg.norm(tip - ref) < 2e-3 * length, (tip / length, ref / length)


def test_the_straight_column_just_above_greenhill_is_not_returned():
    from morphorod_core import Shoot
    shoot = Shoot(P.replace(length=L_CRIT * 1.0008, **PASSIVE), n_elements=512)
    assert np.hypot(*shoot.tip[:2]) > 0.03 * L_CRIT  # buckled (≈ 0.09 ℓ), not straight
