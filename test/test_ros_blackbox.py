"""The shoot node as a separate process, driven only through DDS (like `ros2 param set` would)."""

import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rcl_interfaces.msg import ParameterType

from morphorod_ros.ros_conversions import msg_to_seconds
from ros_helpers import ROOT, NodeProcess, RosGraph, fresh_domain, fresh_namespace, \
    get_parameters, ros_env, set_parameter_like_cli

BIN = Path(sys.executable).parent
FAST = ["-p", "n_elements:=24", "-p", "rate:=20.0", "-p", "time_scale:=3600.0"]


def shoot_node_executable() -> str:
    exe = shutil.which("shoot_node", path=str(BIN))
    assert exe, f"no shoot_node console script in {BIN}: pip install -e . (./dev does it)"
    return exe


def wait_for_tip(graph, tester, ns, timeout=40.0):
    tips = []
    tester.create_subscription(PointStamped, f"{ns}/tip", tips.append, 10)
    graph.spin_until(lambda: tips, timeout, f"{ns}/tip from the node process")
    return tips


def test_node_process_parameters_light_and_sigterm():
    domain, ns = fresh_domain(), fresh_namespace("bb")
    argv = [shoot_node_executable(), "--ros-args", "--params-file",
            str(ROOT / "config" / "shoot.yaml"), *FAST, "-r", f"__ns:={ns}"]
    graph = RosGraph(domain)
    try:
        with NodeProcess(argv, ros_env(domain)) as node:
            tester = graph.node()
            tips = wait_for_tip(graph, tester, ns)
            target = f"{ns}/shoot"
            # exactly what `ros2 param set` sends: the type guessed from the string
            accepted = [("growth_time", "36000"), ("radius", "6e-4"),
                        ("perturbation.load", "[0, 2e-6, 0]"), ("gravitropism.sensitivity", "1")]
            for name, text in accepted:
                result, printed = set_parameter_like_cli(graph, tester, target, name, text)
                assert printed == "Set parameter successful", (name, text, printed)
            values = get_parameters(graph, tester, target, ["growth_time", "radius",
                                                            "gravitropism.sensitivity"])
            assert all(v.type == ParameterType.PARAMETER_DOUBLE for v in values)
            assert [v.double_value for v in values] == [36000.0, 6e-4, 1.0]
            rejected = [("length", "0.05", "read-only"),
                        ("growth_time", "0", "must be > 0 s"),
                        ("radius", "1", "parameter 'radius': must be <= 0.1 m, got 1.0"),
                        ("growth_time", "soon", "Wrong parameter type")]
            for name, text, reason in rejected:
                result, printed = set_parameter_like_cli(graph, tester, target, name, text)
                assert not result.successful and reason in printed, (name, printed)
            (growth_time,) = get_parameters(graph, tester, target, ["growth_time"])
            assert growth_time.double_value == 36000.0  # unchanged by the rejections

            # light from +x: the tip bends toward it
            pub = tester.create_publisher(Vector3Stamped, f"{ns}/light_direction", 10)
            graph.spin_until(lambda: pub.get_subscription_count() > 0, 20, "light subscription")
            start = len(tips)
            x0 = tips[-1].point.x
            light = Vector3Stamped()
            light.header.frame_id = "world"
            light.vector.x = 1.0
            pub.publish(light)
            graph.spin_until(lambda: tips[-1].point.x > x0 + 5e-3, 30, "the tip to move to +x")
            assert len(tips) > start
            assert abs(tips[-1].point.y) < 2e-3

            code = node.stop(signal.SIGTERM)
            assert code == 0, node.output()
    finally:
        graph.close()


def test_dev_run_with_watcher_and_sigint():
    """`./dev run` (the README's run command) starts the node; shoot_watch prints its lines.
    Its default Foxglove port being taken (here an ephemeral one held by the test), it serves
    another and says which."""
    domain, ns = fresh_domain(), fresh_namespace("dev")
    taken = socket.create_server(("127.0.0.1", 0))
    env = ros_env(domain, MORPHOROD_FOXGLOVE_PORT=str(taken.getsockname()[1]))
    with taken, NodeProcess([str(ROOT / "dev"), "run", *FAST, "-r", f"__ns:={ns}"], env) as node:
        watch = subprocess.run(
            [str(BIN / "shoot_watch"), "--count", "2", "--period", "0.5", "--timeout", "40",
             "--ros-args", "-r", f"__ns:={ns}"],
            env=env, capture_output=True, text=True, timeout=90)
        assert watch.returncode == 0, watch.stdout + watch.stderr + node.output()
        lines = [line for line in watch.stdout.splitlines() if line.startswith("t = ")]
        assert len(lines) == 2, watch.stdout
        pattern = (r"t = +[\d.]+ h  length = +(\d+\.\d+| +\?) mm  tip = \( *-?[\d.]+, *-?[\d.]+, "
                   r"*[\d.]+\) mm \[world\]  offset = +[\d.]+ mm")
        assert all(re.fullmatch(pattern, line) for line in lines), lines
        code = node.stop(signal.SIGINT)
        assert code == 0, node.output()
        assert "Traceback" not in node.output()
        assert f"port {taken.getsockname()[1]} is taken" in node.output(), node.output()


