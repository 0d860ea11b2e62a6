"""ROS conventions of the node: /diagnostics, and a paused node that late subscribers still see."""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import SetBool

from morphorod_ros.ros_conversions import diagnostic_values, msg_to_seconds
from morphorod_ros.shoot_node import ShootNode
from ros_helpers import fresh_namespace

FAST = dict(n_elements=24, rate=20.0, time_scale=3600.0)


def start(graph, **params):
    overrides = [Parameter(k, value=v) for k, v in {**FAST, **params}.items()]
    return graph.add(ShootNode(context=graph.context, namespace=fresh_namespace(),
                               parameter_overrides=overrides))


def test_diagnostics_go_to_the_absolute_topic_named_after_the_node(graph):
    node = start(graph)
    ns = node.get_namespace()
    tester = graph.node()
    arrays = []
    tester.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    graph.spin_until(lambda: arrays, 10, "/diagnostics")
    (status,) = arrays[-1].status
    assert status.name == node.get_fully_qualified_name() == f"{ns}/shoot"
    assert status.hardware_id == "morphorod"
    assert float(diagnostic_values(status)["plant_time"]) >= 0.0
    assert node.count_publishers("/diagnostics") == 1
    assert node.count_publishers(f"{ns}/diagnostics") == 0


def test_a_paused_node_keeps_clock_and_frozen_state_for_late_volatile_subscribers(graph):
    node = start(graph, publish_clock=True)
    ns = node.get_namespace()
    tester = graph.node()
    client = tester.create_client(SetBool, f"{node.get_fully_qualified_name()}/pause")
    graph.spin_until(lambda: node.shoot.t > 0, 10, "a tick")
    assert graph.call(client, SetBool.Request(data=True)).success
    t_paused = node.shoot.t
    # subscribers created after the pause, with the default (volatile) durability, as RViz's
    lines, tips, clocks = [], [], []
    tester.create_subscription(PoseArray, f"{ns}/centerline", lines.append, 10)
    tester.create_subscription(PointStamped, f"{ns}/tip", tips.append, 10)
    tester.create_subscription(ClockMsg, "/clock", clocks.append, 10)
    graph.spin_until(lambda: len(lines) >= 2 and len(tips) >= 2 and len(clocks) >= 2, 15,
                     "the frozen state, twice")
    assert {msg_to_seconds(m.header.stamp) for m in lines + tips} == {t_paused}
    assert {msg_to_seconds(c.clock) for c in clocks} == {t_paused}
    assert node.shoot.t == t_paused and len(lines[-1].poses) == node.shoot.n_elements + 1
