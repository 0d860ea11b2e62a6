"""The contact references of elastica_reference.py against closed forms, a second numerical
method (collocation, solve_bvp) and their own equilibrium conditions."""

import numpy as np
import pytest
from scipy.integrate import quad, simpson, solve_bvp, solve_ivp
from scipy.optimize import brentq

from elastica_reference import (GROUND_CASE, STOP_CASE, cantilever_against_stop,
                                cantilever_free_tip, heavy_rod_on_ground)

# ------------------------------------------------------------------------------------------
# Reference A: cantilever against a stop
# ------------------------------------------------------------------------------------------
# STOP_CASE: L = 0.1 m, EI = 1e-4 N m², tube radius r = 1 mm, tip force Px = 0.03 N
# (Px L²/EI = 3: the free tip turns by 56.5°). A cylinder of radius 2 mm at mid-height
# (z_c = 0.05 m) and x_c = 0.026 m: the free rod would just graze it at x_c = 0.0314 m, so the
# stop holds it back by about 5 mm; the contact is interior (s_c ≈ 0.59 L) and the tip still
# turns by more than 30°.
FAR = dict(STOP_CASE, x_c=1.0)


def elliptic_cantilever(L, EI, P):
    """Tip of a cantilever under a perpendicular dead tip load from the first integral
    EI θ'²/2 + P sin θ = P sin θ_L (θ from the clamp's tangent, θ'(L) = 0):
    L √(2P/EI) = ∫₀^θL dθ / √(sin θ_L − sin θ), z_tip = √(2 EI sin θ_L / P), and
    x_tip = √(EI/(2P)) ∫₀^θL sin θ dθ / √(sin θ_L − sin θ); θ = θ_L (1 − w²) removes the
    end singularity."""
    def integral(tl, g):
        def f(w):
            th = tl * (1 - w * w)
            # sin θ_L − sin θ written without cancellation: 2 cos((θ_L+θ)/2) sin(θ_L w²/2)
            gap = 2 * np.cos((tl + th) / 2) * np.sin(tl * w * w / 2)
            return 2 * tl * w * g(th) / np.sqrt(gap) if w > 0 else 2 * g(tl) * np.sqrt(
                tl / np.cos(tl))
        return quad(f, 0.0, 1.0, epsabs=0.0, epsrel=1e-12, limit=200)[0]
    tl = brentq(lambda tl: integral(tl, np.ones_like) - L * np.sqrt(2 * P / EI), 1e-9,
                1.5, xtol=1e-15)   # covers the loads used here (theta_L < 86°)
    x = np.sqrt(EI / (2 * P)) * integral(tl, np.sin)
    z = np.sqrt(2 * EI * np.sin(tl) / P)
    return np.array([x, z]), tl


def bvp_cantilever(L, EI, P):
    """The same free cantilever by collocation (solve_bvp) from the Euler–Bernoulli guess."""
    def rhs(s, y):
        return np.vstack([np.sin(y[2]), np.cos(y[2]), y[3], -P * np.cos(y[2]) / EI])

    def bc(ya, yb):
        return np.array([ya[0], ya[1], ya[2], yb[3]])
    s = np.linspace(0.0, L, 101)
    th = P / EI * (L * s - s * s / 2)
    guess = np.vstack([P / EI * (L * s * s / 2 - s ** 3 / 6), s, th, P / EI * (L - s)])
    sol = solve_bvp(rhs, bc, s, guess, tol=1e-10, max_nodes=100000)
    assert sol.success, sol.message
    return sol.y[:2, -1], sol.y[2, -1]


