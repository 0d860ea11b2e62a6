"""The graded mesh (mesh.py): exact merging of mature elements, bounded element count, the
biology kept where growth needs it, and agreement with the fully refined mesh."""

from pathlib import Path

import numpy as np
import pytest

from morphorod_core.biology.growth import GrowthKinematics
from morphorod_core.biology.lignification import youngs_modulus
from morphorod_core.mechanics.mesh import coarsen_mature, compose_rest_curvature, graded_length
from morphorod_core.parameters import HOUR, ShootParams
from morphorod_core.mechanics.rod import RodLoads, centerline, solve_equilibrium, straight_state
from morphorod_core.mechanics.rotations import quat_exp, quat_mul
from morphorod_core.shoot import Shoot

TAU = 20 * HOUR
DATA = Path(__file__).parent / "data"
# cheap growing shoot: coarse refinement, long steps, no tropisms, no loads
CHEAP = dict(max_element_length=4e-3, time_step=3600.0, **{
    "gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 0.0,
    "perturbation.load": (0, 0, 0), "perturbation.tip_force": (0, 0, 0), "gravity": 0.0,
    "mesh.grading": 1.5, "mesh.max_length": 0.05, "mesh.fine_length": 0.0})


def _chain(n, seed=1):
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.5e-3, 1e-3, n)
    s = np.concatenate([[0.0], np.cumsum(h)])
    u = rng.normal(scale=30.0, size=(n, 3))
    return s, h, u


def _rest_rotation(h, u):
    """Product of exp(h_e u_e) over the elements, base to tip."""
    q = np.array([0.0, 0.0, 0.0, 1.0])
    for he, ue in zip(h, u):  # test oracle: a plain loop
        q = quat_mul(q, quat_exp(he * ue))
    return q


def test_merging_keeps_the_integrated_rest_rotation_of_every_group():
    s, h, u = _chain(300)
    c = coarsen_mature(s, u, 260, 1e-3, 1.3, 0.02)
    assert c is not None and c.n_removed > 100
    keep, u_new = c.keep, c.rest_curvature
    assert keep[0] == 0 and keep[-1] == 300 and np.all(np.diff(keep) > 0)
    assert np.all(keep >= 0) and set(range(260, 301)) <= set(keep.tolist())  # growing part kept
    h_new = np.diff(s[keep])
    for j in range(h_new.size):
        a, b = keep[j], keep[j + 1]
        q_old = _rest_rotation(h[a:b], u[a:b])
        q_new = quat_exp(h_new[j] * u_new[j])
        assert min(np.abs(q_old - q_new).max(), np.abs(q_old + q_new).max()) < 1e-13
        if b - a == 1:  # an element not merged keeps u* bit for bit
            assert np.array_equal(u_new[j], u[a])
    # the graded bound: every merged element within its target, no mergeable pair left
    d = s[260] - s[keep[1:]]
    assert np.all((h_new[:-40] <= graded_length(d[:-40], 1e-3, 1.3, 0.02) * (1 + 1e-12))
                  | (np.diff(keep)[:-40] == 1))
    assert coarsen_mature(s[keep], u_new, int(np.searchsorted(keep, 260)), 1e-3, 1.3,
                          0.02) is None


def test_merged_elements_turn_by_at_most_the_rotation_limit():
    s, h, u = _chain(300)
    u[:] = [40.0, 0.0, 0.0]  # 0.02-0.04 rad per fine element
    turn = np.linalg.norm(h[:, None] * u, axis=1)
    c = coarsen_mature(s, u, 260, 1e-3, 1.5, 0.05, max_rotation=0.1, rotation=turn)
    h_new = np.diff(s[c.keep])
    assert c.n_removed > 50
    assert np.all(h_new * np.linalg.norm(c.rest_curvature, axis=1) <= 0.1 + 1e-12)
    free = coarsen_mature(s, u, 260, 1e-3, 1.5, 0.05)
    assert np.max(np.diff(s[free.keep]) * np.linalg.norm(free.rest_curvature, axis=1)) > 0.5


