"""Tip-growth kinematics (docs/model.md §4) and lignification (§5) against their closed forms."""

import io
import math

import numpy as np
import pytest

from morphorod_core.biology.growth import GrowthClock, GrowthKinematics, make_profile
from morphorod_core.mechanics.mesh import split_long_elements, split_long_elements_sigma
from morphorod_core.biology.lignification import youngs_modulus
from morphorod_core.parameters import DAY, HOUR, ShootParams

TAU = 20 * HOUR
L0, LG = 0.068, 0.06
NAMED = ("uniform", "linear", "bell")
# unnormalized callables with the same normalized shape as the named profiles
CALLABLES = {"uniform": lambda x: 3.0 + 0.0 * x, "linear": lambda x: 1.0 - x,
             "bell": lambda x: x * (1.0 - x)}


def all_profiles():
    """Named profiles, a callable one, and a callable that is none of the named ones."""
    return [*NAMED, CALLABLES["bell"], lambda x: 1.0 + np.cos(3.0 * x) ** 2]


def gauss(f, a, b, n=64):
    """Gauss–Legendre quadrature of f over [a, b] (vectorized in a, b)."""
    z, w = np.polynomial.legendre.leggauss(n)
    a, b = np.asarray(a, float), np.asarray(b, float)
    tt = 0.5 * (a[..., None] + b[..., None]) + 0.5 * (b - a)[..., None] * z
    return 0.5 * (b - a) * (f(tt) @ w)


# ---------------------------------------------------------------------------- length laws (§4)
def test_length_is_linear_when_initial_length_exceeds_zone():
    for l0 in (L0, LG):
        kin = GrowthKinematics(l0, LG, TAU)
        t = np.linspace(0.0, 10 * TAU, 1001)
        np.testing.assert_allclose(kin.length(t), l0 + LG * t / TAU, rtol=1e-12, atol=0)


def test_length_is_exponential_then_linear_for_short_shoot():
    l0 = 0.02
    kin = GrowthKinematics(l0, LG, TAU)
    tc = TAU * math.log(LG / l0)
    t = np.linspace(0.0, 5 * TAU, 2001)
    exact = np.where(t < tc, l0 * np.exp(t / TAU), LG + LG * (t - tc) / TAU)
    np.testing.assert_allclose(kin.length(t), exact, rtol=1e-12, atol=0)
    assert abs(kin.length(tc) - LG) < 1e-14 * LG


