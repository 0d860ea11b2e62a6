"""Point lamps of docs/model.md §6: the light vector, its stimulus, and Shoot.set_lights."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from morphorod_core.parameters import ShootParams
from morphorod_core.biology.phototropism import (MAX_LAMPS, light_vector, normalize_lamps,
                                         phototropic_stimulus, point_phototropic_stimulus)
from morphorod_core.shoot import Shoot


def _params(**kw):
    return ShootParams.paper_constant(**{"length": 0.04, **kw})


def _run(shoot, steps=12):
    tips = []
    for _ in range(steps):
        shoot.step()
        tips.append(shoot.tip)
    return np.array(tips)


def test_light_vector_is_the_inverse_square_sum_over_lamps():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(7, 3))
    lamps = rng.normal(size=(5, 3)) + 3.0
    inten = rng.uniform(0.1, 2.0, 5)
    v = light_vector(x, lamps=lamps, intensities=inten)
    for i in range(7):
        ref = sum(I * (L - x[i]) / np.linalg.norm(L - x[i]) ** 3 for L, I in zip(lamps, inten))
        np.testing.assert_allclose(v[i], ref, rtol=1e-13)
    # plus the far light with its own weight
    far = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(light_vector(x, far, 2.5, lamps, inten), v + 2.5 * far,
                               rtol=1e-13)


def test_opposite_equal_lamps_cancel_to_darkness():
    x = np.zeros((1, 3))
    v = light_vector(x, lamps=np.array([[0.1, 0, 0], [-0.1, 0, 0]]), intensities=np.ones(2))
    assert np.linalg.norm(v) < 1e-12 * 1.0 / 0.1 ** 2  # round-off of one lamp's I/d²
    R = np.eye(3)[None]
    assert np.all(point_phototropic_stimulus(np.zeros((1, 3)), R) == 0.0)  # v = 0: darkness


def test_a_lamp_inside_the_stem_is_clamped_to_the_radius_and_at_the_point_gives_nothing():
    x = np.array([[0.0, 0.0, 0.0], [1e-5, 0.0, 0.0]])
    lamp = np.array([[0.0, 0.0, 0.0]])
    v = light_vector(x, lamps=lamp, intensities=np.ones(1), radius=5e-4)
    assert np.all(np.isfinite(v))
    assert np.all(v[0] == 0.0)  # no direction exactly at the lamp
    np.testing.assert_allclose(v[1], [-1e-5 / 5e-4 ** 3, 0, 0])  # I r / radius³ inside


def test_far_lamp_matches_the_far_light_and_saturation_scales_the_stimulus():
    R = Rotation.random(6, random_state=np.random.default_rng(2)).as_matrix()
    x = np.random.default_rng(3).normal(scale=0.05, size=(6, 3))
    direction = np.array([1.0, 2.0, 2.0]) / 3.0
    v = light_vector(x, lamps=1e6 * direction[None], intensities=np.array([1e12]))
    np.testing.assert_allclose(point_phototropic_stimulus(v, R),
                               phototropic_stimulus(direction, R), atol=1e-5)
    E = np.linalg.norm(v, axis=1)
    np.testing.assert_allclose(point_phototropic_stimulus(v, R, half_saturation=3.0),
                               point_phototropic_stimulus(v, R) * (E / (E + 3.0))[:, None])


def test_no_lamps_keeps_the_far_light_trajectory_bit_for_bit():
    ref = Shoot(_params(), 24)
    ref.set_light((1.0, 0.0, 0.0))
    a = _run(ref)
    off = Shoot(_params(), 24)
    off.set_light((1.0, 0.0, 0.0))
    off.set_lights([[0.0, 0.05, 0.05], [0.05, 0.0, 0.05]], [1.0, 0.0], on=[False, True])
    assert np.array_equal(a, _run(off))  # one lamp off, the other dark: exactly today's law


def test_a_shoot_bends_toward_a_lamp_and_follows_when_it_is_switched():
    p = _params(**{"phototropism.sensitivity": 4.0, "gravitropism.sensitivity": 0.0,
                   "proprioception.sensitivity": 0.0})
    s = Shoot(p, 24)
    s.set_lights([[0.05, 0.0, 0.04], [0.0, 0.05, 0.04]], 1e-3, on=[True, False])
    tip = _run(s, 20)[-1]
    assert tip[0] > 5e-3 and abs(tip[1]) < 1e-3
    s.set_lights([[0.05, 0.0, 0.04], [0.0, 0.05, 0.04]], 1e-3, on=[False, True])
    tip2 = _run(s, 40)[-1]
    assert tip2[1] > 5e-3 and tip2[1] > tip[1] + 5e-3


def test_set_lights_refuses_bad_input_and_keeps_the_lamps():
    s = Shoot(_params(), 8)
    s.set_lights([[0.0, 0.0, 0.1]], 2.0)
    before = s.lamps
    bad = [
        (dict(positions=[[0.0, 0.0]]), "shape \\(K, 3\\)"),
        (dict(positions=[[0.0, np.nan, 0.1]]), "finite"),
        (dict(positions=[["a", 0, 0]]), "real numbers"),
        (dict(positions=[[0.0, 0.0, 0.1]], intensities=-1.0), "\\[0, 1e12\\]"),
        (dict(positions=[[0.0, 0.0, 0.1]], intensities=[1.0, 2.0]), "one per lamp"),
        (dict(positions=[[0.0, 0.0, 0.1]], on=[1]), "booleans"),
        (dict(positions=[[0.0, 0.0, 0.1]], on=[True, False]), "one per lamp"),
        (dict(positions=np.zeros((MAX_LAMPS + 1, 3))), "at most"),
    ]
    for kwargs, match in bad:
        with pytest.raises(ValueError, match=match):
            s.set_lights(**kwargs)
        now = s.lamps
        assert all(np.array_equal(now[k], before[k]) for k in before)
    s.set_lights(None)
    assert s.lamps["positions"].shape == (0, 3)
    assert normalize_lamps([], 1.0)[0].shape == (0, 3)


def test_save_load_carries_the_lamps_and_continues_bit_for_bit(tmp_path):
    s = Shoot(_params(), 16)
    s.set_lights([[0.05, 0.0, 0.04], [0.0, 0.05, 0.04]], [1e-3, 2e-3], on=[True, False])
    _run(s, 3)
    s.save(tmp_path / "s.npz")
    t = Shoot.load(tmp_path / "s.npz")
    for k, v in s.lamps.items():
        assert np.array_equal(t.lamps[k], v)
    assert np.array_equal(_run(s, 4), _run(t, 4))
    d = dict(np.load(tmp_path / "s.npz"))
    d["lamps.intensities"] = np.array([1e-3, -1.0])
    np.savez(tmp_path / "bad.npz", **d)
    with pytest.raises(ValueError, match="corrupt state file.*intensities"):
        Shoot.load(tmp_path / "bad.npz")


def test_led_steering_scenario_tip_follows_the_lit_led_around_the_ring():
    from morphorod_core.parameters import HOUR
    from morphorod_core.scenarios import LED_RING, Event, run_scenario

    r = run_scenario("led_steering")
    assert r.completed
    for i in range(4):  # at the end of each 6 h window the apex points at the lit LED
        k = np.searchsorted(r.times, 6 * HOUR * (i + 1) - 1.0) - 1
        led = np.array(LED_RING[2 * i])
        az_tip = np.arctan2(r.tips[k, 1], r.tips[k, 0])
        az_led = np.arctan2(led[1], led[0])
        assert abs(np.angle(np.exp(1j * (az_tip - az_led)))) < np.radians(10)
        assert np.hypot(*r.tips[k, :2]) > 0.01
    with pytest.raises(ValueError, match="unknown lights entries"):
        Event(0.0, {}, lights={"position": LED_RING})
    with pytest.raises(ValueError, match="one per lamp"):
        Event(0.0, {}, lights={"positions": LED_RING, "on": [True]})


def test_tip_top_view_draws_the_lamps_of_the_run(tmp_path):
    from morphorod_core.analysis.figures import lamp_marks, run_figures
    from morphorod_core.parameters import HOUR
    from morphorod_core.scenarios import LED_RING, run_scenario

    r = run_scenario("led_steering", hours=13.0)
    pos, lit, first = lamp_marks(r)
    assert np.allclose(pos, LED_RING)
    assert lit.tolist() == [k in (0, 2, 4) for k in range(8)]  # 18 h is past the run
    assert first[[0, 2, 4]].tolist() == [0.0, 6 * HOUR, 12 * HOUR]
    assert run_figures(r, tmp_path, plots=("tip_xy",)) == {"tip_xy": "tip_xy.png"}
    assert (tmp_path / "tip_xy.png").stat().st_size > 10_000