def test_mature_elements_bent_by_the_load_are_halved_exactly():
    p = ShootParams.paper_growing(**CHEAP)
    shoot = Shoot(p, n_elements=20)
    shoot.advance(6 * TAU)
    n, k = shoot.n_elements, shoot.first_growing_element
    s_old, u_old = shoot.arclength, shoot.rest_curvature
    shoot.update_params(**{"perturbation.tip_force": (3e-3, 0.0, 0.0)})  # bends the mature part
    shoot.step(1.0)
    assert shoot.n_elements > n  # the first step already halved the most bent ones
    for _ in range(5):  # one halving per step
        shoot.step(1.0)
    h = np.diff(shoot.arclength)
    k1 = shoot.first_growing_element
    turn = np.linalg.norm(shoot.curvature * h[:, None], axis=1)
    assert shoot.n_elements > n and k1 > k
    assert np.all(turn[:k1][h[:k1] > 4e-3] <= 2 * p["mesh.max_rotation"] * (1 + 1e-9))
    # the halves keep their element's u*: the rest rotation over the old element is unchanged
    s_new, u_new = shoot.arclength, shoot.rest_curvature
    for e in range(k):
        inside = (s_new[:-1] >= s_old[e] - 1e-12) & (s_new[1:] <= s_old[e + 1] + 1e-12)
        assert np.all(u_new[inside] == u_old[e])


def test_merging_composes_in_the_body_frame():
    u_a, u_b = np.array([[10.0, 0, 0]]), np.array([[0, 20.0, 0]])
    u = compose_rest_curvature(u_a, [1e-2], u_b, [2e-2])
    expected = quat_mul(quat_exp(1e-2 * u_a), quat_exp(2e-2 * u_b))
    np.testing.assert_allclose(quat_exp(3e-2 * u), expected, atol=1e-15)
    assert abs(u[0, 2]) > 0  # two bends in different planes compose into a twist


@pytest.mark.parametrize("constant", [True, False])
def test_merging_keeps_the_unstressed_equilibrium(constant):
    """No load: the equilibrium is the rest shape. Merged elements reproduce the frames at the
    kept nodes exactly, and for constant u* (a helix) the kept node positions too (the chord of
    the box scheme is the exact arc)."""
    s, h, u = _chain(200, seed=3)
    if constant:
        u[:] = [25.0, -10.0, 3.0]
    else:  # a smooth rest shape, as differential growth leaves it
        mid = 0.5 * (s[:-1] + s[1:])
        u = np.stack([30 * np.sin(20 * mid), 20 * np.cos(13 * mid), 0 * mid], axis=1)
    K = np.tile([1e-4, 1e-4, 7e-5], (200, 1))
    zero = RodLoads(np.zeros((200, 3)), np.zeros(3))
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    fine, _ = solve_equilibrium(straight_state(200, q0), h, u, K, zero, tol=1e-13)
    tol = 1e-3
    c = coarsen_mature(s, u, 180, 1e-3, 1.5, 0.03, shape_tolerance=tol)
    keep = c.keep
    n = keep.size - 1
    assert n < 130
    h_c = np.diff(s[keep])
    coarse, _ = solve_equilibrium(straight_state(n, q0), h_c, c.rest_curvature, K[:n],
                                  RodLoads(np.zeros((n, 3)), np.zeros(3)), tol=1e-13)
    q_f, q_c = fine.quaternions[keep], coarse.quaternions
    q_c = q_c * np.sign(np.sum(q_c * q_f, axis=1))[:, None]
    np.testing.assert_allclose(q_c, q_f, atol=1e-11)
    p_f = centerline(fine.quaternions, h)[keep]
    p_c = centerline(coarse.quaternions, h_c)
    if constant:
        np.testing.assert_allclose(p_c, p_f, atol=1e-13)
    else:  # positions: shifted by ≲ tol × length per level of merging, not exact
        levels = np.log2(np.diff(keep).max())
        err = np.linalg.norm(p_c - p_f, axis=1).max()
        assert 1e-9 < err < tol * levels * s[-1]
        # without the shape bound the same grading moves it much more
        loose = coarsen_mature(s, u, 180, 1e-3, 1.5, 0.03)
        h_l = np.diff(s[loose.keep])
        n_l = h_l.size
        state, _ = solve_equilibrium(straight_state(n_l, q0), h_l, loose.rest_curvature,
                                     K[:n_l], RodLoads(np.zeros((n_l, 3)), np.zeros(3)))
        p_l = centerline(state.quaternions, h_l)
        err_l = np.linalg.norm(p_l - centerline(fine.quaternions, h)[loose.keep], axis=1).max()
        assert err_l > 3 * err


