"""config/shoot.rviz against the running node's publishers, and the launch file's decisions."""

import importlib.util
import sys
import types

import pytest
import yaml
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from morphorod_ros.shoot_node import ShootNode
from ros_helpers import ROOT, RosGraph, fresh_namespace

#: RViz display class → the message type it subscribes to.
DISPLAY_TYPES = {
    "rviz_default_plugins/PoseArray": "geometry_msgs/msg/PoseArray",
    "rviz_default_plugins/Marker": "visualization_msgs/msg/Marker",
    "rviz_default_plugins/PointStamped": "geometry_msgs/msg/PointStamped",
}
RELIABILITY = {"Reliable": ReliabilityPolicy.RELIABLE, "Best Effort": ReliabilityPolicy.BEST_EFFORT}
DURABILITY = {"Volatile": DurabilityPolicy.VOLATILE,
              "Transient Local": DurabilityPolicy.TRANSIENT_LOCAL}


def rviz_config():
    return yaml.safe_load((ROOT / "config" / "shoot.rviz").read_text())


def test_rviz_config_subscribes_to_what_the_node_publishes_with_its_qos():
    config = rviz_config()
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "world"
    displays = [d for d in manager["Displays"] if "Topic" in d]
    assert {d["Class"] for d in displays} == set(DISPLAY_TYPES)  # PoseArray, Marker, tip
    graph = RosGraph()
    try:
        ns = fresh_namespace("rviz")
        node = graph.add(ShootNode(context=graph.context, namespace=ns))
        published = dict(node.get_topic_names_and_types())
        for display in displays:
            topic = display["Topic"]
            name = ns + topic["Value"]  # the rviz file is for the root namespace
            assert topic["Value"].startswith("/"), topic
            assert published.get(name) == [DISPLAY_TYPES[display["Class"]]], (name, published)
            (info,) = [i for i in node.get_publishers_info_by_topic(name)
                       if i.node_name == node.get_name()]
            qos = info.qos_profile
            assert RELIABILITY[topic["Reliability Policy"]] == qos.reliability, name
            assert DURABILITY[topic["Durability Policy"]] == qos.durability, name
            assert topic["History Policy"] == "Keep Last"  # (history and depth are not
            # announced in discovery: only reliability and durability decide the match)
        marker = [d for d in displays if d["Class"] == "rviz_default_plugins/Marker"]
        assert marker[0]["Topic"]["Durability Policy"] == "Transient Local"
    finally:
        graph.close()


# ------------------------------------------------------------------------------------ launch
class _Recorder:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Configuration(_Recorder):
    def perform(self, context):
        return context[self.args[0]]


@pytest.fixture
def launch_module(monkeypatch):
    """shoot.launch.py loaded with recording stand-ins for launch / launch_ros (not on PyPI)."""
    stubs = {
        "launch": {"LaunchDescription": _Recorder},
        "launch.actions": {n: _Recorder for n in ("DeclareLaunchArgument", "LogInfo",
                                                  "OpaqueFunction")},
        "launch.substitutions": {"LaunchConfiguration": _Configuration,
                                 "PathJoinSubstitution": _Recorder},
        "launch_ros": {},
        "launch_ros.actions": {"Node": _Recorder},
        "launch_ros.substitutions": {"FindPackageShare": _Recorder},
    }
    for name, attributes in stubs.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("shoot_launch",
                                                  ROOT / "launch" / "shoot.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _launch(module, **given):
    context = {"use_sim_time": "false", "publish_clock": "", "rviz": "false", **given}
    return module._actions(context)


def test_launch_arguments_and_the_clock_warning(launch_module):
    (description,) = [launch_module.generate_launch_description()]
    declared = {a.args[0]: a.kwargs["default_value"] for a in description.args[0] if a.args}
    assert {"params_file", "namespace", "use_sim_time", "publish_clock", "rviz",
            "rviz_config"} <= set(declared)
    assert declared["rviz"] == "false" and declared["publish_clock"] == ""
    assert declared["rviz_config"].args[0][1:] == ["config", "shoot.rviz"]

    (shoot,) = _launch(launch_module)
    assert shoot.kwargs["executable"] == "shoot_node"
    assert shoot.kwargs["parameters"][1:] == [{"use_sim_time": False}]  # publish_clock as the file

    warning, shoot = _launch(launch_module, use_sim_time="true")
    assert "use_sim_time:=true" in warning.kwargs["msg"] and "publish_clock" in warning.kwargs["msg"]
    (shoot,) = _launch(launch_module, use_sim_time="True", publish_clock="true")
    assert shoot.kwargs["parameters"][1:] == [{"use_sim_time": True}, {"publish_clock": True}]
    assert launch_module.clock_warning("false", "") is None


def test_launch_rviz_uses_the_shipped_config_in_the_namespace(launch_module):
    shoot, rviz = _launch(launch_module, rviz="true", use_sim_time="true", publish_clock="1")
    assert rviz.kwargs["executable"] == "rviz2" and rviz.kwargs["package"] == "rviz2"
    assert rviz.kwargs["arguments"][0] == "-d"
    assert rviz.kwargs["arguments"][1].args[0] == "rviz_config"
    assert rviz.kwargs["parameters"] == [{"use_sim_time": True}]
    assert rviz.kwargs["namespace"].args[0] == shoot.kwargs["namespace"].args[0] == "namespace"
    remapped = dict(rviz.kwargs["remappings"])
    topics = {d["Topic"]["Value"] for d in rviz_config()["Visualization Manager"]["Displays"]
              if "Topic" in d}
    assert set(remapped) == topics and all(remapped[t] == t.lstrip("/") for t in topics)
