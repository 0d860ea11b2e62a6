"""Secondary growth (issue 18, docs/model.md §11): the radius law, stiffness ∝ r⁴ and weight ∝ r²
in the grow stage, off by default and unchanged when off, and a shoot that holds itself up."""

import math

import numpy as np
import pytest

from morphorod_core import cli
from morphorod_core.biology import thickening
from morphorod_core.biology.lignification import youngs_modulus
from morphorod_core.parameters import DAY, DEFAULTS, HOUR, ShootParams
from morphorod_core.scenarios import run_scenario, scenario
from morphorod_core.shoot import Shoot
from morphorod_core.step import grow

R0, RF, TAU_R = 5e-4, 4e-3, 2 * DAY
# cheap growing shoot (as test_mesh): coarse refinement, long steps, no tropisms, merged elements
CHEAP = dict(max_element_length=4e-3, time_step=3600.0, lignification_time=6 * HOUR, **{
    "gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 0.0,
    "perturbation.load": (0, 0, 0), "perturbation.tip_force": (0, 0, 0), "gravity": 0.0,
    "mesh.grading": 1.5, "mesh.max_length": 0.05, "mesh.fine_length": 0.0})


def test_the_radius_is_the_zone_radius_in_the_zone_and_approaches_the_final_one():
    t_star = 3.0 * DAY
    r = lambda t: thickening.radius(t_star, t, R0, RF, TAU_R)  # noqa: E731
    assert r(t_star) == R0 and r(t_star - DAY) == R0  # in the zone: exactly r0
    assert thickening.radius(np.inf, 1e9, R0, RF, TAU_R) == R0  # the tip, the reduced model
    assert r(t_star + TAU_R) == pytest.approx(RF - (RF - R0) / math.e, rel=1e-14)
    assert r(t_star + 3 * TAU_R) == pytest.approx(RF - (RF - R0) * math.exp(-3), rel=1e-14)
    assert r(t_star + 60 * TAU_R) == pytest.approx(RF, rel=1e-14)
    ages = np.linspace(0.0, 10 * TAU_R, 200)
    radii = thickening.radius(t_star, t_star + ages, R0, RF, TAU_R)
    assert np.all(np.diff(radii) > 0) and radii.max() < RF
    # the time constant: the remaining gap falls by e per τr
    gap = RF - thickening.radius(0.0, np.array([1.0, 2.0]) * TAU_R, R0, RF, TAU_R)
    assert gap[0] / gap[1] == pytest.approx(math.e, rel=1e-12)
    with pytest.raises(ValueError, match="r0 <= r_f"):
        thickening.radius(0.0, 1.0, R0, 0.5 * R0, TAU_R)
    with pytest.raises(ValueError, match="time constant"):
        thickening.radius(0.0, 1.0, R0, RF, 0.0)


def test_off_by_default_and_a_final_radius_below_the_radius_is_refused_by_name():
    assert DEFAULTS["thickening.final_radius"] == 0.0
    assert not thickening.enabled(ShootParams())
    assert not thickening.enabled(ShootParams.paper_constant(**{"thickening.final_radius": RF}))
    assert thickening.enabled(ShootParams(**{"thickening.final_radius": RF}))
    with pytest.raises(ValueError, match="parameter 'thickening.final_radius': must be 0 "
                                         r"\(off\) or >= radius"):
        ShootParams(**{"thickening.final_radius": 1e-4})
    on = ShootParams(**{"thickening.final_radius": RF})
    with pytest.raises(ValueError, match="parameter 'radius': must be <= thickening.final_radius"):
        on.replace(radius=2 * RF)
    assert on.replace(**{"thickening.final_radius": 0.0}).replace(radius=2 * RF)["radius"] == 2 * RF


@pytest.fixture(scope="module")
def grown():
    """A shoot grown 8 growth times (merged mature elements) and the two parameter sets."""
    shoot = Shoot(ShootParams.paper_growing(**CHEAP), n_elements=20)
    shoot.advance(8 * 20 * HOUR)
    off = ShootParams.paper_growing(**{**CHEAP, "gravity": 9.81})
    on = off.replace(**{"thickening.final_radius": RF, "thickening.time": TAU_R})
    return shoot, off, on


def _inputs(shoot, params):
    return grow.mechanics_inputs(params, shoot.state, shoot.state.sigma, shoot.t,
                                 shoot.first_growing_element)


