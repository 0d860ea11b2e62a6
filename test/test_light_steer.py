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
    for name, value, match in [("target", [0.0, 1.0], "got [0.0, 1.0]"),
                               ("gain", -1.0, "range"), ("gain", 1.0, "range"),
                               ("frame_id", " ", "non-empty"),
                               ("standoff", 0.9, "must not exceed max_offset")]:
        if name == "standoff":
            steer.set_parameters([Parameter("max_offset", value=0.5)])
        result = steer.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and match in result.reason, result.reason
    (descriptor,) = steer.describe_parameters(["gain"])
    (bounds,) = descriptor.floating_point_range  # `ros2 param describe` shows the range
    assert (bounds.from_value, bounds.to_value) == (1e-7, 0.1)
    from array import array
    with pytest.raises(ValueError, match=r"got \[0.0, 1.0\]$"):  # as ros2 param set sends it
        check_value("target", array("d", [0.0, 1.0]))
    assert steer.lamp_position().tolist() == [0.01, 0.02, 0.03]
    with pytest.raises(ValueError, match="'target'"):
        check_value("target", [0.0, float("nan"), 0.0])


def test_start_up_check_reads_the_shoot_and_refuses_the_default_growing_one(graph):
    """The node's defaults (paper_growing, 6.8 cm, growing): refused with the reason, where
    light_steer used to run for hours 15-63 mm off with the lamp drifting away."""
    ns = fresh_namespace("check")
    graph.add(ShootNode(context=graph.context, namespace=ns, parameter_overrides=[
        Parameter("n_elements", value=16)]))
    steer = graph.add(LightSteer(context=graph.context, namespace=ns, parameter_overrides=[
        Parameter("target", value=[0.03, 0.01, 0.05])]))
    reason = steer.check_shoot(executor=graph.executor, timeout=20.0)
    assert reason is not None and "grows" in reason, reason
    assert steer.loop.response_time == 1440.0  # read from the shoot: 720 s delay + 720 s memory
    assert "steering the tip to [0.03, 0.01, 0.05] m" in steer.start_line()

    fixed = fresh_namespace("fixedlen")
    start_shoot(graph, fixed)  # the set-up above: 4 cm, fixed length
    ok = graph.add(LightSteer(context=graph.context, namespace=fixed, parameter_overrides=[
        Parameter("target", value=[0.02, 0.01, 0.02])]))
    assert ok.check_shoot(executor=graph.executor, timeout=20.0) is None


def test_main_refuses_with_one_line_and_exit_2(graph):
    import subprocess
    import sys
    import threading

    from ros_helpers import ROOT, ros_env

    ns = fresh_namespace("main")
    graph.add(ShootNode(context=graph.context, namespace=ns, parameter_overrides=[
        Parameter("n_elements", value=16)]))
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: graph.spin_until(stop.is_set, 120, "the test"),
                               daemon=True)
    spinner.start()
    try:
        done = subprocess.run([sys.executable, "-m", "morphorod_ros.light_steer", "--ros-args",
                               "-p", "target:=[0.03, 0.01, 0.05]", "-r", f"__ns:={ns}"],
                              cwd=ROOT, capture_output=True, text=True, timeout=90,
                              env=ros_env(graph.domain))
    finally:
        stop.set()
        spinner.join(10)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0].startswith("light_steer: cannot steer the shoot to [0.03, 0.01, 0.05]: "
                               "the shoot grows"), lines
