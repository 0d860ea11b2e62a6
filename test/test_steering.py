"""The lamp-steering law against the library's Shoot (no DDS): it converges where the target is
reachable, holds the lamp in its workspace, says when it cannot get there, and the start-up
check refuses the node's default growing shoot with the reason."""

import numpy as np
import pytest

from morphorod_core.parameters import HOUR
from morphorod_core.scenarios import scenario_params
from morphorod_core.shoot import Shoot
from morphorod_ros.steering import GAIN_MARGIN, LampSteering, response_time, \
    steering_feasibility

#: test_light_steer's set-up: a 4 cm shoot of fixed length (paper_constant), no oscillator.
CORE = {"length": 0.04, "oscillator.sensitivity": 0.0, "phototropism.sensitivity": 1.0}
TICK = 360.0  # s of plant time per tip sample (the node's default is 60 s; coarser is faster)


@pytest.fixture(scope="module")
def target():
    """A reachable tip position: where a strong side lamp with weak gravitropism leaves it."""
    shoot = Shoot(scenario_params("paper_constant", **CORE), 16)
    shoot.set_lights([[0.2, 0.1, 0.0]], 0.04)
    shoot.update_params(**{"gravitropism.sensitivity": 0.2})
    shoot.advance(12 * HOUR)
    return shoot.tip


def run(loop, shoot, hours, tick=TICK):
    tips, lamps = [], []
    for _ in range(int(hours * HOUR / tick)):
        lamp = loop.update(shoot.t, shoot.tip)
        shoot.set_lights(lamp[None], 0.01)
        shoot.advance(tick)
        tips.append(shoot.tip)
        lamps.append(lamp)
    return np.array(tips), np.array(lamps)


def test_converges_on_a_reachable_target_with_the_lamp_in_its_workspace(target):
    shoot = Shoot(scenario_params("paper_constant", **CORE), 16)
    loop = LampSteering(target, max_offset=0.3)
    tips, lamps = run(loop, shoot, 8.0)
    late = np.linalg.norm(tips[-int(2 * HOUR / TICK):] - target, axis=1)
    print(f"steering: {late.max() * 1000:.1f} mm at most over the last 2 h, lamp at "
          f"{np.round(lamps[-1], 3).tolist()}")
    assert late.max() < 0.008, late.max()  # there and staying there
    assert not loop.status.out_of_reach
    assert np.all(np.linalg.norm(lamps - target, axis=1) <= 0.3 + 1e-9)  # the workspace
    assert np.all(np.linalg.norm(lamps[1:] - tips[:-1], axis=1) >= loop.standoff - 1e-9)


def test_an_unreachable_target_is_reported_and_the_lamp_does_not_drift():
    """Straight up out of a 4 cm shoot's reach: the lamp stops at its bound (anti-windup), the
    loop says so, and the lamp then stays put (the old law drifted to its 0.5 m limit)."""
    shoot = Shoot(scenario_params("paper_constant", **CORE), 16)
    loop = LampSteering([0.0, 0.0, 0.06], max_offset=0.05, response_time=1440.0)
    _, lamps = run(loop, shoot, 8.0)
    assert loop.status.out_of_reach and loop.status.saturated
    assert np.all(np.linalg.norm(lamps - loop.target, axis=1) <= 0.05 + 1e-9)
    held = lamps[-int(HOUR / TICK):]
    assert np.allclose(held, held[-1])  # held, not drifting


def test_gain_is_scheduled_on_the_response_time_and_time_going_back_restarts():
    loop = LampSteering([0.01, 0.0, 0.03], gain=1.0, response_time=1440.0)
    assert loop.gain == pytest.approx(1.0 / (GAIN_MARGIN * 1440.0))
    loop.update(0.0, [0.0, 0.0, 0.04])
    loop.update(3600.0, [0.0, 0.0, 0.04])
    assert np.linalg.norm(loop.offset) > 0
    loop.update(10.0, [0.0, 0.0, 0.04])  # reset or load on the shoot node: a fresh start
    fresh = LampSteering([0.01, 0.0, 0.03], gain=1.0, response_time=1440.0)
    fresh.update(0.0, [0.0, 0.0, 0.04])
    assert np.allclose(loop.offset, fresh.offset) and np.linalg.norm(loop.offset) < 0.02
    with pytest.raises(ValueError, match="gain"):
        LampSteering([0, 0, 0.03], gain=0.0)


def node_values(preset, **extra):
    values = dict(scenario_params(preset, **extra))
    values["lamp.intensity"] = 0.01  # the node's default
    return values


def test_start_up_check_refuses_the_default_growing_shoot_and_says_why(target):
    default = node_values("paper_growing")  # the node's default preset, 6.8 cm, growing
    reason = steering_feasibility(default, (0.03, 0.01, 0.05))
    assert reason is not None and "grows" in reason and "reduced_model" in reason, reason
    assert steering_feasibility(node_values("paper_constant", **CORE), target) is None
    assert "beyond the shoot's length" in steering_feasibility(
        node_values("paper_constant", **CORE), (0.0, 0.0, 0.05))
    assert "phototropism" in steering_feasibility(
        node_values("paper_constant", **{**CORE, "phototropism.sensitivity": 0.0}), target)
    off = node_values("paper_constant", **CORE)
    off["lamp.intensity"] = 0.0
    assert "lamp.intensity" in steering_feasibility(off, target)
    slow = node_values("paper_growing", growth_time=1e7)  # growth too slow to matter
    assert steering_feasibility(slow, (0.03, 0.01, 0.05)) is None
    assert response_time(default) == 1440.0