def test_stiffness_and_weight_of_mature_material_follow_r4_and_r2(grown):
    shoot, off, on = grown
    k = shoot.first_growing_element
    h = np.diff(shoot.arclength)
    assert k > 3 and h[:k].max() > 5 * 4e-3  # merged mature elements exist
    h_off, K_off, loads_off = _inputs(shoot, off)
    h_on, K_on, loads_on = _inputs(shoot, on)
    np.testing.assert_array_equal(h_on, h_off)
    q_off, q_on = -loads_off.f[:, 2], -loads_on.f[:, 2]
    # in the zone nothing changes; out of it the stem is stiffer and heavier
    zone = shoot.state.kin.in_zone_sigma(0.5 * (shoot.state.sigma[:-1] + shoot.state.sigma[1:]),
                                         shoot.t)
    assert zone.sum() > 3 and (~zone).sum() > k
    np.testing.assert_allclose(K_on[zone], K_off[zone], rtol=1e-13)
    np.testing.assert_allclose(q_on[zone], q_off[zone], rtol=1e-13)
    assert np.all(K_on[~zone] > K_off[~zone]) and np.all(q_on[~zone] > q_off[~zone])
    np.testing.assert_allclose(K_on[:, 2] / K_on[:, 0], on.torsion_ratio, rtol=1e-13)
    # oracle: 200-point midpoint rule of 1/(E I) and of ρ g π r² over each merged element's
    # own material points (E from lignification, r from the law, both at the exact exit times)
    kin, t = shoot.state.kin, shoot.t
    law = (on["youngs_modulus"], on["youngs_modulus_mature"], on["lignification_time"])
    EI, q = [], []
    for a, b in zip(shoot.arclength[:k], shoot.arclength[1:k + 1]):
        s = a + (b - a) * (np.arange(200) + 0.5) / 200
        t_star = kin.exit_time_sigma(kin.material_coordinate_sigma(s, t))
        r = thickening.radius(t_star, t, R0, RF, TAU_R)
        EI.append(1.0 / np.mean(1.0 / (youngs_modulus(t_star, t, *law) * math.pi * r**4 / 4)))
        q.append(np.mean(1000.0 * 9.81 * math.pi * r**2))
    # 3-point Gauss of the stage (as for E alone) against the fine rule: r⁴ varies faster than E
    np.testing.assert_allclose(K_on[:k, 0], EI, rtol=5e-4)
    np.testing.assert_allclose(q_on[:k], q, rtol=1e-4)
    # old material has reached r_f: exactly (r_f/r0)⁴ stiffer and (r_f/r0)² heavier
    fast = on.replace(**{"thickening.time": 1.0})
    _, K_fast, loads_fast = _inputs(shoot, fast)
    old = ~zone & (kin.exit_time_sigma(shoot.state.sigma[1:]) < t - 100.0)
    assert old.sum() > k // 2
    np.testing.assert_allclose(K_fast[old] / K_off[old], (RF / R0) ** 4, rtol=1e-12)
    np.testing.assert_allclose(loads_fast.f[old, 2] / loads_off.f[old, 2], (RF / R0) ** 2,
                               rtol=1e-12)
    # the perturbation load is kept as it is
    np.testing.assert_array_equal(loads_on.f[:, :2], loads_off.f[:, :2])
    np.testing.assert_array_equal(loads_on.P, loads_off.P)


def test_off_ignores_the_time_constant_and_a_final_radius_equal_to_the_radius_changes_nothing():
    """Off, the stage takes today's path (bit-identical: the time constant is never read); on with
    r_f = r0 (a stem that never thickens) reproduces it to rounding."""
    base = scenario("paper_growing").params(max_element_length=4e-3, time_step=900.0)

    def tips(**changes):
        return run_scenario("paper_growing", hours=30.0, n_elements=16, sample_interval=HOUR,
                            **{"max_element_length": 4e-3, "time_step": 900.0, **changes}).tips

    today = tips()
    assert base["thickening.final_radius"] == 0.0
    assert np.array_equal(tips(**{"thickening.time": 1.0}), today)
    same = tips(**{"thickening.final_radius": base["radius"]})
    np.testing.assert_allclose(same, today, rtol=0, atol=1e-12)


def test_a_thickening_shoot_holds_itself_up_where_the_thin_one_hangs():
    """Shortened ``upright``: a shoot whose lignified stem buckles under its weight within a day
    (E1 = 2 E0: ℓc ≈ 0.10 m at r0) hangs at 2 days (0.21 m long); thickening to 3 mm in half a day
    (ℓc ≈ 0.33 m) keeps it straight up."""
    fast = {"youngs_modulus_mature": 2e7, "lignification_time": 0.5 * DAY,
            "thickening.time": 0.5 * DAY, "time_step": 360.0, "max_element_length": 2e-3}
    ends = {}
    for rf in (0.0, 3e-3):
        shoot = Shoot(scenario("upright").params(**{**fast, "thickening.final_radius": rf}), 16)
        shoot.advance(2 * DAY)
        ends[rf] = (float(shoot.tip[2]), shoot.length)
    (z_thin, length), (z_thick, _) = ends[0.0], ends[3e-3]
    assert length == pytest.approx(0.068 + 2 * 0.072, rel=1e-9)
    assert z_thick > 0.99 * length  # upright
    assert z_thin < 0.0  # hangs below its base


def test_upright_is_a_scenario_with_thickening_on_and_saves_and_loads(tmp_path, capsys):
    sc = scenario("upright")
    p = sc.params()
    assert sc.base == "paper_growing" and sc.hours == 30 * 24 and thickening.enabled(p)
    assert cli.main(["simulate", "upright", "--hours", "2", "--out", str(tmp_path / "run"),
                     "--n-elements", "8", "--set", "time_step=900", "--no-bag",
                     "--no-figures"]) == 0
    assert "upright: 2 h simulated" in capsys.readouterr().out
    shoot = Shoot(p.replace(time_step=900.0, max_element_length=4e-3), 8)
    shoot.advance(6 * HOUR)
    shoot.save(tmp_path / "s.npz")
    back = Shoot.load(tmp_path / "s.npz")
    assert back.params == shoot.params
    shoot.advance(3 * HOUR)
    back.advance(3 * HOUR)
    assert np.array_equal(back.positions, shoot.positions)
