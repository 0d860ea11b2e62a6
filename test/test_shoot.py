"""The coupled shoot (docs/model.md §4–§7 on top of §3): tropisms, runtime changes, save/load, growth."""

import math

import numpy as np
import pytest

from morphorod_core import Shoot, ShootParams, SolverError
from morphorod_core.mechanics.rotations import quat_rotate

HOUR = 3600.0
STIFF = dict(youngs_modulus=1e12, youngs_modulus_mature=1e12)  # elasticity negligible (§6)
Z = np.array([0.0, 0.0, 1.0])


def apex_direction(shoot):
    return quat_rotate(shoot.quaternions[-1], Z)


def angle_from_vertical(d):
    return math.degrees(math.atan2(math.hypot(d[0], d[1]), d[2]))


def test_light_and_gravity_equal_sensitivities_settle_at_45_degrees():
    """§6 steady direction: with elasticity negligible, d3 ∥ β h + βL ℓ̂ at the apex."""
    shoot = Shoot(ShootParams.paper_constant(**STIFF), n_elements=32)
    shoot.set_light((1.0, 0.0, 0.0))
    shoot.advance(20 * HOUR)
    d = apex_direction(shoot)
    assert abs(angle_from_vertical(d) - 45.0) < 2.0
    assert d[0] > 0 and abs(d[1]) < 1e-6  # toward the light, in its plane