def test_far_stop_gives_the_free_large_deflection_cantilever():
    """With the stop out of reach the reference is the free elastica: equal to the first-integral
    (elliptic) closed form and to a collocation solve of the same ODE."""
    res = cantilever_against_stop(**FAR)
    assert not res["in_contact"] and res["s_contact"] is None
    np.testing.assert_array_equal(res["force"], [0.0, 0.0])
    L, EI, P = FAR["L"], FAR["EI"], FAR["Px"]
    tip, tl = elliptic_cantilever(L, EI, P)
    assert np.degrees(tl) > 50
    np.testing.assert_allclose(res["tip"], tip, rtol=1e-8)
    assert res["theta_tip"] == pytest.approx(tl, rel=1e-8)
    tip_bvp, tl_bvp = bvp_cantilever(L, EI, P)
    np.testing.assert_allclose(res["tip"], tip_bvp, rtol=1e-7)
    assert res["theta_tip"] == pytest.approx(tl_bvp, rel=1e-7)
    np.testing.assert_allclose(cantilever_free_tip(L, EI, P)[0], res["tip"], rtol=1e-12)


@pytest.mark.parametrize("alpha", [1e-4, 1e-3])
def test_small_load_gives_the_euler_bernoulli_deflection(alpha):
    """P L²/EI = alpha small: x_tip = P L³/(3 EI) up to O(alpha²), z_tip = L up to O(alpha²)."""
    L, EI = FAR["L"], FAR["EI"]
    P = alpha * EI / L ** 2
    res = cantilever_against_stop(**dict(FAR, Px=P))
    assert res["tip"][0] == pytest.approx(P * L ** 3 / (3 * EI), rel=alpha)
    assert res["tip"][1] == pytest.approx(L, rel=alpha ** 2)
    assert res["theta_tip"] == pytest.approx(P * L ** 2 / (2 * EI), rel=alpha)


def test_stop_case_is_a_large_deflection_interior_contact():
    """STOP_CASE holds the rod back: interior contact, large tip rotation, a real push."""
    res = cantilever_against_stop(**STOP_CASE)
    free = cantilever_against_stop(**FAR)
    L = STOP_CASE["L"]
    assert res["in_contact"]
    assert 0.3 * L < res["s_contact"] < 0.8 * L
    assert np.degrees(res["theta_tip"]) > 30
    assert res["tip"][0] < free["tip"][0] - 5e-3        # the stop holds the tip back by > 5 mm
    # the free rod would cut through the cylinder
    c = np.array([STOP_CASE["x_c"], STOP_CASE["z_c"]])
    rho = STOP_CASE["r"] + STOP_CASE["R_c"]
    assert np.min(np.hypot(free["x"] - c[0], free["z"] - c[1])) < rho - 1e-3


def test_stop_case_satisfies_its_contact_conditions():
    """Distance r + R_c, tangent perpendicular to the radial line, force along the outward
    radial direction with magnitude > 0, and no penetration anywhere along s."""
    res = cantilever_against_stop(**STOP_CASE, samples=4001)
    c = np.array([STOP_CASE["x_c"], STOP_CASE["z_c"]])
    rho = STOP_CASE["r"] + STOP_CASE["R_c"]
    i = np.searchsorted(res["s"], res["s_contact"])
    cp = res["contact_point"]
    # the sampled curve passes through the contact point
    np.testing.assert_allclose(np.interp(res["s_contact"], res["s"], res["x"]), cp[0], atol=1e-8)
    radial = (cp - c) / np.linalg.norm(cp - c)
    assert np.linalg.norm(cp - c) == pytest.approx(rho, rel=1e-9)
    th_c = np.interp(res["s_contact"], res["s"], res["theta"])
    tangent = np.array([np.sin(th_c), np.cos(th_c)])
    assert abs(tangent @ radial) < 1e-6
    f = np.linalg.norm(res["force"])
    assert f > 1e-3
    np.testing.assert_allclose(res["force"] / f, radial, atol=1e-9)
    gap = np.hypot(res["x"] - c[0], res["z"] - c[1]) - rho
    assert gap.min() > -1e-9
    assert np.argmin(gap) in (i - 1, i)                  # the closest approach is the contact
    assert np.sort(gap)[10] > 1e-7                       # single-point contact, not a wrap


