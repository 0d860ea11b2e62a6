"""Fault drills of issue 7 (core side): each test reproduces a failure of the old code."""

import math
from pathlib import Path

import numpy as np
import pytest

from morphorod_core import MorphorodError, Shoot, ShootParams, SolverError, StepError
from morphorod_core.mechanics import relax
from morphorod_core.mechanics import rod as rod_module
from morphorod_core.mechanics.rod import RodLoads, centerline, solve_equilibrium, straight_state

HOUR = 3600.0


def _state(shoot):
    return (shoot.t, shoot.steps, shoot.n_elements, shoot.positions, shoot.quaternions,
            shoot.rest_curvature, shoot.statoliths, shoot.memory)


def _assert_same(a, b):
    assert a[:3] == b[:3]
    for x, y in zip(a[3:7], b[3:7]):  # statoliths and memories are NaN on mature elements
        assert np.array_equal(x, y, equal_nan=True)
    assert all(np.array_equal(a[7][k], b[7][k], equal_nan=True) for k in a[7])


# ---------------------------------------------------------------- item 2: degenerate values
@pytest.mark.parametrize("name,value,reason", [
    ("time_step", 1e-320, "normal float"),
    ("time_step", 1e-300, "degenerate"),
    ("max_element_length", 1e-320, "normal float"),
    ("max_element_length", 1e-300, "degenerate"),
    ("radius", 1e-200, "degenerate"),
    ("youngs_modulus", 1e-300, "degenerate"),
    ("growth_time", 1e-300, "degenerate"),
    ("oscillator.period", 1e-300, "degenerate"),
    ("base_direction", (1e-320, 0.0, 0.0), "normal float"),
    ("base_direction", (1e308, 1e308, 0.0), "norm"),
    ("perturbation.load", (1e200, 0.0, 0.0), "norm"),
    ("perturbation.tip_force", (0.0, 5e-324, 0.0), "normal float"),
    ("solver.max_iterations", float("nan"), "integer"),
    ("solver.max_iterations", float("inf"), "integer"),
    ("density", 10 ** 400, "float range"),
])
def test_degenerate_values_are_refused_with_a_reason(name, value, reason):
    with pytest.raises(ValueError, match=reason) as exc:
        ShootParams(**{name: value})
    assert f"'{name}'" in str(exc.value)


def test_a_tiny_time_step_no_longer_overflows_advance():
    # old: time_step 1e-320 was accepted and advance() died in OverflowError
    with pytest.raises(ValueError, match="time_step"):
        ShootParams(time_step=1e-320)
    shoot = Shoot(ShootParams.paper_constant(time_step=1e-3), n_elements=8)
    assert shoot.advance(0.01) == 10
    with pytest.raises(ValueError, match="limit"):
        shoot.advance(1e300)
    assert shoot.t == pytest.approx(0.01)


def test_fast_growth_clock_then_a_long_step_substeps_or_fails_cleanly():
    """growth_time 1 s then a 1000 s step: RuntimeError from the refinement before.

    Growth substeps keep elements short (a 3 s step = 3 growth times), and a clock beyond
    what σ resolves (θ ≈ 745 for the uniform profile) is a StepError with the state kept.
    """
    shoot = Shoot(ShootParams(), 128)
    shoot.advance(3600)
    shoot.update_params(growth_time=1.0)
    before = _state(shoot)
    with pytest.raises(StepError, match="outgrown float material coordinates"):
        shoot.step(1000.0)
    _assert_same(_state(shoot), before)
    shoot.step(3.0)
    h = np.diff(shoot.arclength)
    assert shoot.length == pytest.approx(0.071 + 0.06 * 3.0, rel=1e-6)
    growing = h[shoot.first_growing_element:]  # mature elements merge (graded mesh)
    assert np.max(growing) <= shoot.params["max_element_length"] * (1 + 1e-9)
    assert np.all(np.isfinite(shoot.positions))


def test_any_exception_in_a_step_restores_the_last_good_state(monkeypatch):
    shoot = Shoot(ShootParams.paper_growing(max_element_length=2e-3), n_elements=24)
    shoot.advance(HOUR)
    before = _state(shoot)
    calls = {"n": 0}
    from morphorod_core.mechanics import mesh
    real = mesh.refine

    def broken(params, state, graded):
        calls["n"] += 1
        state.u_rest = state.u_rest * np.nan  # half-done work before the failure
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(mesh, "refine", broken)
    with pytest.raises(StepError, match="ZeroDivisionError: injected") as exc:
        shoot.step(600.0)
    assert isinstance(exc.value, MorphorodError) and calls["n"] == 1
    _assert_same(_state(shoot), before)
    monkeypatch.setattr(mesh, "refine", real)
    shoot.step(600.0)  # it goes on from the kept state
    assert shoot.t == before[0] + 600.0


