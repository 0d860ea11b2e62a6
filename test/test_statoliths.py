"""Statolith avalanche dynamics (docs/model.md §7): exact great-circle update vs analytic law and RK45."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from morphorod_core.biology.gravitropism import gravitropic_stimulus
from morphorod_core.biology.statoliths import relax_statoliths, statolith_step, vertical_in_directors

TAU_A = 120.0  # 2 min (§8)


def _random_units(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _angle(a, b):
    """Angle between unit rows, accurate at 0 and π."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


@pytest.mark.parametrize("theta0", [1e-6, 0.3, np.pi / 2, 2.5, np.pi - 1e-6])
def test_tilt_relaxes_by_half_angle_tangent_law(theta0):
    """After a tilt θ0, tan(θ/2) = tan(θ0/2) exp(−t/τa), h in the plane of (h0, e), at several t."""
    e = np.array([[0.0, 0.0, 1.0]])
    h0 = np.array([[np.sin(theta0) * np.cos(0.7), np.sin(theta0) * np.sin(0.7), np.cos(theta0)]])
    for t in [0.0, 1.0, 30.0, 120.0, 600.0, 3600.0]:
        h = relax_statoliths(h0, e, t, TAU_A)
        theta = 2.0 * np.arctan(np.tan(theta0 / 2) * np.exp(-t / TAU_A))
        expected = np.array([[np.sin(theta) * np.cos(0.7), np.sin(theta) * np.sin(0.7),
                              np.cos(theta)]])
        np.testing.assert_allclose(h, expected, rtol=0, atol=1e-12)
        assert abs(_angle(h, e)[0] - theta) < 1e-12


def test_result_rows_are_unit_vectors():
    rng = np.random.default_rng(0)
    h0, e = _random_units(rng, 2000), _random_units(rng, 2000)
    for dt in [0.0, 1e-9, 1.0, 45.0, 1e3, 1e6]:
        h = relax_statoliths(h0, e, dt, TAU_A)
        assert np.max(np.abs(np.linalg.norm(h, axis=1) - 1.0)) <= 1e-15


def test_no_drift_of_the_norm_over_many_steps():
    rng = np.random.default_rng(7)
    h = _random_units(rng, 100)
    for _ in range(2000):  # e changes every step, as in the shoot
        h = relax_statoliths(h, _random_units(rng, 100), 45.0, TAU_A)
    assert np.max(np.abs(np.linalg.norm(h, axis=1) - 1.0)) <= 1e-15


def test_two_half_steps_equal_one_step():
    """Semigroup property for fixed e: the update is the exact flow, not an approximation."""
    rng = np.random.default_rng(1)
    h0, e = _random_units(rng, 500), _random_units(rng, 500)
    for dt in [1.0, 45.0, 300.0, 2000.0]:
        one = relax_statoliths(h0, e, dt, TAU_A)
        two = relax_statoliths(relax_statoliths(h0, e, dt / 2, TAU_A), e, dt / 2, TAU_A)
        np.testing.assert_allclose(two, one, rtol=0, atol=1e-13)


def test_tau_zero_is_direct_sensing():
    rng = np.random.default_rng(2)
    e = _random_units(rng, 50)
    h0 = _random_units(rng, 50)
    h0[0] = -e[0]  # even the unstable fixed point jumps to e
    for dt in [0.0, 45.0]:
        np.testing.assert_array_equal(relax_statoliths(h0, e, dt, 0.0), e)


def test_fixed_points_stay():
    rng = np.random.default_rng(3)
    e = _random_units(rng, 20)
    for dt in [1.0, 45.0, 1e4, 1e7]:  # 1e4/120: exp underflows to 0; must not flip −e to e
        np.testing.assert_array_equal(relax_statoliths(e, e, dt, TAU_A), e)
        np.testing.assert_array_equal(relax_statoliths(-e, e, dt, TAU_A), -e)
    # near −e (not on it) the pile does move away, slowly at first: the equilibrium is unstable
    h0 = -e + 1e-6 * np.cross(e, [0.0, 0.0, 1.0])
    h0 /= np.linalg.norm(h0, axis=1, keepdims=True)
    assert np.all(_angle(relax_statoliths(h0, e, 25 * TAU_A, TAU_A), e) < 1e-3)