def test_stop_case_balances_forces_and_moments_at_the_clamp():
    """Clamp force + tip force + contact force = 0; the clamp moment (from the clamp curvature)
    balances the moments of the tip and contact forces about the clamp; the shear at the clamp
    read from the curvature's slope (EI θ'' = -n_x at s = 0) is P + F; the first integral
    EI θ'²/2 + n_x sin θ + n_z cos θ is constant on each side of the contact."""
    res = cantilever_against_stop(**STOP_CASE, samples=4001)
    EI, P = STOP_CASE["EI"], np.array([STOP_CASE["Px"], 0.0])
    F, cp, tip = res["force"], res["contact_point"], res["tip"]
    np.testing.assert_allclose(res["clamp_force"] + P + F, 0.0, atol=1e-12)

    def moment_y(pt, force):
        return pt[1] * force[0] - pt[0] * force[1]
    total = res["clamp_moment"] + moment_y(tip, P) + moment_y(cp, F)
    assert abs(total) < 1e-9 * abs(res["clamp_moment"])
    assert res["clamp_moment"] == pytest.approx(-EI * res["kappa"][0], rel=1e-12)
    ds = res["s"][1] - res["s"][0]
    slope = (-3 * res["kappa"][0] + 4 * res["kappa"][1] - res["kappa"][2]) / (2 * ds)
    assert -EI * slope == pytest.approx(P[0] + F[0], rel=1e-5)
    n = np.where(res["s"][:, None] < res["s_contact"], P + F, P)
    h = EI * res["kappa"] ** 2 / 2 + n[:, 0] * np.sin(res["theta"]) + n[:, 1] * np.cos(res["theta"])
    before, after = res["s"] < res["s_contact"], res["s"] > res["s_contact"]
    assert np.ptp(h[before]) < 1e-8 * abs(h).max() and np.ptp(h[after]) < 1e-8 * abs(h).max()


def test_stop_case_agrees_with_collocation():
    """STOP_CASE by solve_bvp: the two segments [0, s_c] and [s_c, L] each mapped onto
    t in [0, 1] (eight states), with the unknown parameters (s_c, f, θ_c); eleven boundary
    conditions: the clamp (3), continuity at s_c (4), the free tip (1) and the contact (3)."""
    g = STOP_CASE
    L, EI, P = g["L"], g["EI"], g["Px"]
    c = np.array([g["x_c"], g["z_c"]])
    rho = g["r"] + g["R_c"]
    free = cantilever_against_stop(**FAR, samples=101)

    def rhs(t, y, p):
        sc, f, thc = p
        nx, nz = P - f * np.cos(thc), f * np.sin(thc)
        out = []
        for seg, length, (fx, fz) in ((y[:4], sc, (nx, nz)), (y[4:], L - sc, (P, 0.0))):
            x, z, th, k = seg
            out += [length * np.sin(th), length * np.cos(th), length * k,
                    -length * (fx * np.cos(th) - fz * np.sin(th)) / EI]
        return np.vstack(out)

    def bc(ya, yb, p):
        sc, f, thc = p
        cp = c + rho * np.array([-np.cos(thc), np.sin(thc)])
        return np.concatenate([ya[:3], yb[:4] - ya[4:], [yb[7]],
                               [yb[2] - thc, yb[0] - cp[0], yb[1] - cp[1]]])
    t = np.linspace(0.0, 1.0, 101)
    sc0, th0 = 0.55 * L, 0.7
    seg1 = [np.interp(sc0 * t, free["s"], free[k]) for k in ("x", "z", "theta", "kappa")]
    seg2 = [np.interp(sc0 + (L - sc0) * t, free["s"], free[k]) for k in ("x", "z", "theta",
                                                                            "kappa")]
    sol = solve_bvp(rhs, bc, t, np.vstack(seg1 + seg2), p=[sc0, 0.01, th0], tol=1e-10,
                    max_nodes=100000)
    assert sol.success, sol.message
    res = cantilever_against_stop(**g)
    sc, f, thc = sol.p
    assert res["s_contact"] == pytest.approx(sc, rel=1e-7)
    np.testing.assert_allclose(res["force"], f * np.array([-np.cos(thc), np.sin(thc)]),
                               rtol=1e-6)
    np.testing.assert_allclose(res["tip"], sol.y[4:6, -1], rtol=1e-8)
    assert res["theta_tip"] == pytest.approx(sol.y[6, -1], rel=1e-8)