def test_graded_element_count_stays_bounded_over_a_long_growing_run():
    shoot = Shoot(ShootParams.paper_growing(**CHEAP), n_elements=20)
    for _ in range(4):
        shoot.advance(10 * TAU)
        assert shoot.arclength[-1] == pytest.approx(shoot.length, rel=1e-12)
        # no two mature neighbours could merge: at most 2 ∫ ds / h_target mature elements
        k = shoot.first_growing_element
        d = np.linspace(0.0, shoot.arclength[k], 20001)
        bound = 2 * np.trapezoid(1.0 / graded_length(d, 4e-3, 1.5, 0.05), d) + 2
        assert k <= bound
    # ℓ grows 0.67 m → 2.47 m; refined there would be > 600 elements
    assert shoot.length > 2.4 and shoot.n_elements < 150
    h = np.diff(shoot.arclength)
    assert h.max() <= 0.05 * (1 + 1e-12)
    assert np.all(h[shoot.first_growing_element:] <= 4e-3 * (1 + 1e-12))
    assert shoot.positions[-1, 2] == pytest.approx(shoot.length, rel=1e-9)  # straight, vertical
    # the biology lives on the growing elements only: bounded memory too
    assert shoot.n_elements - shoot.first_growing_element < 0.06 / 2e-3 + 2
    assert shoot._hist["gravitropism"].n_points == shoot.n_elements - shoot.first_growing_element


def test_histories_are_kept_where_the_growth_zone_needs_them():
    p = ShootParams.paper_growing(time_step=900.0, max_element_length=2e-3)
    shoot = Shoot(p, n_elements=40)
    shoot.advance(12 * HOUR)
    for _ in range(3):
        shoot.advance(2 * HOUR)
        k = shoot.first_growing_element
        sigma = shoot._kin.length0 - shoot.material_coordinates
        kin = shoot._kin
        # every element that still grows (tip-side node in the zone) has its biology ...
        assert np.all(kin.in_zone_sigma(sigma[k + 1:], shoot.t))
        assert not kin.in_zone_sigma(sigma[k], shoot.t)  # ... and only those
        mid = 0.5 * (sigma[:-1] + sigma[1:])
        G = kin.regr_integral_sigma(mid, shoot.t, shoot.t + 10 * HOUR)
        assert np.all(G[:k] == 0.0) and np.all(G[k + 1:] > 0.0)
        for name, hist in shoot._hist.items():
            assert hist.n_points == shoot.n_elements - k, name
        assert np.all(np.isnan(shoot.memory["gravitropism"][:k]))
        assert np.all(np.isfinite(shoot.statoliths[k:]))
    assert k > 10


def test_merged_elements_take_the_stiffness_law_at_their_material_points():
    p = ShootParams.paper_growing(**{**CHEAP, "lignification_time": 6 * HOUR})
    shoot = Shoot(p, n_elements=20)
    shoot.advance(8 * TAU)
    k = shoot.first_growing_element
    h = np.diff(shoot.arclength)
    assert h[:k].max() > 5 * 4e-3  # merged elements exist
    _, K, _ = shoot._mechanics_inputs(shoot._kin.length0 - shoot.material_coordinates, shoot.t, k)
    kin = GrowthKinematics.from_params(p)
    kin.clock = shoot._kin.clock
    EI = []
    for a, b in zip(shoot.arclength[:k], shoot.arclength[1:k + 1]):  # oracle: 200-point midpoint
        s = a + (b - a) * (np.arange(200) + 0.5) / 200
        E = youngs_modulus(kin.exit_time_sigma(kin.material_coordinate_sigma(s, shoot.t)),
                           shoot.t, p["youngs_modulus"], p["youngs_modulus_mature"],
                           p["lignification_time"])
        EI.append(1.0 / np.mean(1.0 / (E * p.second_moment)))
    np.testing.assert_allclose(K[:k, 0], EI, rtol=1e-4)


def test_graded_state_round_trips_and_continues_bit_for_bit(tmp_path):
    shoot = Shoot(ShootParams.paper_growing(**{**CHEAP, "gravity": 9.81, "time_step": 1800.0,
                                               "gravitropism.sensitivity": 0.8}), n_elements=20)
    shoot.advance(6 * TAU)
    n = shoot.n_elements
    assert np.diff(shoot.arclength).max() > 10 * 4e-3  # graded
    shoot.save(tmp_path / "graded.npz")
    again = Shoot.load(tmp_path / "graded.npz")
    assert again.n_elements == n and again.first_growing_element == shoot.first_growing_element
    for name in ("positions", "quaternions", "rest_curvature", "arclength",
                 "material_coordinates"):
        assert np.array_equal(getattr(again, name), getattr(shoot, name)), name
    shoot.advance(2 * TAU)
    again.advance(2 * TAU)
    assert shoot.n_elements != n  # the mesh changed on the way, in both the same
    for name in ("positions", "quaternions", "rest_curvature", "material_coordinates"):
        assert np.array_equal(getattr(again, name), getattr(shoot, name)), name
    assert np.array_equal(again.statoliths, shoot.statoliths, equal_nan=True)


