"""The shoot's frames on /tf: the pure converter, and the node's publishing path.

tf2_msgs has no wheel on PyPI (``pip index versions ros-jazzy-tf2-msgs``: none). The last test
builds it with the rosidl generator wheels and the system compiler (test/rosidl_build.py, ~10 s,
cached in the temp directory) and checks /tf over real Fast DDS, with the type hash a Jazzy
install announces; the others use a stand-in ``TFMessage`` and a recording publisher, so they
run where no compiler is."""

import os
import sys
import types

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter

from morphorod_core.parameters import ShootParams
from morphorod_core.shoot import Shoot
from morphorod_ros import ros_conversions as conv
from ros_helpers import fresh_namespace


def test_frame_transforms_are_the_base_and_tip_director_frames():
    shoot = Shoot(ShootParams(), n_elements=8)
    stamp = Time(sec=12, nanosec=5)
    out = conv.frame_transforms(shoot.positions, shoot.quaternions, "world", stamp, "plant1/")
    frames = conv.transforms_from_msg(out)
    assert list(frames) == ["plant1/shoot_base", "plant1/shoot_tip"]
    assert all(m.header.stamp == stamp for m in out)
    parent, base, q_base = frames["plant1/shoot_base"]
    assert parent == "world" and np.allclose(base, shoot.positions[0])
    _, tip, q_tip = frames["plant1/shoot_tip"]
    assert np.allclose(tip, shoot.tip) and np.allclose(q_tip, shoot.quaternions[-1])
    nodes = conv.frame_transforms(shoot.positions, shoot.quaternions, "world", stamp, nodes=True)
    names = [m.child_frame_id for m in nodes]
    assert names[:2] == ["shoot_base", "shoot_tip"] and len(names) == 2 + len(shoot.positions)
    assert names[-1] == f"shoot_node_{len(shoot.positions) - 1}"
    with pytest.raises(ValueError, match="quaternions"):
        conv.frame_transforms(shoot.positions, shoot.quaternions[:-1], "world", stamp)


def test_tf_prefix_follows_the_namespace():
    assert conv.tf_prefix("/") == "" and conv.tf_prefix("") == ""
    assert conv.tf_prefix("/plant1") == "plant1/" and conv.tf_prefix("/lab/p2/") == "lab/p2/"


class _Recorder:
    def __init__(self):
        self.messages = []

    def publish(self, msg):
        self.messages.append(msg)


@pytest.fixture
def tf2_standin(monkeypatch):
    """tf2_msgs.msg.TFMessage as tf2_msgs defines it (transforms: TransformStamped[])."""
    class TFMessage:
        def __init__(self, transforms=()):
            self.transforms = list(transforms)

    package, module = types.ModuleType("tf2_msgs"), types.ModuleType("tf2_msgs.msg")
    module.TFMessage = TFMessage
    monkeypatch.setitem(sys.modules, "tf2_msgs", package)
    monkeypatch.setitem(sys.modules, "tf2_msgs.msg", module)
    recorder = _Recorder()
    from morphorod_ros.shoot_node import ShootNode
    created = []

    def tf_publisher(self, msg_type):
        created.append(msg_type)
        return recorder

    monkeypatch.setattr(ShootNode, "_tf_publisher", tf_publisher)
    return TFMessage, recorder, created