def test_matches_fine_rk45_of_the_ode():
    rng = np.random.default_rng(4)
    h0, e = _random_units(rng, 6), _random_units(rng, 6)
    T = 400.0
    for k in range(h0.shape[0]):
        ek = e[k]
        sol = solve_ivp(lambda t, h: (ek - np.dot(ek, h) * h) / TAU_A, (0.0, T), h0[k],
                        method="RK45", rtol=1e-11, atol=1e-13, dense_output=True)
        assert sol.success
        for t in [10.0, 100.0, 250.0, T]:
            exact = relax_statoliths(h0[k:k + 1], ek[None], t, TAU_A)[0]
            np.testing.assert_allclose(exact, sol.sol(t), rtol=0, atol=1e-9)


def test_vertical_in_directors_is_world_z_in_the_frame():
    rng = np.random.default_rng(5)
    R = Rotation.random(10, random_state=rng).as_matrix()
    e = vertical_in_directors(R)
    expected = np.einsum("nij,i->nj", R, np.array([0.0, 0.0, 1.0]))  # z · d_j, d_j = R[:, j]
    np.testing.assert_allclose(e, expected, atol=1e-15)
    # a frame tilted by 30° about x: d3 = (0, −sin, cos), so z · d3 = cos 30°, z · d2 = sin 30°
    Rx = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    np.testing.assert_allclose(vertical_in_directors(Rx[None])[0],
                               [0.0, np.sin(np.pi / 6), np.cos(np.pi / 6)], atol=1e-15)


def test_gravity_off_freezes_statoliths_and_zeroes_the_stimulus():
    rng = np.random.default_rng(6)
    h0 = _random_units(rng, 8)
    R = Rotation.random(8, random_state=rng).as_matrix()
    np.testing.assert_array_equal(statolith_step(h0, R, 45.0, TAU_A, gravity=0.0), h0)
    moved = statolith_step(h0, R, 45.0, TAU_A, gravity=9.81)
    assert np.all(_angle(moved, vertical_in_directors(R)) < _angle(h0, vertical_in_directors(R)))
    np.testing.assert_array_equal(gravitropic_stimulus(h0, gravity_on=False), np.zeros((8, 2)))
    assert np.all(np.abs(gravitropic_stimulus(h0, gravity_on=True)) > 0)


def test_moving_vertical_rk4_is_fourth_order_and_matches_fixed_e_update():
    from morphorod_core.biology.statoliths import relax_statoliths_moving

    tau_a = 120.0
    h0 = np.array([[np.sin(0.4), 0.0, np.cos(0.4)], [0.0, np.sin(1.0), np.cos(1.0)]])
    fixed = np.array([[0.0, 0.0, 1.0]] * 2)
    # fixed vertical: agrees with the exact great-circle update
    rk = relax_statoliths_moving(h0, lambda t: fixed, 0.0, 60.0, tau_a, max_ratio=0.05)
    assert np.allclose(rk, relax_statoliths(h0, fixed, 60.0, tau_a), atol=1e-9)

    # vertical turning about x at a constant rate: order 4 against a fine RK45 reference
    def vertical(t):
        a = 2e-3 * t
        return np.tile([0.0, -np.sin(a), np.cos(a)], (2, 1))

    def rhs(t, y):
        h = y.reshape(2, 3)
        e = vertical(t)
        return ((e - np.sum(e * h, axis=1, keepdims=True) * h) / tau_a).ravel()

    ref = solve_ivp(rhs, (0.0, 90.0), h0.ravel(), rtol=1e-12, atol=1e-14).y[:, -1].reshape(2, 3)
    errs = [np.abs(relax_statoliths_moving(h0, vertical, 0.0, 90.0, tau_a, max_ratio=r)
                   - ref).max() for r in (0.4, 0.2, 0.1)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.6), (errs, orders)
    assert np.allclose(np.linalg.norm(relax_statoliths_moving(h0, vertical, 0, 90, tau_a),
                                      axis=1), 1.0, atol=1e-15)