# ---------------------------------------------------------------------------- material map (§4)
def test_material_map_and_stretch_match_closed_form_when_mature_base():
    kin = GrowthKinematics(L0, LG, TAU)
    S = np.concatenate([np.linspace(0.0, L0 - LG, 7), np.linspace(L0 - LG, L0, 41)[1:]])
    t = np.linspace(0.0, 4 * TAU, 97)[:, None]
    length = L0 + LG * t / TAU
    mature0 = S <= L0 - LG
    with np.errstate(divide="ignore"):
        t_star = np.where(mature0, -(L0 - LG - S) * TAU / LG, TAU * np.log(LG / (L0 - S)))
    in_zone = t < t_star
    s_exact = np.where(mature0, S, np.where(
        in_zone, length - (L0 - S) * np.exp(t / TAU), (L0 + LG * t_star / TAU) - LG))
    with np.errstate(divide="ignore"):
        g_exact = np.where(mature0, 1.0, np.where(in_zone, np.exp(t / TAU),
                                                   LG / np.where(mature0, 1.0, L0 - S)))
    np.testing.assert_allclose(kin.arclength(S, t), s_exact, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(kin.stretch(S, t), g_exact, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(kin.in_zone(S, t), in_zone)
    np.testing.assert_allclose(kin.exit_time(S), t_star, rtol=1e-12, atol=1e-9)
    assert kin.exit_time(L0) == math.inf
    assert np.all(kin.arclength(S[mature0], t) == S[mature0])  # s = S exactly
    # frozen points do not move at all once out of the zone
    frozen = (kin.exit_time(S) < TAU) & ~mature0
    assert frozen.sum() >= 5
    a = kin.arclength(S[frozen], 1.5 * TAU)
    assert np.all(kin.arclength(S[frozen], 40 * TAU) == a)


def test_material_map_matches_closed_form_for_short_shoot():
    l0 = 0.02
    kin = GrowthKinematics(l0, LG, TAU)
    tc = TAU * math.log(LG / l0)
    S = np.linspace(0.0, l0, 51)
    t = np.linspace(0.0, 6 * TAU, 121)[:, None]
    length = np.where(t < tc, l0 * np.exp(t / TAU), LG + LG * (t - tc) / TAU)
    with np.errstate(divide="ignore"):
        t_star = tc - TAU * np.log1p(-S / l0)  # distance ℓg(1 − S/ℓ0)e^{(t−tc)/τg} reaches ℓg
        frozen_s = -LG * np.log1p(-S / l0)
    dist = LG * (1 - S / l0) * np.exp((t - tc) / TAU)
    s_exact = np.where(t < tc, S * np.exp(t / TAU), np.where(t < t_star, length - dist, frozen_s))
    np.testing.assert_allclose(kin.arclength(S, t), s_exact, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(kin.exit_time(S), t_star, rtol=1e-12)
    with np.errstate(divide="ignore"):
        g_exact = np.where(t < t_star, np.exp(t / TAU), LG / (l0 - S))
    np.testing.assert_allclose(kin.stretch(S, t), g_exact, rtol=1e-12)


@pytest.mark.parametrize("l0", [L0, 0.02])
@pytest.mark.parametrize("profile", all_profiles())
def test_stretch_is_derivative_of_map(profile, l0):
    kin = GrowthKinematics(l0, LG, TAU, profile=profile)
    S = np.linspace(0.0, l0, 60)[1:-1]
    h = 1e-6 * l0
    for t in (0.3 * TAU, 1.7 * TAU, 5 * TAU):
        fd = (kin.arclength(S + h, t) - kin.arclength(S - h, t)) / (2 * h)
        np.testing.assert_allclose(kin.stretch(S, t), fd, rtol=2e-6)


@pytest.mark.parametrize("l0", [L0, 0.02])
@pytest.mark.parametrize("profile", all_profiles())
def test_velocity_is_integral_of_regr(profile, l0):
    """The growth law itself: ∂t s(S) = ∫_0^s G ds′ = ∫_0^S G γ dS′, and ∂t ℓ likewise (§4)."""
    kin = GrowthKinematics(l0, LG, TAU, profile=profile)
    for t in (0.4 * TAU, 2.5 * TAU):
        # integrate in current arc length, split at the zone boundary where G jumps
        length = kin.length(t)
        s_grid = np.linspace(0, length, 4001)
        if length > LG:
            s_grid = np.union1d(s_grid, [length - LG])
        s_mat = kin.material_coordinate(s_grid, t)
        v_quad = np.concatenate([[0.0], np.cumsum(gauss(
            lambda SS: kin.regr(SS, t) * kin.stretch(SS, t), s_mat[:-1], s_mat[1:], 8))])
        dt = 1e-4 * TAU
        v_fd = (kin.arclength(s_mat, t + dt) - kin.arclength(s_mat, t - dt)) / (2 * dt)
        scale = LG / TAU
        smooth = np.abs(kin.exit_time(s_mat) - t) > dt  # s(t) has a kink when a point exits
        assert np.max(np.abs(v_fd - v_quad)[smooth]) < 1e-6 * scale
        dl = (kin.length(t + dt) - kin.length(t - dt)) / (2 * dt)
        assert abs(dl - v_quad[-1]) < 1e-6 * scale


@pytest.mark.parametrize("profile", all_profiles())
def test_regr_integral_equals_quadrature_of_regr(profile):
    kin = GrowthKinematics(L0, LG, TAU, profile=profile)
    kin.set_growth_time(2.2 * TAU, 0.5 * TAU)  # a τg change inside one of the steps
    S = np.concatenate([np.linspace(0, L0, 97), L0 - np.logspace(-15, -3, 10)])
    t_star = kin.exit_time(S)
    for t0, t1 in ((0.0, 0.5 * TAU), (1.3 * TAU, 1.3 * TAU + 45.0), (2.0 * TAU, 3.0 * TAU)):
        cuts = np.sort(np.stack(np.broadcast_arrays(t0, np.clip(t_star, t0, t1),
                                                    np.clip(2.2 * TAU, t0, t1), t1)), axis=0)
        quad = sum(gauss(lambda tt: kin.regr(S[:, None], tt), cuts[i], cuts[i + 1])
                   for i in range(3))
        got = kin.regr_integral(S, t0, t1)
        np.testing.assert_allclose(got, quad, rtol=1e-11, atol=1e-14)
        assert np.all(got >= 0) and np.any(got > 0)
        assert np.array_equal(kin.regr_integral(S, t1, t0), -got)


@pytest.mark.parametrize("profile", ["linear", "bell", CALLABLES["bell"],
                                     lambda x: np.exp(-4 * x) + 0.1])
def test_nonuniform_profiles_are_normalized_and_grow_at_zone_rate(profile):
    p = make_profile(profile)
    assert p.Phi(1.0) == 1.0 and p.Phi(7.0) == 1.0
    assert abs(p.Phi(1 - 1e-13) - 1) < 1e-12
    assert abs(gauss(p.F, 0.0, 1.0) - 1.0) < 1e-13
    assert p.T(1.0) == 0.0
    for l0 in (L0, 0.02):
        kin = GrowthKinematics(l0, LG, TAU, profile=profile)
        t = np.linspace(0, 8 * TAU, 200)
        mature = kin.length(t) >= LG * (1 + 1e-9)
        dt = 1e-3 * TAU
        rate = (kin.length(t + dt) - kin.length(t - dt)) / (2 * dt)
        np.testing.assert_allclose(rate[mature & (t > dt)], LG / TAU, rtol=1e-8)
        assert np.all(np.diff(kin.length(t)) > 0)


def test_named_profiles_have_their_shapes():
    x = np.linspace(0, 0.999, 50)
    np.testing.assert_allclose(make_profile("uniform").F(x), 1.0)
    np.testing.assert_allclose(make_profile("linear").F(x), 2 * (1 - x))
    np.testing.assert_allclose(make_profile("bell").F(x), 6 * x * (1 - x))
    for name in NAMED:
        assert make_profile(name).F(1.5) == 0.0  # no growth outside the zone
    with pytest.raises(ValueError, match="uniform"):
        make_profile("parabolic")
    with pytest.raises(ValueError):
        make_profile(lambda x: x - 0.5)  # negative growth


@pytest.mark.parametrize("name", NAMED)
def test_callable_profile_matches_named_profile(name):
    """The tabulated T and its inverse reproduce the analytic ones (x ∈ [1e-15, 1))."""
    exact, tab = make_profile(name), make_profile(CALLABLES[name])
    x = np.concatenate([np.logspace(-15, -0.5, 300), np.linspace(0.3, 1 - 1e-12, 300)])
    np.testing.assert_allclose(tab.Phi(x), exact.Phi(x), rtol=1e-13)
    np.testing.assert_allclose(tab.T(x), exact.T(x), rtol=1e-12, atol=1e-14)
    y = exact.T(x)
    np.testing.assert_allclose(tab.T_inv(y), x, rtol=1e-12)
    k1 = GrowthKinematics(L0, LG, TAU, profile=name)
    k2 = GrowthKinematics(L0, LG, TAU, profile=CALLABLES[name])
    S = np.linspace(0, L0, 200)
    for t in (0.7 * TAU, 6 * TAU):
        np.testing.assert_allclose(k2.arclength(S, t), k1.arclength(S, t), rtol=1e-12)
        np.testing.assert_allclose(k2.stretch(S, t), k1.stretch(S, t), rtol=1e-11)


@pytest.mark.parametrize("profile", all_profiles())
def test_inverse_clock_time_keeps_relative_precision_near_tip(profile):
    p = make_profile(profile)
    x = np.logspace(-16, -1e-9, 400)
    np.testing.assert_allclose(p.T_inv(p.T(x)), x, rtol=1e-12)
    assert p.T_inv(-np.inf) == 0.0 and p.T(0.0) == -np.inf


def test_tip_distances_and_element_lengths_are_accurate_near_tip():
    """After 10 τg tip elements are ~e^10 times their material length: no digits lost."""
    kin = GrowthKinematics(L0, LG, TAU)
    delta = np.array([0.0, 1e-15, 3e-15, 1e-13, 1e-11, 1e-9, 1e-7])
    S = L0 - delta
    d_true = (L0 - S) * math.exp(10.0)  # L0 − S is exact here (Sterbenz)
    np.testing.assert_allclose(kin.tip_distance(S, 10 * TAU), d_true, rtol=1e-13)
    h = kin.element_lengths(S[::-1], 10 * TAU)
    np.testing.assert_allclose(h, -np.diff(d_true[::-1]), rtol=1e-13)


# ---------------------------------------------------------------------------- runtime τg (§4)
def test_changing_growth_time_changes_rate_and_keeps_map_continuous():
    ref = GrowthKinematics(L0, LG, TAU)
    kin = GrowthKinematics(L0, LG, TAU)
    t1, tau2 = 3.0 * TAU, 0.25 * TAU
    S = np.linspace(0, L0, 300)
    t_star_before = kin.exit_time(S)
    kin.set_growth_time(t1, tau2)
    assert kin.growth_time == tau2
    # the past is unchanged, bit for bit
    for t in (0.0, TAU, t1):
        assert np.array_equal(kin.arclength(S, t), ref.arclength(S, t))
    # length rate after the change is ℓg/τ2
    t = np.linspace(t1, t1 + 4 * tau2, 50)
    np.testing.assert_allclose(kin.length(t), ref.length(t1) + LG * (t - t1) / tau2, rtol=1e-12)
    # the map is continuous at t1, and points still in the zone leave on the faster clock
    eps = 1e-6  # s moves at most 2 eps ℓg/τ2 across [t1 − eps, t1 + eps]
    jump = np.abs(kin.arclength(S, t1 + eps) - kin.arclength(S, t1 - eps))
    assert np.max(jump) < 2 * eps * LG / tau2 * 1.01
    t_star = kin.exit_time(S)
    later = t_star_before > t1
    np.testing.assert_array_equal(t_star[~later], t_star_before[~later])
    np.testing.assert_allclose(t_star[later], t1 + (t_star_before[later] - t1) * tau2 / TAU,
                               rtol=1e-12)
    assert kin.regr(L0 - 1e-3, t1 + 1) == pytest.approx(1 / tau2)
    assert kin.regr(L0 - 1e-3, t1 - 1) == pytest.approx(1 / TAU)
    with pytest.raises(ValueError):
        kin.set_growth_time(t1 - 1.0, TAU)
    with pytest.raises(ValueError):
        kin.set_growth_time(4 * TAU, 0.0)


def test_clock_inverse_and_extrapolation():
    c = GrowthClock(TAU)
    c.set_growth_time(TAU, 2 * TAU)
    c.set_growth_time(2 * TAU, 0.5 * TAU)
    t = np.linspace(-3 * TAU, 6 * TAU, 301)
    np.testing.assert_allclose(c.time(c.theta(t)), t, rtol=1e-13, atol=1e-9)
    assert c.theta(-TAU) == -1.0  # initial rate before t = 0
    assert c.theta(2 * TAU) == pytest.approx(1.5)
    assert c.time(np.inf) == np.inf


def test_state_dict_round_trip_is_exact():
    kin = GrowthKinematics(L0, LG, TAU, profile="bell")
    kin.set_growth_time(1.234567 * TAU, 0.7 * TAU)
    kin.set_growth_time(2.5 * TAU, 1.3 * TAU)
    buf = io.BytesIO()
    np.savez(buf, **{k: np.array(v) for k, v in kin.state_dict().items()})
    buf.seek(0)
    loaded = dict(np.load(buf))
    back = GrowthKinematics.from_state_dict(loaded)
    S = np.linspace(0, L0, 100)
    for t in (0.0, 2.0 * TAU, 7.1 * TAU):
        assert np.array_equal(back.arclength(S, t), kin.arclength(S, t))
    for k, v in kin.clock.state_dict().items():
        assert np.array_equal(back.clock.state_dict()[k], v)
    custom = GrowthKinematics(L0, LG, TAU, profile=CALLABLES["linear"])
    with pytest.raises(ValueError):
        GrowthKinematics.from_state_dict(custom.state_dict())
    again = GrowthKinematics.from_state_dict(custom.state_dict(), profile=CALLABLES["linear"])
    assert np.array_equal(again.arclength(S, TAU), custom.arclength(S, TAU))


def test_reduced_model_is_fixed_length_and_fully_active():
    kin = GrowthKinematics.from_params(ShootParams.paper_constant())
    S = np.linspace(0, L0, 33)
    t = 5 * TAU
    assert kin.length(t) == L0
    assert np.array_equal(kin.arclength(S, t), S)
    assert np.all(kin.stretch(S, t) == 1.0) and np.all(kin.in_zone(S, t))
    np.testing.assert_allclose(kin.regr(S, t), 1 / TAU)
    np.testing.assert_allclose(kin.regr_integral(S, t, t + 45.0), 45.0 / TAU, rtol=1e-12)
    assert np.all(kin.exit_time(S) == np.inf)
    assert split_long_elements(kin, S, t, 2.2e-3) is None
    ref = split_long_elements(kin, S, t, 1e-3)  # 2.125 mm elements: 3 equal pieces in S
    np.testing.assert_allclose(ref.nodes, np.linspace(0, L0, 97), rtol=1e-15, atol=1e-18)


# ---------------------------------------------------------------------------- lignification (§5)
def test_lignification_curve():
    E0, E1, tl = 1e7, 2e9, 6 * DAY
    ts = 3.7 * HOUR
    assert youngs_modulus(ts, ts, E0, E1, tl) == E0
    assert youngs_modulus(ts, ts - 1.0, E0, E1, tl) == E0  # still growing
    assert youngs_modulus(ts, ts + tl, E0, E1, tl) == pytest.approx(E1 - (E1 - E0) / math.e,
                                                                   rel=1e-14)
    assert youngs_modulus(ts, ts + 60 * tl, E0, E1, tl) == pytest.approx(E1, rel=1e-14)
    assert youngs_modulus(np.inf, 1e9, E0, E1, tl) == E0  # reduced model / tip
    t = np.linspace(ts, ts + 5 * tl, 50)
    assert np.all(np.diff(youngs_modulus(ts, t, E0, E1, tl)) > 0)


def test_initially_mature_points_start_partly_lignified():
    p = ShootParams.paper_growing()
    kin = GrowthKinematics.from_params(p)
    S = np.linspace(0, L0, 69)
    E = youngs_modulus(kin.exit_time(S), 0.0, p["youngs_modulus"], p["youngs_modulus_mature"],
                       p["lignification_time"])
    mature = S < L0 - LG
    t_star = -(L0 - LG - S[mature]) * TAU / LG
    E0, E1, tl = p["youngs_modulus"], p["youngs_modulus_mature"], p["lignification_time"]
    np.testing.assert_allclose(E[mature], E1 - (E1 - E0) * np.exp(t_star / tl), rtol=1e-12)
    assert np.all(E[mature] > E0) and np.all(E[mature] < E1)
    assert E[0] > E[mature][-1]  # the base is the oldest tissue
    np.testing.assert_array_equal(E[~mature], E0)


# ---------------------------------------------------------------------------- refinement (§4)
def test_refinement_keeps_elements_short_for_ten_growth_times():
    kin = GrowthKinematics(L0, LG, TAU)
    S = np.linspace(0.0, L0, 129)
    h_max = 1e-3
    t = 0.0
    for _ in range(200):
        t += 0.05 * TAU
        s_old = kin.arclength(S, t)
        ref = split_long_elements(kin, S, t, h_max)
        if ref is None:
            continue
        new, lo, hi, w, parent = ref
        assert np.all(np.diff(new) > 0) and new[0] == 0.0 and new[-1] == L0
        # interpolation data: weights in current arc length between the bracketing old nodes
        # (up to the float resolution of S near the tip: ulp(ℓ0) × stretch ≈ 3e-13 m at 10 τg)
        np.testing.assert_allclose(kin.arclength(new, t), (1 - w) * s_old[lo] + w * s_old[hi],
                                   rtol=1e-13, atol=2 * np.spacing(L0) * math.exp(t / TAU))
        assert np.all((S[lo] <= new) & (new <= S[hi]))
        assert np.all((S[parent] <= new[:-1]) & (new[1:] <= S[parent + 1]))
        # minimal equal pieces in arc length
        L_old = np.diff(s_old)
        k = np.bincount(parent, minlength=L_old.size)
        assert np.all(L_old / k <= h_max * (1 + 1e-12))
        assert np.all(L_old[k > 1] / (k[k > 1] - 1) > h_max)
        pieces = np.diff(kin.arclength(new, t))
        np.testing.assert_allclose(pieces, (L_old / k)[parent], rtol=1e-9)
        # fields carried: kept nodes copy exactly
        f = np.sin(40 * S)
        g = ref.interpolate_nodes(f)
        kept = w == 0
        assert np.array_equal(g[kept], f[lo[kept]])
        S = new
    h = kin.element_lengths(S, t)
    assert t == pytest.approx(10 * TAU)
    assert np.all(h <= h_max) and np.all(h > 0)
    assert np.all(np.diff(S) > 0)
    assert np.sum(h) == pytest.approx(kin.length(t), rel=1e-12)
    assert kin.arclength(S[-1], t) == kin.length(t)
    assert S.size - 1 >= kin.length(t) / h_max


def test_refinement_reports_when_float_material_coordinates_run_out():
    """Near the tip S ≈ ℓ0: after ~25 τg one ulp of S is > 0.1 % of an element (warn), after
    ~32 τg new nodes would coincide (error rather than a degenerate mesh)."""
    kin = GrowthKinematics(L0, LG, TAU)
    S = np.concatenate([np.linspace(0, L0 - 1e-9, 10), [L0 - 1e-12, L0]])
    assert split_long_elements(kin, S, 5 * TAU, 1e-3) is not None  # no warning here
    with pytest.warns(RuntimeWarning, match="material coordinates"):
        split_long_elements(kin, S, 26 * TAU, 1e-3)
    with pytest.raises(RuntimeError, match="resolve the tip"):
        split_long_elements(kin, np.array([0.0, L0 - 4 * np.spacing(L0), L0]), 33 * TAU, 1e-3)


# ---------------------------------------------------------------------------- σ = ℓ0 − S (§4)
@pytest.mark.parametrize("l0", [L0, 0.02])
@pytest.mark.parametrize("profile", all_profiles())
def test_sigma_methods_match_material_coordinate_methods(profile, l0):
    """The *_sigma twins at σ = ℓ0 − S are the S-based methods (bit for bit where ℓ0 − S is the
    only rounding: everywhere but s = S of initially mature points)."""
    kin = GrowthKinematics(l0, LG, TAU, profile=profile)
    kin.set_growth_time(2.5 * TAU, 0.6 * TAU)
    S = np.concatenate([np.linspace(0.0, l0, 101), l0 - np.logspace(-16, -3, 14)])
    sigma = l0 - S
    for t in (0.0, 0.8 * TAU, 3.0 * TAU, 9.0 * TAU):
        for name in ("stretch", "in_zone", "regr"):
            assert np.array_equal(getattr(kin, name + "_sigma")(sigma, t),
                                  getattr(kin, name)(S, t), equal_nan=True), name
        assert np.array_equal(kin.regr_integral_sigma(sigma, t, t + 600.0),
                              kin.regr_integral(S, t, t + 600.0))
        np.testing.assert_allclose(kin.arclength_sigma(sigma, t), kin.arclength(S, t),
                                   rtol=1e-15, atol=np.spacing(l0))
        np.testing.assert_allclose(kin.tip_distance_sigma(sigma, t), kin.tip_distance(S, t),
                                   rtol=1e-15, atol=np.spacing(kin.length(t)))
        order = np.argsort(S)
        np.testing.assert_allclose(kin.element_lengths_sigma(sigma[order], t),
                                   kin.element_lengths(S[order], t), rtol=1e-12,
                                   atol=4 * np.spacing(kin.length(t)))
        s = np.linspace(0.0, kin.length(t), 77)
        np.testing.assert_allclose(kin.material_coordinate_sigma(s, t),
                                   l0 - kin.material_coordinate(s, t), rtol=1e-14, atol=1e-17)
    assert np.array_equal(kin.exit_time_sigma(sigma), kin.exit_time(S))
    assert kin.exit_time_sigma(0.0) == math.inf


def test_sigma_inputs_are_validated():
    kin = GrowthKinematics(L0, LG, TAU)
    for bad in (-1e-20, L0 * (1 + 1e-12), np.nan):
        with pytest.raises(ValueError, match="σ"):
            kin.arclength_sigma(bad, TAU)
    with pytest.raises(ValueError, match="decreasing"):
        split_long_elements_sigma(kin, np.linspace(0.0, L0, 5), TAU, 1e-3)  # tip first
    with pytest.raises(ValueError, match="max_length"):
        split_long_elements_sigma(kin, np.linspace(L0, 0.0, 5), TAU, 0.0)
    assert split_long_elements_sigma(kin, np.linspace(L0, 0.0, 200), 0.0, 1e-3) is None


@pytest.mark.parametrize("profile", ["uniform", "linear"])
def test_sigma_refinement_keeps_full_precision_for_forty_growth_times(profile):
    """Refined on σ nodes (base first), the tip stays resolved far beyond the ~32 τg where float S
    runs out (the tip node's neighbour ends below ulp(ℓ0) in σ), with element lengths to 1e-12."""
    kin = GrowthKinematics(L0, LG, TAU, profile=profile)
    sigma = np.linspace(L0, 0.0, 129)
    h_max = 1e-3
    t = 0.0
    for _ in range(800):
        t += 0.05 * TAU
        s_old, d_old = kin.arclength_sigma(sigma, t), kin.tip_distance_sigma(sigma, t)
        zone_old = kin.in_zone_sigma(sigma, t)
        ref = split_long_elements_sigma(kin, sigma, t, h_max)
        if ref is None:
            continue
        new, lo, hi, w, parent = ref
        assert np.all(np.diff(new) < 0) and new[0] == L0 and new[-1] == 0.0
        assert np.all((sigma[lo] >= new) & (new >= sigma[hi]))
        assert np.all((sigma[parent] >= new[:-1]) & (new[1:] >= sigma[parent + 1]))
        # interpolation weights in current arc length, with relative precision at the tip
        both = zone_old[lo] & zone_old[hi]
        np.testing.assert_allclose(kin.tip_distance_sigma(new[both], t),
                                   ((1 - w) * d_old[lo] + w * d_old[hi])[both], rtol=1e-12)
        np.testing.assert_allclose(kin.arclength_sigma(new[~both], t),
                                   ((1 - w) * s_old[lo] + w * s_old[hi])[~both], rtol=1e-13)
        # minimal equal pieces
        L_old = kin.element_lengths_sigma(sigma, t)
        k = np.bincount(parent, minlength=L_old.size)
        assert np.all(L_old / k <= h_max * (1 + 1e-12))
        assert np.all(L_old[k > 1] / (k[k > 1] - 1) > h_max)
        np.testing.assert_allclose(kin.element_lengths_sigma(new, t), (L_old / k)[parent],
                                   rtol=1e-12)
        kept = w == 0
        f = np.sin(40 * sigma)
        assert np.array_equal(ref.interpolate_nodes(f)[kept], f[lo[kept]])
        sigma = new
    assert t == pytest.approx(40 * TAU)
    h = kin.element_lengths_sigma(sigma, t)
    assert np.all(h <= h_max * (1 + 1e-12)) and np.all(h > 0)
    assert np.sum(h) == pytest.approx(kin.length(t), rel=1e-12)
    assert kin.length(t) == pytest.approx(L0 + LG * 40, rel=1e-12)
    assert kin.arclength_sigma(0.0, t) == kin.length(t)
    assert sigma[-2] < np.spacing(L0)  # S = ℓ0 − σ could not tell these nodes apart
    zone = kin.in_zone_sigma(sigma, t)
    assert zone[-40:].all() and kin.tip_distance_sigma(sigma[-40], t) > 0.02
    if profile == "uniform":  # zone points: d = σ e^θ, so h = (σ_i − σ_{i+1}) e^θ exactly
        both = zone[:-1] & zone[1:]
        exact = -np.diff(sigma) * math.exp(kin.theta(t))
        np.testing.assert_allclose(h[both], exact[both], rtol=1e-12)