def test_solver_errors_are_library_errors():
    assert issubclass(SolverError, MorphorodError) and issubclass(StepError, MorphorodError)


# ---------------------------------------------------------------- item 14: bounded pattern cache
def test_band_pattern_cache_stays_bounded_over_many_element_counts():
    K = np.tile([1e-5, 1e-5, 1e-5], (1, 1))
    for n in range(4, 60):
        h = np.full(n, 0.05 / n)
        loads = RodLoads(np.tile([0.0, 1e-4, -1e-3], (n, 1)), np.zeros(3))
        solve_equilibrium(straight_state(n, [0, 0, 0, 1.0]), h, np.zeros((n, 3)),
                          np.repeat(K, n, axis=0), loads)
        assert len(rod_module._Pattern._cache) <= rod_module._Pattern.cache_size
    assert 59 in rod_module._Pattern._cache  # the current count stays cached


# ---------------------------------------------------------------- item 3: corrupt state files
def _tampered(tmp_path, key, value):
    shoot = Shoot(ShootParams.paper_growing(), n_elements=12)
    shoot.set_light((1.0, 0.0, 0.0))
    shoot.advance(HOUR)
    good = tmp_path / "good.npz"
    shoot.save(good)
    with np.load(good) as data:
        d = {k: data[k] for k in data.files}
    if callable(value):
        value(d)
    else:
        d[key] = np.asarray(value, dtype=d[key].dtype)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **d)
    return good, bad


def _nan_at(key, index):
    def edit(d):
        a = d[key].copy()
        a[index] = np.nan
        d[key] = a
    return edit


@pytest.mark.parametrize("key,value,reason", [
    ("t", -5.0, "'t' must be a plant time"),
    ("t", 3e9, "'t' must be a plant time"),
    ("t", np.nan, "'t' must be finite"),
    ("q", _nan_at("q", (3, 1)), "'q' must be finite"),
    ("u_rest", _nan_at("u_rest", (2, 0)), "'u_rest' must be finite"),
    ("light", [0.0, 0.0, 0.0], "'light' must hold unit vectors"),
    ("statoliths", _nan_at("statoliths", (0, 2)), "'statoliths' must be finite"),
    ("m", _nan_at("m", (1, 1)), "'m' must be finite"),
    ("w.gravitropism", _nan_at("w.gravitropism", (0, 0)), "'w.gravitropism' must be finite"),
    ("hist.vertical.values", _nan_at("hist.vertical.values", (0, 0, 0)),
     "'hist.vertical.values' must be finite"),
    ("sigma", lambda d: d.update(sigma=d["sigma"][::-1].copy()), "'sigma' must decrease"),
    ("u_rest", lambda d: d.update(u_rest=d["u_rest"][:-1]), "'u_rest' must be a numeric array"),
    ("params", lambda d: d.update(params=np.array('{"radius": -1}')), "parameter 'radius'"),
    ("q", lambda d: d.pop("q"), "missing 'q'"),
])
def test_a_corrupt_state_file_is_refused_with_the_field_named(tmp_path, key, value, reason):
    good, bad = _tampered(tmp_path, key, value)
    with pytest.raises(ValueError, match=reason) as exc:
        Shoot.load(bad)
    assert str(bad) in str(exc.value)
    Shoot.load(good).advance(600.0)  # the untouched file still loads and runs


# ---------------------------------------------------------------- item 15: initial statoliths
def _tilted(initial):
    p = ShootParams.paper_constant(base_direction=(1.0, 0.0, 1.0), statolith_initial=initial)
    return Shoot(p, n_elements=16)


def test_axial_statoliths_give_no_gravitropic_stimulus_during_the_first_reaction_time():
    shoot = _tilted("axial")
    assert np.array_equal(shoot.statoliths, np.tile([0.0, 0.0, 1.0], (16, 1)))
    delay = shoot.params["gravitropism.reaction_time"]
    while shoot.t < delay - 1e-9:
        shoot.step(min(90.0, delay - shoot.t))
        assert not np.any(shoot.memory["gravitropism"])  # the delayed stimulus is c[d3] = 0
    assert np.max(np.abs(shoot.statoliths[:, 0])) > 0.5  # while the statoliths avalanche
    shoot.step(90.0)
    assert np.min(np.abs(shoot.memory["gravitropism"][:, 1])) > 0.0  # then it acts


