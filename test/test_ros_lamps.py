"""Lamps in the node (docs/model.md §6 point lamps): the LED array parameters, the movable lamp
on light_position, the lamps marker and the Foxglove scene; pure converters without DDS."""

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from visualization_msgs.msg import Marker

from morphorod_core.parameters import FLOATS, Spec
from morphorod_ros import ros_conversions as conv
from morphorod_ros.node_parameters import NODE_SPECS, led_array
from morphorod_ros.shoot_node import ConfigError, ShootNode
from ros_helpers import fresh_namespace, set_parameter_like_cli
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from test_ros_node import FAST, collect

MARKER_QOS_SUB = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)

LEDS = {"leds.positions": (0.05, 0.0, 0.05, 0.0, 0.05, 0.05), "leds.intensities": (0.01,),
        "leds.lit": (True, False), "lamp.intensity": 0.01}


def start(graph, **params):
    overrides = [Parameter(k, value=list(v) if isinstance(v, tuple) else v)
                 for k, v in {**FAST, **params}.items()]
    return graph.add(ShootNode(context=graph.context, namespace=fresh_namespace(),
                               parameter_overrides=overrides))


# ------------------------------------------------------------------------------- pure parts
def test_lamps_marker_colours_lit_and_dark_lamps():
    stamp = conv.plant_time_to_msg(10.0)
    m = conv.lamps_marker([[0, 0, 1], [1, 0, 0]], [True, False], "world", stamp)
    assert m.type == Marker.SPHERE_LIST and m.action == Marker.ADD
    assert [(p.x, p.y, p.z) for p in m.points] == [(0, 0, 1), (1, 0, 0)]
    assert (m.colors[0].r, m.colors[0].g, m.colors[0].b) == pytest.approx(conv.LAMP_ON_COLOR[:3])
    assert (m.colors[1].r, m.colors[1].a) == pytest.approx(
        (conv.LAMP_OFF_COLOR[0], conv.LAMP_OFF_COLOR[3]))
    assert conv.lamps_marker(np.zeros((0, 3)), [], "world", stamp).action == Marker.DELETE
    with pytest.raises(ValueError, match="2 positions but 1"):
        conv.lamps_marker([[0, 0, 1], [1, 0, 0]], [True], "world", stamp)


def test_lamp_from_msg_checks_frame_and_finiteness():
    msg = PointStamped()
    msg.header.frame_id = "world"
    msg.point.x, msg.point.y, msg.point.z = 0.1, 0.0, 0.2
    assert conv.lamp_from_msg(msg, "world").tolist() == [0.1, 0.0, 0.2]
    msg.header.frame_id = "base"
    with pytest.raises(conv.LightRejected, match="frame 'base', expected 'world'"):
        conv.lamp_from_msg(msg, "world")
    msg.header.frame_id = ""
    msg.point.z = float("nan")
    with pytest.raises(conv.LightRejected, match="finite"):
        conv.lamp_from_msg(msg, "world")


def test_list_parameters_validate_and_the_led_array_must_fit_together():
    s = Spec("x", (1.0,), "m", "test", kind=FLOATS, low=0.0, high=2.0)
    assert s.validate([1, 2.0]) == (1.0, 2.0)
    for bad, match in [([3.0], "entries must be in \\[0, 2\\]"), ("1", "expected a list"),
                       ([True], "list of numbers"), ([float("nan")], "finite")]:
        with pytest.raises(ValueError, match=match):
            s.validate(bad)
    with pytest.raises(ValueError, match="list of true/false"):
        NODE_SPECS["leds.lit"].validate([1, 0])
    pos, inten, on = led_array(LEDS)
    assert pos.shape == (2, 3) and inten.tolist() == [0.01, 0.01] and on.tolist() == [True, False]
    for change, match in [({"leds.positions": (0.0, 0.0)}, "3 numbers \\(x, y, z\\) per LED"),
                          ({"leds.lit": (True,)}, "'leds.lit': one per LED \\(2"),
                          ({"leds.intensities": (1.0, 2.0, 3.0)}, "'leds.intensities'")]:
        with pytest.raises(ValueError, match=match):
            led_array({**LEDS, **change})
    assert conv.coerce_ros_value(NODE_SPECS["leds.lit"], 4, "[true, False]")[1] == [True, False]


# ------------------------------------------------------------------------------- over DDS
def test_led_array_parameters_switch_the_lamps_and_the_marker_shows_them(graph):
    node = start(graph, **LEDS)
    assert node.shoot.lamps["on"].tolist() == [True, False]
    tester = graph.node()
    target, ns = node.get_fully_qualified_name(), node.get_namespace()
    markers = collect(graph, tester, Marker, f"{ns}/lamps_marker", MARKER_QOS_SUB)
    graph.spin_until(lambda: markers, 10, "the lamps marker")
    assert len(markers[-1].points) == 2
    result, printed = set_parameter_like_cli(graph, tester, target, "leds.lit", "[false, true]")
    assert result.successful, printed
    graph.spin_until(lambda: node.shoot.lamps["on"].tolist() == [False, True], 10, "the switch")
    graph.spin_until(lambda: markers[-1].colors[1].r == pytest.approx(conv.LAMP_ON_COLOR[0])
                     and markers[-1].colors[0].a == pytest.approx(conv.LAMP_OFF_COLOR[3]),
                     10, "the marker after the switch")
    # a list that no longer fits the array is refused with the reason, nothing changes
    result, printed = set_parameter_like_cli(graph, tester, target, "leds.lit", "[true]")
    assert not result.successful and "'leds.lit': one per LED (2" in printed, printed
    assert node.shoot.lamps["on"].tolist() == [False, True]
    # changing the array's size together is fine (one atomic request)
    assert node.set_parameters_atomically([
        Parameter("leds.positions", value=[0.0, 0.0, 0.2]),
        Parameter("leds.lit", value=[True])]).successful
    graph.spin_until(lambda: node.shoot.lamps["positions"].tolist() == [[0.0, 0.0, 0.2]], 10,
                     "the new array")


def test_movable_lamp_on_light_position_steers_the_shoot(graph):
    node = start(graph, **{"phototropism.sensitivity": 4.0})
    tester = graph.node()
    ns = node.get_namespace()
    pub = tester.create_publisher(PointStamped, f"{ns}/light_position", 10)
    graph.spin_until(lambda: pub.get_subscription_count() > 0, 10, "the lamp subscription")
    msg = PointStamped()
    msg.header.frame_id = "elsewhere"
    msg.point.x, msg.point.z = 0.1, 0.05
    pub.publish(msg)
    graph.spin_until(lambda: node._lamp_rejections == 1, 10, "the refusal")
    assert node._light_rejections == 0 and node.light_messages == 0  # light_direction's own
    assert node.shoot.lamps["positions"].shape == (8, 3)  # the default ring only, all dark
    msg.header.frame_id = "world"
    pub.publish(msg)
    graph.spin_until(lambda: node.shoot.lamps["positions"].shape == (9, 3), 10, "the lamp")
    lamps = node.shoot.lamps
    assert lamps["positions"][-1].tolist() == [0.1, 0.0, 0.05] and lamps["on"][-1]
    graph.spin_until(lambda: node.shoot.tip[0] > 0.01, 30, "the tip turning toward the lamp")


def test_a_bad_led_array_at_start_up_is_a_config_error(graph):
    with pytest.raises(ConfigError, match="'leds.lit': one per LED"):
        start(graph, **{**LEDS, "leds.lit": (True,)})