@pytest.mark.parametrize("nodes", [False, True])
def test_node_publishes_its_frames_stamped_like_the_tick(graph, tf2_standin, nodes):
    from morphorod_ros.shoot_node import ShootNode
    TFMessage, recorder, created = tf2_standin
    ns = fresh_namespace("tf")
    node = graph.add(ShootNode(context=graph.context, namespace=ns, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(n_elements=16, rate=20.0, time_scale=3600.0,
                                               tf_nodes=nodes).items()]))
    assert created == [TFMessage]
    tips = []
    tester = graph.node()
    tester.create_subscription(PointStamped, f"{ns}/tip", tips.append, 10)
    graph.spin_until(lambda: len(tips) >= 3 and len(recorder.messages) >= 3, 30, "ticks")
    prefix = ns.strip("/") + "/"
    by_stamp = {(m.transforms[0].header.stamp.sec, m.transforms[0].header.stamp.nanosec): m
                for m in recorder.messages}
    matched = 0
    for tip in tips:
        msg = by_stamp.get((tip.header.stamp.sec, tip.header.stamp.nanosec))
        if msg is None:
            continue
        matched += 1
        frames = conv.transforms_from_msg(msg.transforms)
        assert {m.header.stamp == tip.header.stamp for m in msg.transforms} == {True}
        parent, position, _ = frames[prefix + "shoot_tip"]
        assert parent == "world"
        assert np.allclose(position, [tip.point.x, tip.point.y, tip.point.z])
        assert np.allclose(frames[prefix + "shoot_base"][1], [0.0, 0.0, 0.0])
        assert (prefix + "shoot_node_0" in frames) == nodes
    assert matched >= 2


def test_without_tf2_msgs_the_node_runs_and_says_so(graph, monkeypatch):
    from morphorod_ros.shoot_node import ShootNode
    monkeypatch.setitem(sys.modules, "tf2_msgs", None)  # import fails, as in the pip-only setup
    node = graph.add(ShootNode(context=graph.context, namespace=fresh_namespace("notf"),
                               parameter_overrides=[Parameter("n_elements", value=8)]))
    assert node._tf is None


#: What a Jazzy node announces for tf2_msgs/msg/TFMessage (the same hash whatever builds it).
TF_MESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


@pytest.fixture(scope="module")
def real_tf2_msgs():
    """tf2_msgs built from its definition with the rosidl wheels (skipped without a compiler)."""
    import pathlib
    import shutil
    import tempfile

    if not (shutil.which("gcc") and shutil.which("g++")):
        pytest.skip("no C/C++ compiler to build tf2_msgs with")
    pytest.importorskip("rosidl_generator_py")
    from rosidl_build import build_tf2_msgs, load_tf2_msgs
    cache = pathlib.Path(tempfile.gettempdir()) / f"morphorod-rosidl-{os.getuid()}"
    load_tf2_msgs(build_tf2_msgs(cache))
    from tf2_msgs.msg import TFMessage
    return TFMessage


def test_node_publishes_tf_over_dds_with_the_real_message(graph, real_tf2_msgs):
    from morphorod_ros.shoot_node import ShootNode
    ns = fresh_namespace("realtf")
    node = graph.add(ShootNode(context=graph.context, namespace=ns, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(n_elements=16, rate=20.0,
                                               time_scale=3600.0).items()]))
    assert node._tf is not None and node._tf[0] is real_tf2_msgs
    got, tips = [], []
    tester = graph.node()
    tester.create_subscription(real_tf2_msgs, "/tf", got.append, node.TF_QOS)
    tester.create_subscription(PointStamped, f"{ns}/tip", tips.append, 10)
    graph.spin_until(lambda: len(got) >= 3 and len(tips) >= 3, 30, "/tf and tip messages")
    (info,) = tester.get_publishers_info_by_topic("/tf")
    assert str(info.topic_type_hash) == TF_MESSAGE_HASH
    prefix = ns.strip("/") + "/"
    stamps = {(t.header.stamp.sec, t.header.stamp.nanosec): t for t in tips}
    matched = 0
    for msg in got:
        frames = conv.transforms_from_msg(msg.transforms)
        assert set(frames) == {prefix + "shoot_base", prefix + "shoot_tip"}
        stamp = msg.transforms[0].header.stamp
        tip = stamps.get((stamp.sec, stamp.nanosec))
        if tip is not None:
            matched += 1
            assert np.allclose(frames[prefix + "shoot_tip"][1],
                               [tip.point.x, tip.point.y, tip.point.z])
    assert matched >= 2
