"""Stimulus maps, oscillator and rest-curvature increment of docs/model.md §6."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from morphorod_core.biology.differential_growth import rest_curvature_increment
from morphorod_core.biology.gravitropism import direction_stimulus, gravitropic_stimulus
from morphorod_core.biology.oscillator import oscillator, oscillator_integral
from morphorod_core.biology.phototropism import light_in_directors, normalize_light, phototropic_stimulus
from morphorod_core.biology.proprioception import proprioceptive_stimulus
from morphorod_core.biology.statoliths import vertical_in_directors

R_SHOOT = 5e-4


def _frames(n, seed):
    return Rotation.random(n, random_state=np.random.default_rng(seed)).as_matrix()


def _units(n, seed):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _gauss(f, a, b, pieces=40, order=30):
    """Composite Gauss-Legendre quadrature (converged to round-off for smooth periodic f)."""
    x, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(a, b, pieces + 1)
    half = 0.5 * np.diff(edges)[:, None]
    nodes = 0.5 * (edges[:-1] + edges[1:])[:, None] + half * x[None, :]
    return float(np.sum(half * w[None, :] * f(nodes)))


def _turn_d3(R, u_dir, eps):
    """d3 after moving ε along the rod with Darboux vector u (director components): ∂s d_i = u × d_i."""
    u_world = np.einsum("nij,nj->ni", R, u_dir)
    return Rotation.from_rotvec(eps * u_world).apply(R[:, :, 2])


# ------------------------------------------------------------------------------------ c[s]
def test_direction_stimulus_turns_d3_toward_s():
    """u = (c[s], 0) gives ∂s d3 = u × d3 = the transverse part of s: d3 turns toward s."""
    R = _frames(200, 0)
    s_world = _units(200, 1)
    s_dir = np.einsum("nij,ni->nj", R, s_world)  # director components s_j = s · d_j
    c = direction_stimulus(s_dir)
    assert c.shape == (200, 2)
    np.testing.assert_array_equal(c, np.stack([-s_dir[:, 1], s_dir[:, 0]], axis=1))
    u_dir = np.concatenate([c, np.zeros((200, 1))], axis=1)
    u_world = np.einsum("nij,nj->ni", R, u_dir)
    d3 = R[:, :, 2]
    ds_d3 = np.cross(u_world, d3)
    s_perp = s_world - np.sum(s_world * d3, axis=1, keepdims=True) * d3
    np.testing.assert_allclose(ds_d3, s_perp, atol=1e-14)  # parallel, same sense, same size
    # and an actual small rotation brings d3 closer to s
    d3_eps = _turn_d3(R, u_dir, 1e-3)
    assert np.all(np.sum(d3_eps * s_world, axis=1) > np.sum(d3 * s_world, axis=1))


def test_gravitropic_stimulus_bends_a_tilted_shoot_up():
    """Shoot tilted 60° from the vertical, h = e: the stimulus turns d3 upward (negative
    gravitropism of shoots), and is zero when gravity is off."""
    R = Rotation.from_euler("y", [60.0, -30.0, 100.0], degrees=True).as_matrix()
    h = vertical_in_directors(R)  # direct sensing
    c = gravitropic_stimulus(h, gravity_on=True)
    d3_eps = _turn_d3(R, np.concatenate([c, np.zeros((3, 1))], axis=1), 1e-3)
    assert np.all(d3_eps[:, 2] > R[:, 2, 2])  # z-component of the tangent grows
    np.testing.assert_array_equal(gravitropic_stimulus(h, gravity_on=False), np.zeros((3, 2)))
    # vertical shoot: no stimulus
    np.testing.assert_allclose(gravitropic_stimulus(np.array([[0.0, 0.0, 1.0]]), True), 0.0)


def test_proprioceptive_stimulus_opposes_the_curvature():
    u = np.array([[3.0, -2.0, 7.0], [0.0, 1.5, -1.0]])
    np.testing.assert_array_equal(proprioceptive_stimulus(u), [[-3.0, 2.0], [-0.0, -1.5]])
    # driven by it (ŵ = −u after its memory), the rest curvature decreases along u: straightening
    du = rest_curvature_increment(np.full(2, 0.1), R_SHOOT, 0.0, 45.0,
                                  w_prop=proprioceptive_stimulus(u), eta=20.0)
    assert np.all(np.sum(du[:, :2] * u[:, :2], axis=1) < 0)
    np.testing.assert_array_equal(du[:, 2], 0.0)


# ------------------------------------------------------------------------------------ light
def test_normalize_light_accepts_and_normalizes():
    assert normalize_light(None) is None
    np.testing.assert_allclose(normalize_light([3.0, 0.0, 4.0]), [0.6, 0.0, 0.8], rtol=1e-15)
    np.testing.assert_allclose(normalize_light((0, 2, 0)), [0.0, 1.0, 0.0])
    np.testing.assert_allclose(normalize_light(np.array([1e-300, 0.0, 0.0])), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(normalize_light([1e308, 1e308, 0.0]),
                               [2 ** -0.5, 2 ** -0.5, 0.0], rtol=1e-15)


@pytest.mark.parametrize("bad, message", [
    ([np.nan, 0.0, 1.0], "light direction must be finite"),
    ([0.0, np.inf, 1.0], "light direction must be finite"),
    ([0.0, 0.0, -np.inf], "light direction must be finite"),
    ([0.0, 0.0, 0.0], "zero light vector: pass None for darkness"),
    ([1e-320, 0.0, 0.0], "0 or normal floats"),  # subnormal, as parameters (issue 17.11)
    (np.zeros(3), "zero light vector: pass None for darkness"),
    ([1.0, 2.0], r"light direction must be 3 real numbers \(shape \(3,\)\), got shape \(2,\)"),
    ([[1.0, 2.0, 3.0]], r"got shape \(1, 3\)"),
    (5.0, r"got shape \(\)"),
    (["a", "b", "c"], "light direction must be 3 real numbers"),
    ([1j, 0, 0], "light direction must be 3 real numbers"),
    ([True, False, False], "light direction must be 3 real numbers"),
    ([1.0, None, 0.0], "light direction must be 3 real numbers"),
])
def test_normalize_light_rejects_bad_input_with_a_clear_message(bad, message):
    with pytest.raises(ValueError, match=message):
        normalize_light(bad)


def test_phototropic_stimulus_turns_d3_toward_the_light_and_is_zero_in_darkness():
    R = _frames(50, 2)
    light = normalize_light([1.0, -2.0, 0.5])
    ell = light_in_directors(light, R)
    np.testing.assert_allclose(ell, np.einsum("nij,i->nj", R, light), atol=1e-15)  # Rᵀ ℓ̂
    c = phototropic_stimulus(light, R)
    np.testing.assert_array_equal(c, direction_stimulus(ell))
    d3_eps = _turn_d3(R, np.concatenate([c, np.zeros((50, 1))], axis=1), 1e-3)
    assert np.all(d3_eps @ light > R[:, :, 2] @ light)
    np.testing.assert_array_equal(light_in_directors(None, R), np.zeros((50, 3)))
    np.testing.assert_array_equal(phototropic_stimulus(None, R), np.zeros((50, 2)))


# ------------------------------------------------------------------------------------ oscillator
@pytest.mark.parametrize("sense", [1, -1])
@pytest.mark.parametrize("t0, t1", [(0.0, 45.0), (100.0, 101e-3 + 100.0), (5e6, 5e6 + 45.0),
                                    (-300.0, 700.0), (10.0, 10.0 + 3 * 1440.0 + 7.0)])
def test_oscillator_integral_matches_quadrature(t0, t1, sense):
    period = 1440.0
    got = oscillator_integral(t0, t1, period, sense)
    for a, f in enumerate([lambda t: np.cos(2 * np.pi * t / period),
                           lambda t: sense * np.sin(2 * np.pi * t / period)]):
        # quadrature in a local time variable so that large t0 loses nothing to rounding
        ref = _gauss(lambda x: f(t0 + x), 0.0, t1 - t0)
        assert abs(got[a] - ref) <= 1e-11 * max(1.0, t1 - t0)
    np.testing.assert_allclose(oscillator(t0, period, sense),
                               [np.cos(2 * np.pi * t0 / period),
                                sense * np.sin(2 * np.pi * t0 / period)], atol=1e-9)


def test_oscillator_keeps_its_phase_in_very_long_runs():
    """t = k τe + 100 s with k = 2³³ (exactly representable): same as at t = 100 s."""
    period = 1440.0
    t0 = period * 2.0 ** 33 + 100.0
    np.testing.assert_allclose(oscillator_integral(t0, t0 + 45.0, period, 1),
                               oscillator_integral(100.0, 145.0, period, 1), rtol=1e-13)
    np.testing.assert_allclose(oscillator(t0, period, -1), oscillator(100.0, period, -1),
                               rtol=1e-13)


def test_oscillator_sense_of_rotation_and_vectorization():
    period = 1440.0
    t = np.linspace(0.0, 1000.0, 11)
    for sense in (1, -1):
        v = oscillator(t, period, sense)
        assert v.shape == (11, 2)
        angle = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
        # σ = +1: counter-clockwise about d3 (d1 → d2); σ = −1: clockwise; rate 2π/τe
        np.testing.assert_allclose(np.diff(angle), sense * 2 * np.pi * np.diff(t) / period,
                                   atol=1e-12)
        ints = oscillator_integral(t[:-1], t[1:], period, sense)
        assert ints.shape == (10, 2)
        np.testing.assert_allclose(ints.sum(axis=0), oscillator_integral(t[0], t[-1], period,
                                                                         sense), atol=1e-10)
    # one full period integrates to zero
    np.testing.assert_allclose(oscillator_integral(3.0, 3.0 + period, period, 1), 0.0, atol=1e-10)
    with pytest.raises(ValueError):
        oscillator(0.0, period, 0)
    with pytest.raises(ValueError):
        oscillator_integral(0.0, 1.0, 0.0, 1)


# ------------------------------------------------------------------------------------ Δu*
def test_rest_curvature_increment_formula():
    rng = np.random.default_rng(3)
    n = 6
    G_int = rng.uniform(0.0, 1e-3, size=n)
    G_int[0] = 0.0  # outside the growth zone: no change
    wg, wp, wl = (rng.normal(size=(n, 2)) for _ in range(3))
    beta, eta, beta_l, alpha, period, sense = 0.8, 20.0, 0.5, 0.3, 1440.0, -1
    t0, t1 = 1234.0, 1234.0 + 45.0
    du = rest_curvature_increment(G_int, R_SHOOT, t0, t1, w_grav=wg, w_prop=wp, w_light=wl,
                                  beta=beta, eta=eta, beta_light=beta_l, alpha=alpha,
                                  period=period, sense=sense)
    assert du.shape == (n, 3)
    np.testing.assert_array_equal(du[:, 2], 0.0)  # u*_3 stays 0 (§2)
    np.testing.assert_array_equal(du[0], 0.0)
    vint = oscillator_integral(t0, t1, period, sense)
    expected = (G_int[:, None] * (beta * wg + eta * R_SHOOT * wp + beta_l * wl)
                + alpha * (G_int / (t1 - t0))[:, None] * vint) / R_SHOOT
    np.testing.assert_allclose(du[:, :2], expected, rtol=1e-14)
    # each term on its own (the others absent or with zero sensitivity)
    only_g = rest_curvature_increment(G_int, R_SHOOT, t0, t1, w_grav=wg, w_prop=wp, beta=beta)
    np.testing.assert_allclose(only_g[:, :2], G_int[:, None] * beta * wg / R_SHOOT, rtol=1e-14)


def test_rest_curvature_oscillator_term_is_the_exact_integral_for_constant_regr():
    """G constant over the step (reduced model, G = 1/τg): Δu* = (α/r) ∫ G v dt exactly."""
    tau_g, alpha, period = 20 * 3600.0, 1.0, 1440.0
    t0, t1 = 500.0, 500.0 + 300.0  # a long step: a midpoint rule would be visibly off
    dt = t1 - t0
    du = rest_curvature_increment(np.full(3, dt / tau_g), R_SHOOT, t0, t1, alpha=alpha,
                                  period=period, sense=1)
    for a, f in enumerate([np.cos, np.sin]):
        ref, _ = quad(lambda t: alpha / R_SHOOT / tau_g * f(2 * np.pi * t / period), t0, t1,
                      epsabs=0, epsrel=1e-13)
        np.testing.assert_allclose(du[:, a], ref, rtol=1e-12)
        midpoint = alpha / R_SHOOT / tau_g * f(2 * np.pi * (t0 + t1) / 2 / period) * dt
        assert abs(midpoint - ref) > 1e-3 * abs(ref)  # the test can tell exact from midpoint


def test_rest_curvature_increment_validates_shapes():
    with pytest.raises(ValueError, match="w_grav"):
        rest_curvature_increment(np.ones(3), R_SHOOT, 0.0, 1.0, w_grav=np.ones((4, 2)), beta=1.0)
    with pytest.raises(ValueError, match="radius"):
        rest_curvature_increment(np.ones(3), 0.0, 0.0, 1.0)