def test_contact_force_falls_as_the_stop_moves_out():
    """Moving the stop outward (larger x_c) lowers the contact force monotonically, down to no
    contact and the free solution once the stop is beyond the free rod's path."""
    xs = [0.018, 0.022, STOP_CASE["x_c"], 0.029, 0.031, 0.033]
    results = [cantilever_against_stop(**dict(STOP_CASE, x_c=x)) for x in xs]
    forces = [np.linalg.norm(r["force"]) for r in results]
    assert all(r["in_contact"] for r in results[:-1]) and not results[-1]["in_contact"]
    assert all(a > b for a, b in zip(forces, forces[1:]))
    assert all(a < b for a, b in zip([r["tip"][0] for r in results],
                                     [r["tip"][0] for r in results[1:]]))
    np.testing.assert_allclose(results[-1]["tip"], cantilever_against_stop(**FAR)["tip"],
                               rtol=1e-12)


@pytest.mark.parametrize("bad, words", [(dict(Px=0.0), "Px"), (dict(x_c=0.002), "straight"),
                                        (dict(R_c=-1.0), "R_c")])
def test_stop_rejects_unsupported_input(bad, words):
    with pytest.raises(ValueError, match=words):
        cantilever_against_stop(**dict(STOP_CASE, **bad))


# ------------------------------------------------------------------------------------------
# Reference B: heavy rod on the ground
# ------------------------------------------------------------------------------------------
# GROUND_CASE: L = 0.3 m, EI = 1e-4 N m², tube radius 1 mm, q = 100 ρ_w g π r² = 3.08 N/m,
# clamp at H = 0.05 m: (EI/q)^(1/3) = 3.2 cm, the rod touches down at s_t ≈ 0.11 m with a sag
# (H - r) of 0.45 of that suspended length (the beam theory's a is 6 % short), then lies flat.


def test_small_sag_matches_the_beam_on_a_rigid_floor():
    """Beam theory, ξ = a − x from the touchdown: EI w'''' = −q with w = w' = w'' = 0 at ξ = 0
    gives w = A ξ³ − q ξ⁴ / (24 EI); the clamp's w'(a) = 0 gives A = q a / (18 EI), so
    w(a) = q a⁴ (1/18 − 1/24) / EI = q a⁴ / (72 EI) = H − r: a = (72 EI (H − r) / q)^(1/4).
    The shear at the touchdown is EI w'''(0) = 6 A EI = q a / 3 = R_t, the clamp carries the
    remaining 2 q a / 3, and the clamp moment is EI w''(a) = q a²/3 − q a²/2 = −q a² / 6."""
    g = dict(GROUND_CASE, H=GROUND_CASE["r"] + 1e-6)
    res = heavy_rod_on_ground(**g)
    q, EI = g["q"], g["EI"]
    a = (72 * EI * (g["H"] - g["r"]) / q) ** 0.25
    assert res["in_contact"]
    assert res["s_touchdown"] == pytest.approx(a, rel=1e-5)
    assert res["R_touchdown"] == pytest.approx(q * a / 3, rel=1e-5)
    assert res["clamp_force"][1] == pytest.approx(2 * q * a / 3, rel=1e-5)
    assert res["clamp_moment"] == pytest.approx(-q * a * a / 6, rel=1e-5)
    assert res["lying_length"] == pytest.approx(g["L"] - a, rel=1e-9)
    assert res["total_normal_force"] == pytest.approx(q * (g["L"] - a) + q * a / 3, rel=1e-5)


