"""Fault drills of issue 7 (core side): each test reproduces a failure of the old code."""

import math

import numpy as np
import pytest

from morphorod_core import MorphorodError, Shoot, ShootParams, SolverError, StepError
from morphorod_core import rod as rod_module
from morphorod_core.rod import RodLoads, solve_equilibrium, straight_state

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

    Growth substeps keep elements short (a 10 s step = 10 growth times), and a clock beyond
    what σ resolves (θ ≈ 745 for the uniform profile) is a StepError with the state kept.
    """
    shoot = Shoot(ShootParams(), 128)
    shoot.advance(3600)
    shoot.update_params(growth_time=1.0)
    before = _state(shoot)
    with pytest.raises(StepError, match="outgrown float material coordinates"):
        shoot.step(1000.0)
    _assert_same(_state(shoot), before)
    shoot.step(10.0)
    h = np.diff(shoot.arclength)
    assert shoot.length == pytest.approx(0.071 + 0.06 * 10.0, rel=1e-6)
    growing = h[shoot.first_growing_element:]  # mature elements merge (graded mesh)
    assert np.max(growing) <= shoot.params["max_element_length"] * (1 + 1e-9)
    assert np.all(np.isfinite(shoot.positions))


def test_any_exception_in_a_step_restores_the_last_good_state(monkeypatch):
    shoot = Shoot(ShootParams.paper_growing(max_element_length=2e-3), n_elements=24)
    shoot.advance(HOUR)
    before = _state(shoot)
    calls = {"n": 0}
    real = Shoot._refine

    def broken(self):
        calls["n"] += 1
        self._u_rest = self._u_rest * np.nan  # half-done work before the failure
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(Shoot, "_refine", broken)
    with pytest.raises(StepError, match="ZeroDivisionError: injected") as exc:
        shoot.step(600.0)
    assert isinstance(exc.value, MorphorodError) and calls["n"] == 1
    _assert_same(_state(shoot), before)
    monkeypatch.setattr(Shoot, "_refine", real)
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