def test_vertical_statoliths_are_the_initial_vertical_and_act_at_once():
    vertical, default = _tilted("vertical"), _tilted("vertical")
    frames = vertical._frames[1]
    e = np.einsum("nij,i->nj", frames, [0.0, 0.0, 1.0])
    assert np.allclose(vertical.statoliths, e / np.linalg.norm(e, axis=1, keepdims=True),
                       atol=1e-15)
    assert ShootParams()["statolith_initial"] == "vertical"
    vertical.step(90.0)
    default.step(90.0)
    assert np.min(np.abs(vertical.memory["gravitropism"][:, 1])) > 1e-3
    assert np.array_equal(vertical.positions, default.positions)


def test_vertical_statoliths_reproduce_the_previous_default_bit_for_bit():
    """Tip of the pre-parameter code (main at 63b1d31) for this run (to the round-off of the
    compiled kernels; printed bit for bit by the numpy path of that commit)."""
    shoot = _tilted("vertical")
    shoot.advance(HOUR)
    golden = [-0.040699502294247084, -1.6601975569730274e-05, 0.024709335404348994]
    assert np.allclose(shoot.tip, golden, rtol=1e-9, atol=1e-12)
    axial = _tilted("axial")
    axial.advance(HOUR)
    assert np.linalg.norm(axial.tip - golden) > 1e-4  # the other choice is a different run


# ---------------------------------------------------------------- items 12, 13: the right equilibrium
def _inputs(shoot):
    h, K, loads = shoot._mechanics_inputs(shoot._sigma, shoot.t, shoot._first_active)
    return h, shoot.rest_curvature, K, loads


def test_energy_gradient_matches_finite_differences():
    from morphorod_core.mechanics.rod import energy
    from morphorod_core.mechanics.rotations import quat_exp, quat_mul
    shoot = Shoot(ShootParams.paper_constant(length=0.06), n_elements=10)
    h, _, K, loads = _inputs(shoot)
    rng = np.random.default_rng(3)
    q = quat_mul(shoot.quaternions, quat_exp(0.2 * rng.standard_normal((11, 3))))
    u = 20.0 * rng.standard_normal((10, 3))
    E, g = relax.energy_gradient(q, h, u, K, loads)
    assert E == pytest.approx(energy(q, h, u, K, loads), rel=1e-12)
    fd = np.zeros_like(g)
    for i in range(1, 11):
        for j in range(3):
            d = np.zeros((11, 3))
            d[i, j] = 1e-6
            fd[i, j] = (energy(quat_mul(q, quat_exp(d)), h, u, K, loads)
                        - energy(quat_mul(q, quat_exp(-d)), h, u, K, loads)) / 2e-6
    assert np.max(np.abs(fd - g)) < 1e-6 * np.max(np.abs(g))
    assert not np.any(g[0])


@pytest.mark.parametrize("length", [0.085, 0.10, 0.12, 0.20, 1.0])
def test_initial_state_past_buckling_is_stable_and_buckled(length):
    """Old: ℓ = 10 cm and more started on the straight saddle (tip z/ℓ = 0.999999)."""
    shoot = Shoot(ShootParams.paper_constant(length=length), n_elements=48)
    h, u, K, loads = _inputs(shoot)
    # the Hessian on the constraint set (node rotations, clamp fixed) is positive definite, up
    # to the O(h²) mismatch of the box scheme and the energy on near-null modes (is_stable)
    stable, lam, _ = relax.is_stable(shoot.quaternions, h, u, K, loads)
    assert stable
    assert shoot.tip[2] / length < 0.6  # far off the axis: sagging or hanging
    assert np.linalg.norm(shoot.tip - [0.0, 0.0, length]) / length > 0.4
    straight = rod_module.solve_equilibrium(straight_state(48, shoot.quaternions[0]), h, u, K,
                                            loads)[0]
    assert not relax.is_stable(straight.quaternions, h, u, K, loads)[0]  # the old start


