"""``shoot_ctl`` against a shoot node process over real DDS (in its own domain and namespace)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped

from morphorod_ros import ctl
from morphorod_ros.ros_conversions import diagnostic_values, msg_to_seconds
from ros_helpers import NodeProcess, RosGraph, fresh_domain, fresh_namespace, \
    get_parameters, ros_env

FAST = ["-p", "n_elements:=24", "-p", "rate:=20.0", "-p", "time_scale:=3600.0"]


@pytest.fixture(scope="module")
def shoot(tmp_path_factory):
    """A running node; yields (domain, namespace, graph, tester, state file)."""
    domain, ns = fresh_domain(), fresh_namespace("ctl")
    state = tmp_path_factory.mktemp("ctl") / "state.npz"
    argv = [sys.executable, "-m", "morphorod_ros.shoot_node", "--ros-args", *FAST,
            "-p", f"state_file:={state}", "-r", f"__ns:={ns}"]
    graph = RosGraph(domain)
    with NodeProcess(argv, ros_env(domain)) as node:
        tester = graph.node()
        tips = []
        tester.create_subscription(PointStamped, f"{ns}/tip", tips.append, 10)
        graph.spin_until(lambda: tips, 40, "the node's first tip")
        try:
            yield domain, ns, graph, tester, state, tips, node
        finally:
            graph.close()
            assert node.stop() == 0, node.output()


def run(shoot, capsys, monkeypatch, *args, namespace=True):
    domain, ns = shoot[0], shoot[1]
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    extra = ["--namespace", ns] if namespace else []
    code = ctl.main(["shoot_ctl", "--timeout", "20", *extra, *args])
    out, err = capsys.readouterr()
    return code, out.rstrip("\n"), err.strip()


def test_list_and_get_print_what_ros2_param_prints(shoot, capsys, monkeypatch):
    code, out, _ = run(shoot, capsys, monkeypatch, "list")
    names = out.splitlines()
    assert code == 0 and "  gravitropism.sensitivity" in names and names == sorted(names)
    code, out, _ = run(shoot, capsys, monkeypatch, "list", "--param-type")
    assert "  radius (type: double)" in out.splitlines()
    assert "  perturbation.load (type: double array)" in out.splitlines()  # ros2's wording
    assert "  publish_clock (type: boolean)" in out.splitlines()
    for name, line in [("gravitropism.sensitivity", "Double value is: 0.8"),
                       ("n_elements", "Integer value is: 24"),
                       ("frame_id", "String value is: world"),
                       ("publish_clock", "Boolean value is: False"),
                       ("perturbation.load", "Double values are: [0.0, 1e-06, 0.0]")]:
        assert run(shoot, capsys, monkeypatch, "get", name)[:2] == (0, line)
    # ros2 param get: rclpy answers no value, and ros2 prints this on stderr, exit 1
    assert run(shoot, capsys, monkeypatch, "get", "no_such") == (1, "", "Parameter not set")


def test_lines_are_ros2_params_lines_without_a_node():
    """ros2cli's own strings (ros2param/verb/get.py, ros2param/api get_parameter_type_string)."""
    from rcl_interfaces.msg import ParameterType, ParameterValue
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                           double_array_value=[0.0, 1e-6, 0.0])
    assert ctl.get_value_line(value) == "Double values are: [0.0, 1e-06, 0.0]"
    value = ParameterValue(type=ParameterType.PARAMETER_INTEGER_ARRAY, integer_array_value=[1, 2])
    assert ctl.get_value_line(value) == "Integer values are: [1, 2]"
    value = ParameterValue(type=ParameterType.PARAMETER_BOOL_ARRAY, bool_array_value=[True])
    assert ctl.get_value_line(value) == "Boolean values are: [True]"
    assert ctl.get_value_line(ParameterValue()) == "Parameter not set."
    assert ctl.CLI_TYPE_NAMES[ParameterType.PARAMETER_DOUBLE_ARRAY] == "double array"
    assert ctl.CLI_TYPE_NAMES[ParameterType.PARAMETER_BOOL] == "boolean"
    assert len(ctl.CLI_TYPE_NAMES) == 10


def test_set_uses_the_yaml_guess_and_the_cli_lines(shoot, capsys, monkeypatch):
    graph, tester, target = shoot[2], shoot[3], f"{shoot[1]}/shoot"
    assert run(shoot, capsys, monkeypatch, "set", "radius", "6e-4") == (
        0, "Set parameter successful", "")
    assert run(shoot, capsys, monkeypatch, "set", "perturbation.load", "[0, 2e-6, 0]")[0] == 0
    radius, load = get_parameters(graph, tester, target, ["radius", "perturbation.load"])
    assert radius.double_value == 6e-4 and list(load.double_array_value) == [0.0, 2e-6, 0.0]
    code, out, err = run(shoot, capsys, monkeypatch, "set", "radius", "-1")
    assert (code, out) == (1, "")
    assert err == "Setting parameter failed: parameter 'radius': must be > 0 m, got -1.0"
    code, _, err = run(shoot, capsys, monkeypatch, "set", "length", "0.05")
    assert code == 1 and err.startswith("Setting parameter failed: Trying to set a read-only")
    (radius,) = get_parameters(graph, tester, target, ["radius"])
    assert radius.double_value == 6e-4  # the refused values changed nothing