def test_ground_case_is_a_large_sag_touchdown():
    """GROUND_CASE: a sag of 0.3-0.5 of the suspended length, well off the beam result, with the
    clamp and touchdown conditions met and the tube above the floor everywhere."""
    res = heavy_rod_on_ground(**GROUND_CASE, samples=4001)
    g = GROUND_CASE
    a = res["s_touchdown"]
    assert res["in_contact"] and 0.2 * g["L"] < a < 0.6 * g["L"]
    assert 0.3 < (g["H"] - g["r"]) / a < 0.5
    assert a > 1.03 * (72 * g["EI"] * (g["H"] - g["r"]) / g["q"]) ** 0.25
    assert res["R_touchdown"] > 0
    s, z, phi, kappa = res["s"], res["z"], res["phi"], res["kappa"]
    assert (res["x"][0], z[0], phi[0]) == pytest.approx((0.0, g["H"], 0.0), abs=1e-10)
    # just before the touchdown (ξ = s_t - s) the shear R_t shapes the rod:
    # φ' = R_t ξ / EI, φ = -R_t ξ² / (2 EI), z - r = R_t ξ³ / (6 EI), up to O(q ξ / R_t)
    near = (s < a) & (s > a - 2.5e-4)
    xi, k = a - s[near], res["R_touchdown"] / g["EI"]
    np.testing.assert_allclose(kappa[near], k * xi, rtol=2e-2)
    np.testing.assert_allclose(phi[near], -k * xi ** 2 / 2, rtol=2e-2)
    np.testing.assert_allclose(z[near] - g["r"], k * xi ** 3 / 6, rtol=2e-2)
    assert z.min() >= g["r"] - 1e-12
    np.testing.assert_allclose(z[s > a], g["r"], atol=1e-12)
    assert res["tip"][1] == pytest.approx(g["r"])
    assert res["lying_length"] == pytest.approx(g["L"] - a)


def test_ground_case_balances_forces_and_moments():
    """Clamp vertical force (read from the shear EI φ''(0) = −n_z(0)) + total normal force = q L;
    the clamp moment (EI φ'(0)) balances the weight of the suspended part and the touchdown
    reaction about the clamp (the lying part's weight and floor load cancel)."""
    res = heavy_rod_on_ground(**GROUND_CASE, samples=4001)
    g = GROUND_CASE
    s, x, kappa = res["s"], res["x"], res["kappa"]
    ds = s[1] - s[0]
    slope = (-3 * kappa[0] + 4 * kappa[1] - kappa[2]) / (2 * ds)
    clamp_fz = g["EI"] * slope                              # -n_z(0)
    assert clamp_fz == pytest.approx(res["clamp_force"][1], rel=1e-5)
    assert clamp_fz + res["total_normal_force"] == pytest.approx(g["q"] * g["L"], rel=1e-5)
    assert res["clamp_moment"] == pytest.approx(g["EI"] * kappa[0], rel=1e-12)
    a = res["s_touchdown"]
    susp = s <= a
    xs = np.append(x[susp], np.interp(a, s, x))
    ss = np.append(s[susp], a)
    x_t = np.interp(a, s, x)
    # y moments about the clamp: a vertical force F_z at x gives -x F_z
    weight = simpson(g["q"] * xs, x=ss)
    total = res["clamp_moment"] + weight - res["R_touchdown"] * x_t
    assert abs(total) < 1e-7 * weight


def test_ground_case_agrees_with_collocation():
    """The suspended part by solve_bvp with the unknown parameters (a, R_t): six boundary
    conditions (clamp x, z, φ; touchdown z = r, φ = 0, φ' = 0) for four states + two
    parameters, from the beam-theory guess."""
    g = GROUND_CASE
    q, EI, H, r = g["q"], g["EI"], g["H"], g["r"]
    a0 = (72 * EI * (H - r) / q) ** 0.25

    def rhs(t, y, p):
        a, rt = p
        nz = rt - q * a * (1 - t)
        c = np.cos(y[2])
        return a * np.vstack([c, np.sin(y[2]), y[3], -c * nz / EI])

    def bc(ya, yb, p):
        return np.array([ya[0], ya[1] - H, ya[2], yb[1] - r, yb[2], yb[3]])
    t = np.linspace(0, 1, 101)
    xi = a0 * (1 - t)
    A = q * a0 / (18 * EI)
    w = A * xi ** 3 - q * xi ** 4 / (24 * EI)
    dw = -(3 * A * xi ** 2 - q * xi ** 3 / (6 * EI))
    d2w = 6 * A * xi - q * xi ** 2 / (2 * EI)
    guess = np.vstack([a0 * t, r + w, dw, d2w])
    sol = solve_bvp(rhs, bc, t, guess, p=[a0, q * a0 / 3], tol=1e-10, max_nodes=100000)
    assert sol.success, sol.message
    res = heavy_rod_on_ground(**g)
    assert res["s_touchdown"] == pytest.approx(sol.p[0], rel=1e-7)
    assert res["R_touchdown"] == pytest.approx(sol.p[1], rel=1e-6)
    assert res["clamp_moment"] == pytest.approx(EI * sol.y[3, 0], rel=1e-6)


