"""Issue 17, items 7 and 8: a reset validates its element count and never half-happens."""

import math

import numpy as np
import pytest

from morphorod_core import Shoot, ShootParams, SolverError

HOUR = 3600.0


def _snapshot(shoot):
    return (shoot.t, shoot.steps, shoot.n_elements, shoot.initial_elements, shoot.params,
            shoot.positions, shoot.quaternions, shoot.rest_curvature, shoot.statoliths)


def _assert_same(a, b):
    assert a[:4] == b[:4] and a[4] is b[4]
    for x, y in zip(a[5:], b[5:]):
        assert np.array_equal(x, y, equal_nan=True)


@pytest.fixture(scope="module")
def grown():
    """A growing shoot refined past its initial 32 elements (so a half reset would mix sizes)."""
    shoot = Shoot(ShootParams.paper_growing(max_element_length=2e-3), n_elements=32)
    shoot.advance(4 * HOUR)
    assert shoot.n_elements > 32
    return shoot


@pytest.mark.parametrize("bad", [1, True, False, 2.7, "8", 200_000, 10**7, 0, -3, math.inf,
                                 math.nan, 8.0, "eight"])
def test_reset_with_refuses_an_element_count_the_constructor_refuses(grown, bad):
    before = _snapshot(grown)
    with pytest.raises(ValueError, match=r"n_elements must be an integer in \[2, 100000\]"):
        Shoot(grown.params, n_elements=bad)
    with pytest.raises(ValueError, match=r"n_elements must be an integer in \[2, 100000\]"):
        grown.reset_with(grown.params, n_elements=bad)
    _assert_same(_snapshot(grown), before)


def test_reset_with_a_good_element_count_restarts_with_it():
    shoot = Shoot(ShootParams.paper_constant(), n_elements=12)
    shoot.advance(HOUR)
    shoot.reset_with(ShootParams.paper_constant(time_step=120.0), n_elements=np.int64(9))
    assert shoot.t == 0.0 and shoot.n_elements == 9 and shoot.initial_elements == 9
    assert shoot.params["time_step"] == 120.0
    shoot.step()
    assert shoot.t == 120.0


def test_a_failing_reset_keeps_the_old_state_whole(grown):
    """The issue's reproduction: one Newton iteration to 1e-15 cannot find the initial
    equilibrium; the old code had already replaced t, σ and the biology, so every later step
    raised 'operands could not be broadcast'."""
    good = {"solver.max_iterations": grown.params["solver.max_iterations"],
            "solver.tolerance": grown.params["solver.tolerance"]}
    bad = {"solver.max_iterations": 1, "solver.tolerance": 1e-15}
    grown.update_params(**bad)
    before = _snapshot(grown)
    with pytest.raises(SolverError):
        grown.reset()
    _assert_same(_snapshot(grown), before)
    with pytest.raises(SolverError):
        grown.reset_with(ShootParams.paper_growing(max_element_length=2e-3, **bad),
                         n_elements=16)
    _assert_same(_snapshot(grown), before)
    grown.update_params(**good)
    t0, n0 = grown.t, grown.n_elements
    grown.step()
    assert grown.t == t0 + grown.params["time_step"] and grown.n_elements >= n0
    assert np.all(np.isfinite(grown.positions))