def test_state_files_of_format_2_still_load():
    """test/data/state_format2.npz was written by the previous version (full-size biology
    arrays, no mesh parameters); it loads, drops the mature biology and continues as before."""
    shoot = Shoot.load(DATA / "state_format2.npz")
    assert shoot.t == 12 * HOUR and shoot.first_growing_element == 0
    shoot.advance(2 * HOUR)
    assert shoot.first_growing_element > 0
    # the previous version continued to this tip (printed when the file was made)
    np.testing.assert_allclose(shoot.tip, [7.93740242e-05, 9.97187526e-05, 1.09999815e-01],
                               atol=1e-5)  # 1e-4 of the length: the mesh differs


def test_short_graded_run_agrees_with_the_refined_run():
    base = dict(time_step=900.0, max_element_length=2e-3, **{"mesh.max_length": 0.01,
                                                             "mesh.fine_length": 2e-3})
    graded = Shoot(ShootParams.paper_growing(**base, **{"mesh.grading": 1.3}), n_elements=40)
    refined = Shoot(ShootParams.paper_growing(**base, **{"mesh.grading": 1.0}), n_elements=40)
    worst = 0.0
    for _ in range(12):
        graded.advance(3 * HOUR)
        refined.advance(3 * HOUR)
        worst = max(worst, np.linalg.norm(graded.tip - refined.tip) / refined.length)
    assert graded.n_elements < 0.8 * refined.n_elements
    assert np.linalg.norm(refined.tip[:2]) > 1e-3  # the shoot did bend
    assert worst < 1e-3


def test_merged_elements_count_as_themselves_in_the_element_limit(monkeypatch):
    """Only growing elements get longer: the step's element estimate must count a merged mature
    element once, not as the ℓ/max_element_length pieces a refined mesh would have."""
    import morphorod_core.step.grow as shoot_module

    shoot = Shoot(ShootParams.paper_growing(**CHEAP), n_elements=20)
    shoot.advance(6 * TAU)
    assert shoot.length / 4e-3 > 100 > 2 * shoot.n_elements
    monkeypatch.setattr(shoot_module, "MAX_ELEMENTS", 100)
    assert shoot._growth_substeps(3600.0) == 1
    shoot.advance(3600.0)


def test_subdivided_splits_every_merged_element_and_keeps_the_kept_nodes():
    """Shoot.subdivided (issue 8 B, the graded mesh's resolution check): each level halves
    every mature element still longer than max_element_length, the old material points stay nodes and
    the rest helix is subdivided exactly (each half keeps u*); the result is an energy minimum
    close to the graded one."""
    from morphorod_core.mechanics import relax
    base = dict(time_step=900.0, max_element_length=2e-3, **{"mesh.max_length": 0.01,
                                                             "mesh.fine_length": 2e-3})
    shoot = Shoot(ShootParams.paper_growing(**base, **{"mesh.grading": 1.3}), n_elements=40)
    shoot.advance(24 * HOUR)
    k = shoot.first_growing_element
    long_ = np.diff(shoot.arclength[:k + 1]) > 2e-3 * (1 + 1e-9)
    assert long_.sum() >= 5  # there are merged elements to split
    same = shoot.subdivided(0)
    fine = shoot.subdivided(2)
    assert same.n_elements == shoot.n_elements and shoot.n_elements == shoot.subdivided(0).n_elements
    h = np.diff(shoot.arclength[:k + 1])
    pieces = np.where(h > 4e-3 * (1 + 1e-9), 4, np.where(long_, 2, 1))  # halved while > 2 mm
    assert fine.n_elements == shoot.n_elements + int(np.sum(pieces - 1))
    assert np.all(np.isin(shoot.material_coordinates, fine.material_coordinates))
    j = np.searchsorted(fine.material_coordinates, shoot.material_coordinates[:k])
    for i in np.flatnonzero(long_):  # the pieces of element i keep its u*
        assert np.array_equal(fine.rest_curvature[j[i]:j[i] + pieces[i]],
                              np.tile(shoot.rest_curvature[i], (pieces[i], 1)))
    for s in (same, fine):
        assert s.last_solve.energy_minimum
        h, K, loads = s._mechanics_inputs(s._sigma, s.t, s._first_active)
        assert relax.is_stable(s.quaternions, h, s.rest_curvature, K, loads)[0]
    assert np.linalg.norm(fine.tip - same.tip) < 1e-3 * shoot.length
    assert shoot.t == fine.t and shoot.n_elements == len(shoot.material_coordinates) - 1
    with pytest.raises(ValueError, match="levels"):
        shoot.subdivided(-1)