def test_gravitropism_bends_a_horizontal_shoot_up_and_proprioception_straightens_it(tmp_path):
    p = ShootParams.paper_constant(base_direction=(1.0, 0.0, 0.0), **STIFF,
                                   **{"proprioception.sensitivity": 0.0})
    shoot = Shoot(p, n_elements=32)
    assert angle_from_vertical(apex_direction(shoot)) == pytest.approx(90.0, abs=0.01)
    shoot.advance(0.5 * HOUR)
    assert angle_from_vertical(apex_direction(shoot)) < 30.0  # turned up toward the vertical
    assert shoot.tip[2] > 0.03
    bent = np.abs(shoot.curvature[:, :2]).sum()
    # switch gravitropism off: without proprioception the curvature stays, with it it decays
    shoot.save(tmp_path / "bent.npz")
    frozen = Shoot.load(tmp_path / "bent.npz")
    frozen.update_params(**{"gravitropism.sensitivity": 0.0})
    shoot.update_params(**{"gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 20.0})
    frozen.advance(6 * HOUR)
    shoot.advance(6 * HOUR)
    assert np.abs(frozen.curvature[:, :2]).sum() == pytest.approx(bent, rel=1e-6)
    straightened = np.abs(shoot.curvature[:, :2]).sum()
    assert straightened < 0.3 * bent


@pytest.mark.parametrize("sense", [1, -1])
def test_oscillator_alone_makes_the_tip_circle_with_period_tau_e(sense):
    period = 2 * HOUR
    p = ShootParams.paper_constant(**STIFF, **{
        "gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 0.0,
        "oscillator.sensitivity": 0.05, "oscillator.period": period, "oscillator.sense": sense,
        "time_step": 60.0})
    shoot = Shoot(p, n_elements=24)
    times, tips = [], []
    for _ in range(3 * 40):
        shoot.advance(period / 40)
        times.append(shoot.t)
        tips.append(shoot.tip[:2])
    tips = np.array(tips)
    rel = tips - tips.mean(axis=0)  # u* = ∫v dt/(r τg) circles about an offset centre
    radius = np.hypot(rel[:, 0], rel[:, 1])
    phase = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    omega = np.polyfit(times, phase, 1)[0]
    assert 2 * math.pi / abs(omega) == pytest.approx(period, rel=0.02)
    assert np.sign(omega) == sense  # σ = +1: counter-clockwise seen from above
    assert np.std(radius) < 0.05 * np.mean(radius) and np.mean(radius) > 1e-3  # a circle


def _tip_after(dt, hours=3.0):
    p = ShootParams.paper_constant(time_step=dt, **{"perturbation.tip_force": (2e-6, 0, 0)})
    shoot = Shoot(p, n_elements=32)
    shoot.advance(hours * HOUR)
    return shoot.tip


def test_time_scheme_converges_at_high_order():
    """Observed order ≈ 3.2 (fourth-order parts; the kink of the constant history at t = 0 and
    the cubic reads next to it cost a little); well above the reference's first order."""
    ref = _tip_after(5.625)
    errs = [np.linalg.norm(_tip_after(dt) - ref) for dt in (360.0, 180.0, 90.0)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 2.7), (errs, orders)
    assert np.all(orders < 4.5), (errs, orders)


def test_runtime_changes_take_effect_and_light_changes_bending():
    base = ShootParams.paper_constant(**STIFF)
    a, b = Shoot(base, n_elements=24), Shoot(base, n_elements=24)
    b.set_light((0.0, 1.0, 0.0))
    a.advance(2 * HOUR)
    b.advance(2 * HOUR)
    assert abs(a.tip[1]) < 1e-4 and b.tip[1] > 5e-3  # bends toward +y light
    b.set_light((0.0, -1.0, 0.0))
    b.advance(6 * HOUR)
    assert b.tip[1] < -5e-3
    b.set_light(None)
    assert b.light is None
    new = a.update_params(**{"gravitropism.sensitivity": 2.0, "oscillator.sensitivity": 0.5})
    assert a.params is new and new["gravitropism.sensitivity"] == 2.0
    a.advance(HOUR)
    assert np.hypot(*a.tip[:2]) > 1e-3  # the oscillator now drives the tip


BAD_VALUES = [
    ("radius", float("nan"), "NaN"),
    ("radius", float("inf"), "finite"),
    ("radius", -1e-3, "> 0"),
    ("gravitropism.sensitivity", -0.1, ">= 0"),
    ("poisson_ratio", 0.7, "<= 0.5"),
    ("oscillator.sense", 0, "one of"),
    ("oscillator.sense", 1.5, "integer"),
    ("radius", "thick", "number"),
    ("radius", True, "number"),
    ("perturbation.load", (0.0, float("nan"), 0.0), "finite"),
    ("perturbation.load", (1.0, 2.0), "3 numbers"),
    ("solver.max_iterations", 0, ">= 1"),
    ("youngs_modulus_mature", 1e6, ">= youngs_modulus"),
    ("length", 0.1, "cannot change during a run"),
    ("base_direction", (1.0, 0.0, 0.0), "cannot change during a run"),
    ("no_such_parameter", 1.0, "unknown parameter"),
]


@pytest.mark.parametrize("name,value,reason", BAD_VALUES)
def test_bad_parameter_values_are_rejected_and_change_nothing(name, value, reason):
    shoot = Shoot(ShootParams.paper_constant(), n_elements=16)
    shoot.advance(600.0)
    before = (shoot.t, shoot.positions, shoot.params)
    with pytest.raises(ValueError, match=reason) as exc:
        shoot.update_params(**{name: value})
    assert name in str(exc.value)
    assert shoot.params == before[2] and shoot.t == before[0]
    assert np.array_equal(shoot.positions, before[1])
    shoot.advance(600.0)  # and it still runs


@pytest.mark.parametrize("light,reason", [((0.0, 0.0, 0.0), "zero"),
                                          ((np.nan, 1.0, 0.0), "finite"),
                                          ((1.0, 0.0), "shape")])
def test_bad_light_is_rejected_and_keeps_the_previous_one(light, reason):
    shoot = Shoot(ShootParams.paper_constant(), n_elements=8)
    shoot.set_light((0.0, 0.0, 2.0))
    with pytest.raises(ValueError, match=reason):
        shoot.set_light(light)
    assert np.array_equal(shoot.light, [0.0, 0.0, 1.0])


@pytest.mark.parametrize("bad", [float("nan"), -1.0, 0.0, float("inf"), "1"])
def test_bad_time_steps_are_rejected(bad):
    shoot = Shoot(ShootParams.paper_constant(), n_elements=8)
    with pytest.raises(ValueError):
        shoot.step(bad)
    with pytest.raises(ValueError):
        shoot.advance(bad if bad != 0.0 else -5.0)
    assert shoot.t == 0.0


def test_failed_solve_raises_and_leaves_the_state_unchanged(monkeypatch):
    from morphorod_core.mechanics import relax

    def no_descent(*args, **kwargs):
        raise SolverError("energy descent did not settle")

    shoot = Shoot(ShootParams.paper_growing(), n_elements=16)
    shoot.advance(HOUR)
    before = (shoot.t, shoot.positions, shoot.rest_curvature, shoot.n_elements)
    # one Newton iteration cannot follow a sudden 10 mN sideways pull on the tip
    shoot.update_params(**{"solver.max_iterations": 1, "solver.tolerance": 1e-15,
                           "perturbation.tip_force": [1e-2, 0.0, 0.0]})
    monkeypatch.setattr(relax, "descend", no_descent)  # the last retries fail as well
    monkeypatch.setattr(relax, "minimize_energy", no_descent)
    with pytest.raises(SolverError, match="failed even when split"):
        shoot.step(600.0)
    assert shoot.t == before[0] and shoot.n_elements == before[3]
    assert np.array_equal(shoot.positions, before[1])
    assert np.array_equal(shoot.rest_curvature, before[2])
    shoot.update_params(**{"solver.max_iterations": 30, "solver.tolerance": 1e-10,
                           "perturbation.tip_force": [0.0, 0.0, 0.0]})
    shoot.step(600.0)
    assert shoot.t == before[0] + 600.0


def test_save_load_continues_bit_for_bit(tmp_path):
    p = ShootParams.paper_growing(max_element_length=2e-3,
                                  **{"oscillator.sensitivity": 0.3, "time_step": 90.0})
    a = Shoot(p, n_elements=40)
    a.set_light((1.0, 0.5, 0.2))
    a.advance(2 * HOUR)
    a.save(tmp_path / "state.npz")
    b = Shoot.load(tmp_path / "state.npz")
    assert b.t == a.t and b.params == a.params and np.array_equal(b.light, a.light)
    n0 = a.n_elements
    a.advance(2 * HOUR)
    b.advance(2 * HOUR)
    assert a.n_elements > n0  # refinement happened after the restart
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.quaternions, b.quaternions)
    assert np.array_equal(a.rest_curvature, b.rest_curvature)


def test_growth_refinement_keeps_elements_short_for_ten_growth_times():
    tau_g = 20 * HOUR
    p = ShootParams.paper_growing(max_element_length=4e-3, time_step=1800.0, **{
        "gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 0.0,
        "perturbation.load": (0, 0, 0), "perturbation.tip_force": (0, 0, 0),
        "youngs_modulus": 1e12, "youngs_modulus_mature": 1e12, "mesh.grading": 1.0})
    shoot = Shoot(p, n_elements=20)
    shoot.advance(10 * tau_g)
    lengths = np.diff(shoot.arclength)
    assert lengths.max() <= 4e-3 * (1 + 1e-12)
    assert shoot.length == pytest.approx(0.068 + 0.06 * 10, rel=1e-12)
    assert shoot.positions[-1, 2] == pytest.approx(shoot.length, rel=1e-9)  # straight, vertical
    assert shoot.n_elements > 150
    assert shoot.memory["gravitropism"].shape == (shoot.n_elements, 2)
    active = slice(shoot.first_growing_element, None)
    assert np.all(np.isfinite(shoot.memory["gravitropism"][active]))


def test_growth_refinement_keeps_full_precision_for_forty_growth_times(tmp_path):
    """Material points indexed by σ = ℓ0 − S: at 40 τg the tip elements' material length is
    ~1e-20 m, far below ulp(ℓ0) ≈ 1.4e-17 m where float S ran out (~32 τg, docs/model.md §4)."""
    tau_g = 20 * HOUR
    p = ShootParams.paper_growing(max_element_length=4e-3, time_step=3600.0, **{
        "gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 0.0,
        "perturbation.load": (0, 0, 0), "perturbation.tip_force": (0, 0, 0),
        "youngs_modulus": 1e12, "youngs_modulus_mature": 1e12, "mesh.grading": 1.0})
    shoot = Shoot(p, n_elements=20)
    for _ in range(4):
        shoot.advance(10 * tau_g)
        lengths = np.diff(shoot.arclength)
        assert lengths.max() <= 4e-3 * (1 + 1e-12) and lengths.min() > 0
        assert shoot.length == pytest.approx(0.068 + 0.06 * shoot.t / tau_g, rel=1e-12)
        assert shoot.arclength[-1] == pytest.approx(shoot.length, rel=1e-12)
    assert shoot.t == pytest.approx(40 * tau_g)
    assert shoot.positions[-1, 2] == pytest.approx(shoot.length, rel=1e-9)  # straight, vertical
    assert shoot.n_elements >= shoot.length / 4e-3
    assert shoot.memory["gravitropism"].shape == (shoot.n_elements, 2)
    S = shoot.material_coordinates
    assert S[0] == 0.0 and S[-1] == 0.068 and np.all(np.diff(S) >= 0)
    assert np.sum(S == 0.068) > 1  # the tip nodes are no longer distinct in S
    # and the state still saves and continues bit for bit
    shoot.save(tmp_path / "old.npz")
    again = Shoot.load(tmp_path / "old.npz")
    shoot.advance(3 * HOUR)
    again.advance(3 * HOUR)
    assert np.array_equal(again.positions, shoot.positions)
    assert np.array_equal(again.material_coordinates, shoot.material_coordinates)


def test_state_files_of_the_previous_format_are_rejected(tmp_path):
    shoot = Shoot(ShootParams.paper_growing(), n_elements=8)
    shoot.save(tmp_path / "new.npz")
    with np.load(tmp_path / "new.npz") as data:
        d = {k: data[k] for k in data.files}
    d["format"] = np.array("morphorod-shoot-1")
    d["S"] = shoot.material_coordinates
    del d["sigma"]
    np.savez(tmp_path / "old.npz", **d)
    with pytest.raises(ValueError, match="morphorod-shoot-1.*no longer supported"):
        Shoot.load(tmp_path / "old.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a morphorod state file"):
        Shoot.load(tmp_path / "other.npz")
    assert Shoot.load(tmp_path / "new.npz").n_elements == 8


def test_reduced_model_keeps_length_and_modulus():
    shoot = Shoot(ShootParams.paper_constant(), n_elements=16)
    shoot.advance(5 * HOUR)
    assert shoot.length == 0.068 and shoot.n_elements == 16
    assert shoot.arclength[-1] == pytest.approx(0.068, rel=1e-14)


def test_presets_carry_table_values_and_reference_perturbations():
    for p in (ShootParams.paper_constant(), ShootParams.paper_growing()):
        assert p["length"] == 0.068 and p["growth_zone_length"] == 0.06
        assert p["youngs_modulus"] == 1e7 and p["youngs_modulus_mature"] == 2e9
        assert p["growth_time"] == 20 * HOUR and p["lignification_time"] == 6 * 86400
        assert p["perturbation.load"] == (0.0, 1e-6, 0.0)
        assert p["perturbation.tip_force"] == (1e-7, 1e-7, 0.0)
    assert ShootParams.paper_constant()["reduced_model"]
    assert not ShootParams.paper_growing()["reduced_model"]
    with pytest.raises(ValueError, match="did you mean"):
        ShootParams().replace(**{"gravitropism.sensitivty": 1.0})


def test_default_scheme_beats_reference_backward_euler_at_tau_r_over_64():
    """Issue requirement: at least as accurate as the reference's backward Euler at dt = τr/64."""
    ref = _tip_after(5.625)
    p = ShootParams.paper_constant(time_step=11.25, time_scheme="backward_euler",
                                   **{"perturbation.tip_force": (2e-6, 0, 0)})
    euler = Shoot(p, n_elements=32)
    euler.advance(3 * HOUR)
    err_euler = np.linalg.norm(euler.tip - ref)
    err_default = np.linalg.norm(_tip_after(ShootParams()["time_step"]) - ref)
    assert err_default < err_euler


def test_initial_state_past_self_weight_buckling_is_the_buckled_one():
    """ℓ = 8.5 cm > Greenhill's 7.93 cm for E0: the straight start must not stay on the saddle."""
    below = Shoot(ShootParams.paper_constant(length=0.075), n_elements=32)
    above = Shoot(ShootParams.paper_constant(length=0.085), n_elements=32)
    assert np.hypot(*below.tip[:2]) < 1e-3
    assert np.hypot(*above.tip[:2]) > 0.02
    above.advance(HOUR)  # and the run goes on from there
    assert above.last_solve.converged
