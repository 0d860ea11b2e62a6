"""An initial rest curvature (issue 17, item 14; docs/model.md §6): a pre-bent or hooked
seedling starts, without load, exactly on the arc or helix of that curvature (§3)."""

import math

import numpy as np
import pytest

from morphorod_core import Shoot, ShootParams
from morphorod_core.mechanics.rotations import quat_to_matrix, skew

UNLOADED = {"gravity": 0.0, "perturbation.load": (0.0, 0.0, 0.0),
            "perturbation.tip_force": (0.0, 0.0, 0.0)}


def closed_form(u, base_frame, s):
    """Positions of the unstressed rod of constant director curvature u: R(s) = R0 exp(s [u]x),
    p(s) = R0 ∫ exp(σ [u]x) dσ e3 (Rodrigues, integrated)."""
    u = np.asarray(u, float)
    k = np.linalg.norm(u)
    U = skew(u)
    out = []
    for si in s:
        integral = (si * np.eye(3) + (1 - math.cos(k * si)) / k**2 * U
                    + (k * si - math.sin(k * si)) / k**3 * U @ U)
        out.append(base_frame @ integral @ [0.0, 0.0, 1.0])
    return np.array(out)


@pytest.mark.parametrize("u, base", [
    ((20.0, 0.0, 0.0), (0.0, 0.0, 1.0)),     # a hook of radius 5 cm in the d2-d3 plane
    ((0.0, -35.0, 0.0), (1.0, 0.0, 1.0)),    # bent the other way from a tilted base
    ((12.0, 9.0, 15.0), (0.0, 0.0, 1.0)),    # with rest twist: a helix
])
def test_a_pre_bent_shoot_starts_on_the_arc_or_helix_of_its_rest_curvature(u, base):
    p = ShootParams.paper_constant(rest_curvature=u, base_direction=base, **UNLOADED)
    shoot = Shoot(p, n_elements=40)
    assert np.array_equal(shoot.rest_curvature, np.tile(u, (40, 1)))
    assert np.allclose(shoot.curvature, np.tile(u, (40, 1)), atol=1e-8)  # u = u*: no stress
    R0 = quat_to_matrix(shoot.quaternions[0])
    expected = closed_form(u, R0, shoot.arclength)
    assert np.max(np.linalg.norm(shoot.positions - expected, axis=1)) < 1e-9 * p["length"]
    assert np.allclose(R0[:, 2], np.asarray(base) / np.linalg.norm(base))


def test_the_rest_curvature_is_validated_saved_and_loaded(tmp_path):
    for bad, match in [((1e4, 0.0, 0.0), "norm must be <= 1000"), ((math.nan, 0, 0), "finite"),
                       ((1.0, 2.0), "3 numbers")]:
        with pytest.raises(ValueError, match=match):
            ShootParams(rest_curvature=bad)
    with pytest.raises(ValueError, match="n_elements >= 41"):  # 600/m * 6.8 cm over 8 elements
        Shoot(ShootParams(rest_curvature=(600.0, 0.0, 0.0)), n_elements=8)
    with pytest.raises(ValueError, match="read-only|cannot change"):
        Shoot().update_params(rest_curvature=(1.0, 0.0, 0.0))
    p = ShootParams.paper_growing(rest_curvature=(25.0, 0.0, 0.0))
    shoot = Shoot(p, n_elements=16)
    shoot.advance(3600.0)
    shoot.save(tmp_path / "hooked.npz")
    again = Shoot.load(tmp_path / "hooked.npz")
    assert again.params["rest_curvature"] == (25.0, 0.0, 0.0)
    assert np.array_equal(again.rest_curvature, shoot.rest_curvature)
    again.reset()  # back to the pre-bent start of its parameters
    assert np.array_equal(again.rest_curvature, np.tile([25.0, 0.0, 0.0], (16, 1)))


def test_the_default_is_the_straight_shoot_of_before():
    straight = Shoot(ShootParams.paper_growing(), n_elements=12)
    assert ShootParams()["rest_curvature"] == (0.0, 0.0, 0.0)
    assert not np.any(straight.rest_curvature)


def test_a_rest_curvature_function_of_the_material_coordinate(tmp_path):
    """u*(S) through the library: a constant function is the parameter bit for bit; a linear
    one (a clothoid, planar) starts on the rest shape integrated in closed form."""
    p = ShootParams.paper_constant(**UNLOADED)
    by_param = Shoot(p.replace(rest_curvature=(0.0, 20.0, 0.0)), n_elements=24)
    by_function = Shoot(p, n_elements=24,
                        rest_curvature=lambda S: np.tile([0.0, 20.0, 0.0], (S.size, 1)))
    assert np.array_equal(by_param.positions, by_function.positions)
    n, length, k1 = 400, p["length"], 40.0
    seen = []

    def linear(S):
        seen.append(S.copy())
        return np.stack([np.zeros_like(S), k1 * S / length, np.zeros_like(S)], axis=1)

    shoot = Shoot(p, n_elements=n, rest_curvature=linear)
    assert np.allclose(seen[0], (np.arange(n) + 0.5) * length / n)  # the element midpoints
    # u = (0, u2, 0): d3 turns toward d1 in the d1-d3 plane by φ(s) = k1 s² / (2ℓ)
    s = shoot.arclength
    fine = np.linspace(0.0, length, 200_001)
    phi = k1 * fine**2 / (2 * length)
    x = np.concatenate([[0.0], np.cumsum(np.diff(fine) * 0.5 * (np.sin(phi[1:]) + np.sin(phi[:-1])))])
    z = np.concatenate([[0.0], np.cumsum(np.diff(fine) * 0.5 * (np.cos(phi[1:]) + np.cos(phi[:-1])))])
    d1 = quat_to_matrix(shoot.quaternions[0])[:, 0]
    expected = np.interp(s, fine, x)[:, None] * d1 + np.interp(s, fine, z)[:, None] * [0, 0, 1.0]
    assert np.max(np.linalg.norm(shoot.positions - expected, axis=1)) < 1e-5 * length
    shoot.reset()  # the function is kept
    assert np.array_equal(shoot.rest_curvature, linear(seen[0]))
    for bad, match in [(lambda S: np.zeros((3,)), r"\(n, 3\)"),
                       (lambda S: np.full((S.size, 3), np.nan), "finite"),
                       (lambda S: 1 / 0, "function failed: ZeroDivisionError"),
                       (lambda S: np.full((S.size, 3), 2e3), "<= 1000"), (3.0, "a function")]:
        with pytest.raises(ValueError, match=match):
            Shoot(p, n_elements=8, rest_curvature=bad)
    with pytest.raises(ValueError, match="not both"):
        Shoot(p.replace(rest_curvature=(1.0, 0.0, 0.0)), n_elements=8, rest_curvature=linear)
    shoot.save(tmp_path / "clothoid.npz")  # the values are saved, not the function
    assert np.array_equal(Shoot.load(tmp_path / "clothoid.npz").rest_curvature,
                          shoot.rest_curvature)