def test_below_buckling_the_straight_start_is_kept_and_stable():
    shoot = Shoot(ShootParams.paper_constant(length=0.075), n_elements=24)
    assert np.hypot(*shoot.tip[:2]) < 1e-3
    assert relax.lowest_mode(shoot.quaternions, *_inputs(shoot))[0] > 0.0


def _curled_up_then_heavy():
    """Horizontal base, gravitropism curls the shoot up; then it becomes 8x heavier."""
    shoot = Shoot(ShootParams.paper_constant(base_direction=(1.0, 0.0, 0.0), length=0.05),
                  n_elements=24)
    shoot.advance(2 * HOUR)
    shoot.update_params(density=8000.0)
    return shoot


def test_a_fold_goes_down_the_energy_from_where_the_shoot_was():
    """Old: Newton converged across the fold to the far, folded-back branch (tip at x < 0)."""
    from morphorod_core.mechanics.rod import energy
    shoot = _curled_up_then_heavy()
    tip0 = shoot.tip
    h0, u0, K0, loads0 = _inputs(shoot)
    info = shoot.step(90.0)
    assert info.snap_through and info.converged
    assert info.tip_displacement == pytest.approx(np.linalg.norm(shoot.tip - tip0), rel=1e-12)
    assert shoot.tip[0] > 0.02 and shoot.tip[2] < 0.0  # it sags forward and hangs
    h, u, K, loads = _inputs(shoot)
    assert relax.is_stable(shoot.quaternions, h, u, K, loads)[0]
    assert energy(shoot.quaternions, h, u, K, loads) < energy(shoot._prev[1].quaternions, h, u,
                                                               K, loads)
    quiet = shoot.step(90.0)  # and then it follows the new branch
    assert not quiet.snap_through and quiet.tip_displacement < 0.01


def test_descent_ends_at_a_stable_equilibrium_from_a_saddle():
    shoot = Shoot(ShootParams.paper_constant(length=0.1), n_elements=24)
    h, u, K, loads = _inputs(shoot)
    straight = rod_module.solve_equilibrium(straight_state(24, shoot.quaternions[0]), h, u, K,
                                            loads)[0]
    stable, lam, mode = relax.is_stable(straight.quaternions, h, u, K, loads)
    assert not stable and lam < 0.0
    x, lam_x = relax.stable_equilibrium(straight, h, u, K, loads)
    assert relax.is_stable(x.quaternions, h, u, K, loads)[0]
    assert np.linalg.norm(centerline(x.quaternions, h)[-1] - [0, 0, 0.1]) > 0.04  # it fell


def test_a_rule_refusal_names_the_requested_parameter():
    """Found by the fuzz suite: E0 above the default E1 was refused naming E1 only."""
    with pytest.raises(ValueError, match="parameter 'youngs_modulus': must be <= "):
        ShootParams.paper_constant(youngs_modulus=2.3e9)
    with pytest.raises(ValueError, match="parameter 'youngs_modulus_mature': must be >= "):
        ShootParams(youngs_modulus_mature=1e6)
    shoot = Shoot(ShootParams.paper_growing(), n_elements=8)
    with pytest.raises(ValueError, match="parameter 'youngs_modulus': must be <= "):
        shoot.update_params(youngs_modulus=3e9)


def test_a_fold_in_a_nearly_free_valley_swings_the_hanging_tip_no_teleport():
    """Issue 7 item 13: paper_growing at day 7.38 (t = 637380 s, saved by Shoot.save): the
    branch ends at a fold in the nearly free azimuth of the hanging tip, where the flow drifts
    (the box scheme is stationary for the energy only to O(h²)). Old: the load continuation from
    straight put the tip 0.937 m away, almost upright; now the energy's Levenberg–Marquardt
    minimum from where the shoot was, 5 cm away and still hanging."""
    from morphorod_core.mechanics.rod import energy
    shoot = Shoot.load(Path(__file__).parent / "data" / "paper_growing_flat_valley_fold.npz")
    tip0 = shoot.tip
    info = shoot.step(90.0)
    assert info.snap_through
    assert info.tip_displacement < 0.1 and shoot.tip[2] < -0.2  # it still hangs
    h, u, K, loads = _inputs(shoot)
    assert relax.is_stable(shoot.quaternions, h, u, K, loads)[0]
    assert energy(shoot.quaternions, h, u, K, loads) < energy(shoot._prev[1].quaternions, h, u,
                                                               K, loads)
    assert np.linalg.norm(shoot.tip - tip0) == pytest.approx(info.tip_displacement, rel=1e-12)


