"""Linear stability of the straight vertical shoot (docs/model.md §10): checks of the elastic operator,
the delay spectrum, the thresholds of §9, and cross-validation against the nonlinear Shoot."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq, curve_fit
from scipy.special import jv, lambertw

from morphorod_core.analysis import stability as st
from morphorod_core.parameters import HOUR, MINUTE, ShootParams

GRAVI = {"proprioception.sensitivity": 0.0}  # α = η = 0: graviceptive case


def _j_minus_third():
    return brentq(lambda x: jv(-1.0 / 3.0, x), 1.0, 2.5, xtol=1e-15)


def _cot_root():
    """x = cot x on (0, π/2): the Hopf phase of λτg(1+λτ) + η e^{−λτ} = 0."""
    return brentq(lambda x: x * math.sin(x) - math.cos(x), 0.1, 1.5, xtol=1e-15)


# --------------------------------------------------------------------------------------------
# elastic operator: Greenhill's self-weight buckling (β = η = 0, λ = 0)
# --------------------------------------------------------------------------------------------
def test_greenhill_singular_length_of_the_elastic_operator():
    j = _j_minus_third()
    exact = 9.0 / 4.0 * j * j  # q ℓ³ / (E I) = 7.8373...
    assert exact == pytest.approx(7.837, abs=1e-3)
    assert st.greenhill_load() == pytest.approx(exact, rel=1e-12)
    # the operator I − Q J M is singular there and its null vector is Greenhill's mode
    # θ ∝ √(1−x) J_{−1/3}((2/3)√Q (1−x)^{3/2})
    x, J, _, M = st._chebyshev_operators(24)
    A = np.eye(len(x)) - exact * (J @ M)
    sv = np.linalg.svd(A, compute_uv=False)
    assert sv[-1] < 1e-12 * sv[0]
    A_off = np.eye(len(x)) - 0.99 * exact * (J @ M)
    assert np.linalg.svd(A_off, compute_uv=False)[-1] > 1e-3
    null = np.linalg.svd(A)[2][-1]
    xi = 1.0 - x
    mode = np.sqrt(xi) * jv(-1.0 / 3.0, 2.0 / 3.0 * math.sqrt(exact) * xi ** 1.5)
    mode[xi == 0] = 1.0
    null *= (mode @ null) / (null @ null)
    assert np.max(np.abs(null - mode)) < 1e-9 * np.max(np.abs(mode))
    # Table 1: ℓ ≈ 7.9 cm (docs/model.md §3)
    p = ShootParams.paper_constant()
    L = st.greenhill_length(p)
    assert p.weight_per_length * L**3 / (p["youngs_modulus"] * p.second_moment) \
        == pytest.approx(exact, rel=1e-12)
    assert L == pytest.approx(0.0793, abs=1e-4)
    # with κ* = 0 the map κ* ↦ θ blows up as ℓ → ℓ_G (the buckling mode needs no rest curvature)
    norms = [np.linalg.norm(st.elastic_operators(f * exact)[1]) for f in (0.9, 0.99, 0.999)]
    assert norms[2] > 8 * norms[1] > 64 * norms[0]


def test_moment_balance_solution_operator_satisfies_the_bvp():
    """θ = T κ̂ solves (θ_s − κ̂)_s + Q (1 − x) θ = 0, θ(0) = 0, θ_s(1) = κ̂(1) (nondimensional)."""
    Q = 5.0
    x, T, D = st.elastic_operators(Q, 32)
    kappa = np.cos(2.0 * x) + x**2
    theta, theta_s = T @ kappa, D @ kappa
    from numpy.polynomial import chebyshev as C

    ct = C.chebfit(2 * x - 1, theta, len(x) - 1)
    cs = C.chebfit(2 * x - 1, theta_s, len(x) - 1)
    assert abs(C.chebval(-1.0, ct)) < 1e-12                      # θ(0) = 0
    assert np.allclose(2 * C.chebval(2 * x - 1, C.chebder(ct)), theta_s, atol=1e-10)
    k1 = math.cos(2.0) + 1.0
    assert C.chebval(1.0, cs) == pytest.approx(k1, abs=1e-11)    # θ_s(1) = κ̂(1)
    m = theta_s - kappa                                            # moment / (E I / ℓ)
    cm = C.chebfit(2 * x - 1, m, len(x) - 1)
    residual = 2 * C.chebval(2 * x - 1, C.chebder(cm)) + Q * (1 - x) * theta
    assert np.max(np.abs(residual)) < 1e-9


# --------------------------------------------------------------------------------------------
# microgravity: a scalar DDE independent of ℓ
# --------------------------------------------------------------------------------------------
def _scalar_rightmost_root(tau_g, eta, tau_r, tau_m):
    """Rightmost root of λ τg (1 + λ τm) + η e^{−λ τr} = 0 by scalar Newton from a grid."""
    f = lambda z: z * tau_g * (1 + z * tau_m) + eta * np.exp(-z * tau_r)
    df = lambda z: tau_g * (1 + 2 * z * tau_m) - eta * tau_r * np.exp(-z * tau_r)
    roots = []
    scale = 1.0 / tau_r
    for re in np.linspace(-2, 1, 13) * scale:
        for im in np.linspace(0, 4, 17) * scale:
            z = complex(re, im)
            for _ in range(100):
                dz = f(z) / df(z)
                z -= dz
                if abs(dz) < 1e-15 * abs(z):
                    break
            if abs(f(z)) < 1e-12 * tau_g * scale and abs(z) < 50 * scale:
                roots.append(z)
    return max(roots, key=lambda z: (round(z.real * tau_r, 9), abs(z.imag)))


def test_microgravity_is_independent_of_length_and_matches_the_scalar_dde():
    p = ShootParams.paper_constant(gravity=0.0)
    tg, eta = p["growth_time"], p["proprioception.sensitivity"]
    tr, tm = p["proprioception.reaction_time"], p["proprioception.memory_time"]
    lams = [st.leading_eigenvalues(p.replace(length=L), k=2)[0] for L in (0.01, 0.068, 0.5, 3.0)]
    for lam in lams[1:]:
        assert abs(lam - lams[0]) < 1e-12 * abs(lams[0])
    direct = _scalar_rightmost_root(tg, eta, tr, tm)
    assert abs(lams[0] - direct) < 1e-10 * abs(direct)
    assert lams[0].real < 0  # stable at τg = 20 h
    # without memory the scalar equation λ τg + η e^{−λτr} = 0 is solved by Lambert's W
    p0 = p.replace(**{"proprioception.memory_time": 0.0})
    w = complex(lambertw(-eta * tr / tg, 0)) / tr
    lam0 = st.leading_eigenvalues(p0, k=1, n_s=6)[0]
    assert abs(lam0 - w) < 1e-10 * abs(w)


def test_microgravity_critical_growth_rate():
    p = ShootParams.paper_constant()  # gravity on: critical_growth_rate removes it
    onset = st.critical_growth_rate(p)
    x = _cot_root()                     # τ̃m = τ̃r = τ: ωτ = x, 1/τg* = x / (η τ sin x)
    tau, eta = 12 * MINUTE, 20.0
    assert onset.growth_rate == pytest.approx(x / (eta * tau * math.sin(x)), rel=1e-10)
    assert onset.frequency == pytest.approx(x / tau, rel=1e-10)
    assert onset.growth_time == pytest.approx(1.0 / onset.growth_rate)
    assert onset.period == pytest.approx(2 * math.pi * tau / x, rel=1e-10)
    # the threshold does not depend on length, β or the radius
    other = st.critical_growth_rate(p.replace(length=0.02, radius=1e-3,
                                               **{"gravitropism.sensitivity": 5.0}))
    assert other.growth_rate == pytest.approx(onset.growth_rate, rel=1e-10)
    mg = p.replace(gravity=0.0)
    for f, sign in ((0.97, -1), (1.03, 1)):
        rate = st.growth_rate(mg.replace(growth_time=1.0 / (f * onset.growth_rate)))
        assert sign * rate > 0
    with pytest.raises(ValueError):
        st.critical_growth_rate(p.replace(**{"proprioception.sensitivity": 0.0}))


# --------------------------------------------------------------------------------------------
# 3D = two planar copies
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("eta", [0.0, 20.0])
def test_3d_spectrum_is_the_planar_one_twice(eta):
    p = ShootParams.paper_constant(**{"proprioception.sensitivity": eta})
    s2 = st.spectrum(p, k=6)
    s3 = st.spectrum(p, k=6, dimension=3)
    assert np.all(s3.multiplicities == 2)
    assert np.all(s2.multiplicities == 1)
    scale = np.abs(s2.eigenvalues).max()
    assert np.max(np.abs(s3.eigenvalues - s2.eigenvalues)) < 1e-10 * scale
    # the 3D generator itself has every rightmost eigenvalue twice
    G, tau = st.generator_matrix(*st.linear_dde(p, n_s=6, dimension=3), n_delay=6)
    ev = np.linalg.eigvals(G) / tau
    top = ev[np.argsort(-ev.real)][:12]
    for lam in top:
        assert np.sum(np.abs(ev - lam) < 1e-7 * scale) == 2


# --------------------------------------------------------------------------------------------
# convergence with resolution
# --------------------------------------------------------------------------------------------
def test_leading_eigenvalue_converges_spectrally_in_s():
    p = ShootParams.paper_constant()
    ref = st.spectrum(p, k=2, n_s=40).leading
    errs = [abs(st.spectrum(p, k=2, n_s=n).leading - ref) / abs(ref) for n in (4, 6, 8, 10, 12)]
    assert all(b < a for a, b in zip(errs, errs[1:]))
    assert errs[0] > 1e-5 and errs[-1] < 1e-10
    assert errs[-1] < 1e-5 * errs[0]
    # the graviceptive Hopf pair, continued by Newton
    g = ShootParams.paper_constant(length=0.07, **GRAVI)
    hopf = st.refine_eigenvalue(g, -8e-5 + 1.0e-3j, n_s=40)
    errs = [abs(st.refine_eigenvalue(g, hopf, n_s=n) - hopf) / abs(hopf) for n in (4, 6, 8, 10, 12)]
    assert all(b < a for a, b in zip(errs, errs[1:])) and errs[-1] < 1e-10


@pytest.mark.parametrize("changes", [
    {},
    {"gravitropism.reaction_time": 7 * MINUTE, "proprioception.reaction_time": 30 * MINUTE},
    {"gravitropism.memory_time": 0.0, "proprioception.memory_time": 0.0},
], ids=["table1", "distinct-delays", "no-memory"])
def test_generator_converges_to_the_newton_refined_eigenvalue(changes):
    """The pseudospectral generator (ODE form) and the characteristic matrix (eliminated form)
    are two independent assemblies of §10: the generator's error decreases spectrally with the
    number of delay nodes down to round-off."""
    p = ShootParams.paper_constant(**changes)
    n_s = 8
    exact = st.spectrum(p, k=2, n_s=n_s, n_s_generator=n_s).leading
    errs = []
    for N in (2, 3, 4, 6, 8, 12, 16):
        approx = st.spectrum(p, k=2, n_s=n_s, n_s_generator=n_s, n_delay=N, refine=False)
        errs.append(abs(approx.leading - exact) / abs(exact))
    assert errs[0] > 1e-4 and errs[-1] < 1e-11
    assert all(b < a for a, b in zip(errs, errs[1:]) if a > 1e-12)
    # Newton converges to the residual floor of the characteristic matrix
    s = st.spectrum(p, k=4)
    assert np.all(s.residuals < 1e-13)


# --------------------------------------------------------------------------------------------
# thresholds in length (§9)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("eta,statoliths", [(0.0, True), (0.0, False), (20.0, True)])
def test_critical_length_is_bracketed(eta, statoliths):
    p = ShootParams.paper_constant(**{"proprioception.sensitivity": eta})
    onset = st.critical_length(p, statoliths=statoliths)
    assert 0.04 < onset.length < st.greenhill_length(p)
    assert onset.period == pytest.approx(2 * math.pi / onset.frequency)
    assert abs(onset.eigenvalue.real) < 1e-12 * abs(onset.eigenvalue)
    below = st.growth_rate(p.replace(length=0.97 * onset.length), statoliths=statoliths)
    above = st.growth_rate(p.replace(length=1.03 * onset.length), statoliths=statoliths)
    assert below < 0 < above
    # the crossing pair is the leading one just above ℓ*, with the onset frequency
    lam = st.leading_eigenvalues(p.replace(length=1.001 * onset.length), k=1,
                                 statoliths=statoliths)[0]
    assert abs(lam.imag) == pytest.approx(onset.frequency, rel=0.01)
    # an explicit bracket gives the same root
    again = st.critical_length(p, bracket=(0.9 * onset.length, 1.05 * onset.length),
                               statoliths=statoliths)
    assert again.length == pytest.approx(onset.length, rel=1e-10)


def test_graviceptive_critical_length_from_the_scalar_reduction():
    """α = η = 0, direct sensing, τm = τr = τ: the crossing mode is the eigenvector of the largest
    eigenvalue μ1 of κ̂ ↦ θ̂, and (βℓ/r) μ1 must reach τg x / (τ sin x), x = cot x."""
    p = ShootParams.paper_constant(**GRAVI)
    onset = st.critical_length(p, statoliths=False)
    L = onset.length
    Q = p.weight_per_length * L**3 / (p["youngs_modulus"] * p.second_moment)
    mu = np.linalg.eigvals(st.elastic_operators(Q, 32)[1])
    mu1 = mu[np.argmax(mu.real)]
    assert abs(mu1.imag) < 1e-12
    x, tau = _cot_root(), 12 * MINUTE
    gain = p["gravitropism.sensitivity"] * L / p["radius"] * mu1.real
    assert gain == pytest.approx(p["growth_time"] * x / (tau * math.sin(x)), rel=1e-9)
    assert onset.frequency == pytest.approx(x / tau, rel=1e-9)


def test_critical_length_needs_weight():
    with pytest.raises(ValueError):
        st.critical_length(ShootParams.paper_constant(gravity=0.0))


def test_proprioception_lowers_critical_length_only_with_long_delay_and_memory():
    """docs/model.md §9: with Table 1's 12 min proprioceptive delay and memory, η = 20 lowers ℓ*; with
    short ones (1 min) proprioception straightens fast enough to raise it."""
    base = st.critical_length(ShootParams.paper_constant(**GRAVI)).length

    def lstar(eta, minutes):
        return st.critical_length(ShootParams.paper_constant(**{
            "proprioception.sensitivity": eta,
            "proprioception.reaction_time": minutes * MINUTE,
            "proprioception.memory_time": minutes * MINUTE})).length

    long_ = lstar(20.0, 12.0)
    short = lstar(5.0, 1.0)
    assert long_ < 0.95 * base
    assert short > 1.01 * base
    assert lstar(20.0, 24.0) < long_  # longer still: lower still


# --------------------------------------------------------------------------------------------
# stability maps
# --------------------------------------------------------------------------------------------
def test_stability_map_graviceptive_shape_and_sign_pattern():
    p = ShootParams.paper_constant(**GRAVI)
    taus = np.array([10.0, 20.0, 40.0]) * HOUR
    lengths = np.array([0.03, 0.05, 0.066, 0.074, 0.078])
    m = st.stability_map(p, "growth_time", taus, "length", lengths)
    assert m.growth_rate.shape == (len(lengths), len(taus)) == m.frequency.shape
    assert m.x_name == "growth_time" and m.y_name == "length"
    for j, tg in enumerate(taus):
        lstar = st.critical_length(p.replace(growth_time=tg)).length
        assert np.array_equal(m.unstable[:, j], lengths > lstar)
    # slower growth is more stable: ℓ* grows with τg, so the unstable set shrinks along x
    assert m.unstable[:, 0].sum() >= m.unstable[:, 1].sum() >= m.unstable[:, 2].sum()
    assert m.unstable[:, 0].sum() > m.unstable[:, 2].sum()


def test_stability_map_microgravity_growth_rate_vs_length():
    p = ShootParams.paper_constant(gravity=0.0)
    crit = st.critical_growth_rate(p).growth_rate
    rates = crit * np.array([0.5, 0.9, 1.1, 2.0])
    lengths = [0.02, 0.07, 0.2]
    m = st.stability_map(p, "length", lengths, "growth_rate", rates, n_s=6)
    assert m.growth_rate.shape == (4, 3)
    assert np.allclose(m.growth_rate, m.growth_rate[:, :1], rtol=1e-10, atol=0)  # no ℓ dependence
    assert np.array_equal(m.unstable[:, 0], rates > crit)
    with pytest.raises(ValueError):
        st.stability_map(p, "lenght", lengths, "growth_rate", rates)


# --------------------------------------------------------------------------------------------
# cross-validation against the nonlinear model
# --------------------------------------------------------------------------------------------
def _simulate(params, hours, n_elements=24, stop_amplitude=2.5e-3):
    from morphorod_core.shoot import Shoot

    shoot = Shoot(params, n_elements=n_elements)
    t, x = [], []
    while shoot.t < hours * HOUR:
        shoot.step()
        t.append(shoot.t)
        x.append(shoot.tip[0])
        if abs(x[-1]) > stop_amplitude:  # stay in the linear regime
            break
    return np.array(t), np.array(x)


def _zero_crossings(t, y):
    i = np.flatnonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def _measure(t, x, t_start):
    """Growth rate and period of the tip's horizontal offset. Model-free first: period from the
    zero crossings, growth rate from the extrema between them; then a least-squares fit of
    e^{σt}(a cos ωt + b sin ωt) + c0 + c1 t + c2 t², whose slow trend (the weakly damped modes) is
    removed before the zero crossings are counted again. Returns (σ_fit, T_fit, σ_ext, T_zc)."""
    keep = t >= t_start
    t, x = t[keep] - t_start, x[keep]
    tz = _zero_crossings(t, x - x.mean())
    assert len(tz) >= 6, "not enough oscillations to measure"
    period0 = 2.0 * (tz[-1] - tz[0]) / (len(tz) - 1)
    peaks = [np.max(np.abs(x[(t > a) & (t < b)])) for a, b in zip(tz[:-1], tz[1:])]
    mids = 0.5 * (tz[:-1] + tz[1:])
    sigma0 = np.polyfit(mids, np.log(peaks), 1)[0]

    def model(t, a, b, sigma, omega, c0, c1, c2):
        trend = c0 + t * (c1 + t * c2)
        return np.exp(sigma * t) * (a * np.cos(omega * t) + b * np.sin(omega * t)) + trend

    popt, _ = curve_fit(model, t, x, p0=[x[0], 0.0, sigma0, 2 * math.pi / period0, 0, 0, 0])
    tz = _zero_crossings(t, x - (popt[4] + t * (popt[5] + t * popt[6])))
    period_zc = 2.0 * (tz[-1] - tz[0]) / (len(tz) - 1)
    return popt[2], 2 * math.pi / abs(popt[3]), sigma0, period_zc


@pytest.mark.parametrize("eta,hours,start", [(20.0, 14.0, 3.0), (0.0, 11.0, 2.0)])
def test_nonlinear_shoot_decays_below_and_grows_above_critical_length(eta, hours, start):
    """Reduced model (paper_constant, Table 1) at ℓ* ± 3 %: the tip's horizontal offset decays
    below and grows above, with the period and growth rate of the crossing pair."""
    pytest.importorskip("morphorod_core.shoot")
    p = ShootParams.paper_constant(**{"proprioception.sensitivity": eta})
    onset = st.critical_length(p)
    for factor, sign in ((0.97, -1.0), (1.03, 1.0)):
        pl = p.replace(length=factor * onset.length)
        lam = st.refine_eigenvalue(pl, onset.eigenvalue)  # the pair that crosses at ℓ*
        t, x = _simulate(pl, hours)
        sigma, period, sigma0, period0 = _measure(t, x, start * HOUR)
        assert sign * sigma > 0 and sign * sigma0 > 0, (factor, sigma, sigma0)
        assert sign * lam.real > 0
        assert period == pytest.approx(2 * math.pi / lam.imag, rel=0.03)
        assert period0 == pytest.approx(2 * math.pi / lam.imag, rel=0.03)
        assert sigma == pytest.approx(lam.real, rel=0.25)


def test_unfollowable_eigenvalue_gives_a_specific_error():
    from morphorod_core.analysis.stability import StabilityError

    rigid = ShootParams.paper_constant(youngs_modulus=1e12, youngs_modulus_mature=1e12,
                                       **{"proprioception.sensitivity": 0.0})
    with pytest.raises(StabilityError, match="could not follow the eigenvalue"):
        st.critical_length(rigid)