def test_bad_start_up_parameter_exits_with_a_reason():
    domain = fresh_domain()
    result = subprocess.run([shoot_node_executable(), "--ros-args", "-p", "radius:=-1.0",
                             "-p", "n_elements:=24"], env=ros_env(domain), capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2
    assert "parameter 'radius': must be > 0 m" in result.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM])
def test_module_entry_point_stops_cleanly(sig):
    """`python -m morphorod_ros.shoot_node` (what ./dev run executes) ends with 0 on a signal."""
    domain, ns = fresh_domain(), fresh_namespace("mod")
    graph = RosGraph(domain)
    try:
        argv = [sys.executable, "-m", "morphorod_ros.shoot_node", "--ros-args", *FAST,
                "-r", f"__ns:={ns}"]
        with NodeProcess(argv, ros_env(domain)) as node:
            wait_for_tip(graph, graph.node(), ns)
            assert node.stop(sig) == 0, node.output()
    finally:
        graph.close()


def test_repeated_signals_during_shutdown_exit_0():
    """`ros2 launch` forwards a second SIGINT, users hit Ctrl-C twice: always exit 0, quietly."""
    domain, ns = fresh_domain(), fresh_namespace("sig")
    graph = RosGraph(domain)
    try:
        for burst in ([signal.SIGINT] * 4, [signal.SIGTERM, signal.SIGINT, signal.SIGTERM]):
            argv = [sys.executable, "-m", "morphorod_ros.shoot_node", "--ros-args", *FAST,
                    "-r", f"__ns:={ns}"]
            with NodeProcess(argv, ros_env(domain)) as node:
                wait_for_tip(graph, graph.node(), ns)
                for sig in burst:
                    if node.proc.poll() is None:
                        node.proc.send_signal(sig)
                    time.sleep(0.02)  # signals a few ms apart, landing inside the shutdown
                assert node.stop(signal.SIGINT) == 0, node.output()
                assert "Traceback" not in node.output(), node.output()
    finally:
        graph.close()


def test_sigterm_ends_the_node_while_a_tick_needs_minutes():
    """36 000 sub-steps in one tick (time_step 0.01 s at 3600x): SIGTERM still ends it at once."""
    domain, ns = fresh_domain(), fresh_namespace("long")
    graph = RosGraph(domain)
    try:
        argv = [sys.executable, "-m", "morphorod_ros.shoot_node", "--ros-args", *FAST,
                "-p", "time_step:=0.01", "-r", f"__ns:={ns}"]
        with NodeProcess(argv, ros_env(domain)) as node:
            tips = wait_for_tip(graph, graph.node(), ns)
            graph.spin_until(lambda: len(tips) >= 3, 20, "tips during the long tick")
            # it ends at all, and inside the tick: the worker is not waited for (how fast a
            # signal ends it is scripts/node_responsiveness.py's figure, not a test bound)
            assert node.stop(signal.SIGTERM, timeout=60) == 0, node.output()
            assert max(msg_to_seconds(t.header.stamp) for t in tips) < 180.0
    finally:
        graph.close()


def _start_fails(args, tmp_path):
    result = subprocess.run([sys.executable, "-m", "morphorod_ros.shoot_node", *args],
                            env=ros_env(fresh_domain()), capture_output=True, text=True,
                            timeout=60, cwd=ROOT)
    lines = result.stderr.strip().splitlines()
    return result.returncode, lines


@pytest.mark.parametrize("case", ["radius_abc", "ten_million", "after_file", "before_file"])
def test_a_wrongly_typed_start_up_value_is_refused_whatever_the_order(case, tmp_path):
    """rcl keeps the first type it saw (config/shoot.yaml's), so a later `-p radius:=abc` used to
    vanish and the node started on defaults, exit 0."""
    shoot_yaml = str(ROOT / "config" / "shoot.yaml")
    ten = tmp_path / "ten.yaml"
    ten.write_text('/**:\n  ros__parameters:\n    youngs_modulus: "ten million"\n')
    args = {"radius_abc": ["--ros-args", "--params-file", shoot_yaml, "-p", "radius:=abc"],
            "ten_million": ["--ros-args", "--params-file", shoot_yaml, "--params-file", str(ten)],
            "after_file": ["--ros-args", "--params-file", shoot_yaml, "-p", "n_elements:=many"],
            "before_file": ["--ros-args", "-p", "radius:=abc", "--params-file", shoot_yaml]}[case]
    code, lines = _start_fails(args, tmp_path)
    assert code == 2 and len(lines) == 1, lines
    name = {"ten_million": "youngs_modulus", "after_file": "n_elements"}.get(case, "radius")
    assert f"parameter '{name}'" in lines[0] and "expected" in lines[0], lines


@pytest.mark.parametrize("case", ["missing", "malformed", "unknown_flag", "bad_p"])
def test_a_bad_command_line_is_one_line_and_exit_2(case, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("shoot:\n  ros__parameters:\n    radius: [1\n")
    args, needle = {
        "missing": (["--ros-args", "--params-file", str(tmp_path / "nope.yaml")], "nope.yaml"),
        "malformed": (["--ros-args", "--params-file", str(bad)], "bad.yaml"),
        "unknown_flag": (["--ros-args", "--frobnicate"], "--frobnicate"),
        "bad_p": (["--ros-args", "-p", "radius"], "radius"),
    }[case]
    code, lines = _start_fails(args, tmp_path)
    assert code == 2 and len(lines) == 1 and needle in lines[0], lines
    assert "Traceback" not in lines[0]
