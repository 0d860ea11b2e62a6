"""The light_steer closed loop over real DDS: the lamp it moves brings the tip to a reachable
target within 1 cm in simulated hours, where a lamp held fixed at the target falls short."""

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter

from morphorod_core.parameters import HOUR
from morphorod_core.scenarios import scenario_params
from morphorod_core.shoot import Shoot
from morphorod_ros.light_steer import LightSteer, check_value
from morphorod_ros.shoot_node import ShootNode
from ros_helpers import fresh_namespace

#: A short, stiff, fast case: 4 cm reduced-model shoot, no oscillator.
CORE = {"length": 0.04, "oscillator.sensitivity": 0.0, "phototropism.sensitivity": 1.0}
NODE = dict(n_elements=24, rate=20.0, time_scale=7200.0, preset="paper_constant")
HOURS = 8.0


@pytest.fixture(scope="module")
def target():
    """A reachable tip position: where a strong side lamp with weak gravitropism leaves it."""
    shoot = Shoot(scenario_params("paper_constant", **CORE), 24)
    shoot.set_lights([[0.2, 0.1, 0.0]], 0.04)
    shoot.update_params(**{"gravitropism.sensitivity": 0.2})
    shoot.advance(12 * HOUR)
    return shoot.tip


def start_shoot(graph, ns, **extra):
    overrides = [Parameter(k, value=v) for k, v in {**NODE, **CORE, **extra}.items()]
    return graph.add(ShootNode(context=graph.context, namespace=ns, parameter_overrides=overrides))


def test_closed_loop_reaches_the_target_where_a_fixed_lamp_does_not(graph, target):
    ns = fresh_namespace("steer")
    shoot = start_shoot(graph, ns)
    steer = graph.add(LightSteer(context=graph.context, namespace=ns, parameter_overrides=[
        Parameter("target", value=[float(c) for c in target])]))
    tips = []
    tester = graph.node()
    tester.create_subscription(PointStamped, f"{ns}/tip", tips.append, 10)

    def error():
        return np.linalg.norm(shoot.shoot.tip - target)

    graph.spin_until(lambda: tips and tips[-1].header.stamp.sec >= HOURS * HOUR, 60,
                     "the closed loop")
    late = np.array([[m.point.x, m.point.y, m.point.z] for m in tips
                     if m.header.stamp.sec >= (HOURS - 2) * HOUR])
    errors = np.linalg.norm(late - target, axis=1)
    assert len(late) > 10 and np.all(errors < 0.01), errors.max()  # there and staying there
    assert np.linalg.norm(steer.offset) > 0.0  # it moved the lamp
    assert np.allclose(shoot.shoot.lamps["positions"][-1], steer.lamp_position(), atol=0.02)

    # the same shoot with the lamp held at the target, for the same plant time: short of it
    fixed = start_shoot(graph, fresh_namespace("fixed"),
                        **{"leds.positions": [float(c) for c in target],
                           "leds.lit": [True]})
    graph.spin_until(lambda: fixed.shoot.t >= HOURS * HOUR, 60, "the fixed-lamp run")
    print(f"closed loop: at most {errors.max() * 100:.2f} cm over the last 2 h; fixed lamp: "
          f"{np.linalg.norm(fixed.shoot.tip - target) * 100:.2f} cm at {fixed.shoot.t / HOUR:.2f} h")
    assert np.linalg.norm(fixed.shoot.tip - target) > 0.01


def test_target_changes_at_runtime_and_bad_values_are_refused(graph):
    steer = graph.add(LightSteer(context=graph.context, namespace=fresh_namespace("s")))
    result = steer.set_parameters([Parameter("target", value=[0.01, 0.02, 0.03])])[0]
    assert result.successful
    assert steer.lamp_position().tolist() == [0.01, 0.02, 0.03]
    for name, value, match in [("target", [0.0, 1.0], "3 finite numbers"),
                               ("gain", -1.0, "> 0"), ("frame_id", " ", "non-empty")]:
        result = steer.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and match in result.reason
    assert steer.lamp_position().tolist() == [0.01, 0.02, 0.03]
    with pytest.raises(ValueError, match="'target'"):
        check_value("target", [0.0, float("nan"), 0.0])