def test_rod_hanging_clear_of_the_floor_is_not_in_contact():
    """Clamped higher than the rod is long, the heavy rod hangs free: no floor force, the clamp
    carries the whole weight and the moment of the weight, and the tube clears the floor."""
    g = dict(GROUND_CASE, H=GROUND_CASE["L"] + 0.01)
    res = heavy_rod_on_ground(**g, samples=4001)
    assert not res["in_contact"] and res["s_touchdown"] is None
    assert res["total_normal_force"] == 0.0
    np.testing.assert_allclose(res["clamp_force"], [0.0, g["q"] * g["L"]])
    assert res["tip"][1] > g["r"]
    assert np.degrees(res["phi"][-1]) < -89                  # it hangs (nearly) straight down
    weight = simpson(g["q"] * res["x"], x=res["s"])
    assert res["clamp_moment"] == pytest.approx(-weight, rel=1e-5)


@pytest.mark.parametrize("bad, words", [(dict(H=5e-4), "clamp height"), (dict(q=0.0), "q"),
                                        (dict(L=0.1), "tip"), (dict(H=0.2), "sag too large")])
def test_ground_rejects_unsupported_input(bad, words):
    with pytest.raises(ValueError, match=words):
        heavy_rod_on_ground(**dict(GROUND_CASE, **bad))


def shooting_hanging_tip(L, EI, q, H):
    """Tip of the free heavy cantilever by single shooting on the clamp curvature (fine for
    moderate q L³/EI, where no boundary layer forms): EI φ'' = cos φ q (L - s), φ'(L) = 0."""
    def rhs(s, y):
        return [np.cos(y[2]), np.sin(y[2]), y[3], np.cos(y[2]) * q * (L - s) / EI]

    def end(k0):
        return solve_ivp(rhs, (0, L), [0, H, 0, k0], method="DOP853", rtol=1e-11,
                         atol=1e-13).y[:, -1]
    k0 = brentq(lambda k: end(k)[3], -q * L * L / (2 * EI), 0.0, xtol=1e-14)
    return end(k0)[:2], EI * k0


@pytest.mark.parametrize("q", [1e-5, 1000.0 * 9.81 * np.pi * 1e-3 ** 2])   # light; water, r = 1 mm
def test_rod_clear_of_the_floor_hangs_as_the_shooting_solution(q):
    """Out of reach of the floor the reference is the free heavy cantilever: equal to single
    shooting at the water-density weight (q L³/EI ≈ 8, a large sag), and to the Euler–Bernoulli
    tip drop q L⁴ / (8 EI) for a light rod."""
    g = dict(GROUND_CASE, q=q, H=0.25)
    res = heavy_rod_on_ground(**g)
    assert not res["in_contact"]
    tip, m0 = shooting_hanging_tip(g["L"], g["EI"], q, g["H"])
    np.testing.assert_allclose(res["tip"], tip, rtol=1e-7, atol=1e-10)
    assert res["clamp_moment"] == pytest.approx(m0, rel=1e-6)
    if q < 1e-3:
        drop = q * g["L"] ** 4 / (8 * g["EI"])
        assert g["H"] - res["tip"][1] == pytest.approx(drop, rel=1e-3)
    else:
        assert g["H"] - res["tip"][1] > 0.1