def test_a_fold_goes_to_the_energy_minimum_without_the_gradient_flow(monkeypatch):
    """Issue 8 B: the fold of the test above took 16 s when the 100-step gradient flow
    (relax.descend) ran first and failed before Levenberg–Marquardt; the minimization now comes
    first (0.3 s) and reaches the same state, so the flow is never called here."""
    calls = []

    def flow(*args, **kwargs):
        calls.append(1)
        raise SolverError("the gradient flow is not expected here", 0, float("nan"))

    monkeypatch.setattr(relax, "descend", flow)
    shoot = Shoot.load(Path(__file__).parent / "data" / "paper_growing_flat_valley_fold.npz")
    info = shoot.step(90.0)
    assert info.snap_through and not calls
    assert info.tip_displacement == pytest.approx(0.0528, abs=2e-3) and shoot.tip[2] < -0.2


def test_newton_on_the_energy_reaches_the_minimum_and_refuses_a_saddle():
    """relax.newton_energy (issue 8 B): from the box scheme's equilibrium (O(h²) away) it
    reaches the minimum that Levenberg–Marquardt finds, to its tolerance in units of K/ℓ
    (a tilted clamp: no symmetry, a unique minimum); from the straight saddle past buckling
    the Hessian is not positive definite and it refuses."""
    tilted = Shoot(ShootParams.paper_constant(length=0.2, base_direction=[1.0, 0.0, 1.0]),
                   n_elements=24)
    h, u, K, loads = _inputs(tilted)
    start = tilted._rod
    x, iterations, imbalance = relax.newton_energy(start, h, u, K, loads, tol=1e-8)
    m_ref = float(np.min(K[:, 0])) / float(np.sum(h))
    g = relax.energy_gradient(x.quaternions, h, u, K, loads)[1]
    assert imbalance < 1e-8 and np.max(np.abs(g)) / m_ref == pytest.approx(imbalance)
    assert 1 <= iterations <= 20
    lm = relax.minimize_energy(start, h, u, K, loads)[0]
    assert np.max(np.abs(centerline(x.quaternions, h) - centerline(lm.quaternions, h))) < 1e-6
    assert relax.is_stable(x.quaternions, h, u, K, loads)[0]
    shoot = Shoot(ShootParams.paper_constant(length=0.2), n_elements=24)
    h, u, K, loads = _inputs(shoot)
    straight = rod_module.solve_equilibrium(straight_state(24, shoot.quaternions[0]), h, u, K,
                                            loads)[0]
    with pytest.raises(SolverError, match="not positive definite"):
        relax.newton_energy(straight, h, u, K, loads)


def test_in_a_nearly_free_valley_the_steps_stay_on_the_energy(monkeypatch):
    """Issue 8 B: paper_growing at day 8.476 (saved right after a step that kept the energy's
    minimum): the box scheme has no equilibrium near the minimum for many steps while the
    hanging tip swings. Old: every step failed the box Newton three times and ran
    Levenberg–Marquardt from the last state (60–140 ms a step). Now the steps solve the
    energy's stationarity from the warm start: no minimization, the same states (the old code
    gives this tip to 0.01 mm), each a stable minimum with its moment imbalance below
    solver.energy_tolerance."""
    shoot = Shoot.load(Path(__file__).parent / "data" / "paper_growing_hanging_valley.npz")
    assert shoot.last_solve.residual > shoot.params["solver.tolerance"]  # a kept minimum
    calls = []
    original = relax.minimize_energy

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(relax, "minimize_energy", counted)
    checked = 0
    for _ in range(4):
        n = shoot.n_elements
        info = shoot.step(90.0)
        assert info.converged and not info.snap_through
        if shoot.n_elements != n:
            continue  # the mesh changed after the solve (new nodes are interpolated)
        checked += 1
        h, u, K, loads = _inputs(shoot)
        m_ref = float(np.min(K[:, 0])) / float(np.sum(h))
        g = relax.energy_gradient(shoot.quaternions, h, u, K, loads)[1]
        assert np.max(np.abs(g)) < shoot.params["solver.energy_tolerance"] * m_ref
        assert relax.is_stable(shoot.quaternions, h, u, K, loads)[0]
    assert checked >= 2 and not calls
    # the tip the old code reached by four minimizations
    assert shoot.tip == pytest.approx([-0.298695, -0.069218, -0.386935], abs=1e-4)