def test_services_pause_step_resume_reset_save_load(shoot, capsys, monkeypatch):
    graph, state, tips = shoot[2], shoot[4], shoot[5]
    code, _, err = run(shoot, capsys, monkeypatch, "step")
    assert code == 1 and "not paused" in err
    code, out, _ = run(shoot, capsys, monkeypatch, "pause")
    assert code == 0 and out.startswith("paused at t = ")
    t_paused = float(out.split("t = ")[1].split()[0])
    code, out, _ = run(shoot, capsys, monkeypatch, "step")
    assert code == 0 and float(out.split("t = ")[1].split()[0]) == pytest.approx(t_paused + 180)
    code, out, _ = run(shoot, capsys, monkeypatch, "save")
    assert code == 0 and str(state) in out and state.exists()
    code, out, _ = run(shoot, capsys, monkeypatch, "reset")
    assert code == 0 and out.startswith("reset to t = 0")
    graph.spin_until(lambda: msg_to_seconds(tips[-1].header.stamp) == 0.0, 10, "the reset tip")
    code, out, _ = run(shoot, capsys, monkeypatch, "load")
    assert code == 0 and out.startswith(f"loaded t = {t_paused + 180:g} s")
    node = shoot[6]
    saved = f"{t_paused + 180:g}"
    graph.spin_until(lambda: f"plant time jumped forward from t = 0 s to t = {saved} s "
                     f"(loaded {state})" in node.output(), 10, "the load's jump line")
    assert f"plant time jumped back from t = {saved} s to t = 0 s (reset)" in node.output()
    code, out, _ = run(shoot, capsys, monkeypatch, "resume")
    assert code == 0 and out.startswith("running from t = ")
    graph.spin_until(lambda: msg_to_seconds(tips[-1].header.stamp) > t_paused + 180, 20,
                     "ticks after resume")


def test_light_and_dark_reach_the_node(shoot, capsys, monkeypatch):
    ns, graph, tester = shoot[1], shoot[2], shoot[3]
    lights = []

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.startswith(f"{ns}/shoot") or status.name.startswith("shoot"):
                lights.append(diagnostic_values(status)["light"])

    for topic in (f"{ns}/diagnostics", "/diagnostics"):
        tester.create_subscription(DiagnosticArray, topic, on_diagnostics, 10)
    code, out, _ = run(shoot, capsys, monkeypatch, "light", "0", "-2", "0")
    assert code == 0 and out.endswith(f"{ns}/light_direction")
    graph.spin_until(lambda: lights and lights[-1] == "0 -1 0", 20, "the light in diagnostics")
    assert run(shoot, capsys, monkeypatch, "dark")[0] == 0
    graph.spin_until(lambda: lights[-1] == "dark", 20, "darkness in diagnostics")
    for bad in (["0", "0", "0"], ["nan", "0", "1"]):
        code, _, err = run(shoot, capsys, monkeypatch, "light", *bad)
        assert code == 2 and "light direction" in err


def test_namespace_from_ros_args_and_absolute_node(shoot, capsys, monkeypatch):
    ns = shoot[1]
    assert run(shoot, capsys, monkeypatch, "get", "rate", "--ros-args", "-r", f"__ns:={ns}",
               namespace=False)[:2] == (0, "Double value is: 20.0")
    assert run(shoot, capsys, monkeypatch, "--node", f"{ns}/shoot", "get", "rate",
               namespace=False)[:2] == (0, "Double value is: 20.0")


def test_an_absent_node_is_reported(shoot, capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(shoot[0]))
    code = ctl.main(["shoot_ctl", "--timeout", "1", "--node", "/nobody/shoot", "pause"])
    _, err = capsys.readouterr()
    assert code == 1 and "node /nobody/shoot not found" in err


def test_console_script(shoot):
    exe = shutil.which("shoot_ctl", path=str(Path(sys.executable).parent))
    assert exe, "no shoot_ctl console script: pip install -e . (./dev does it)"
    result = subprocess.run([exe, "--namespace", shoot[1], "get", "time_scale"],
                            env=ros_env(shoot[0]), capture_output=True, text=True, timeout=60)
    assert (result.returncode, result.stdout.strip()) == (0, "Double value is: 3600.0"), \
        result.stderr


def test_lines_match_ros2cli():
    assert ctl.set_result_line(True, "") == "Set parameter successful"
    assert ctl.set_result_line(False, "why") == "Setting parameter failed: why"
    assert ctl.set_result_line(False, "") == "Setting parameter failed"
    assert ctl.target_name("shoot", "/") == "/shoot"
    assert ctl.target_name("shoot", "/lab1") == "/lab1/shoot"
    assert ctl.target_name("/a/b", "/lab1") == "/a/b"
