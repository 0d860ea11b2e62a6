"""Helpers of the ROS tests: isolated DDS domains, deadline-based waits, parameter calls.

Every test gets its own ``ROS_DOMAIN_ID`` (from the pid and a counter) and its own namespace,
with discovery limited to localhost, so concurrent test runs on one machine do not see each
other. All waits poll with a deadline; none sleeps a fixed time.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable

import rclpy
import rclpy.node
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import get_parameter_value

from morphorod_ros.ctl import set_result_line

ROOT = Path(__file__).resolve().parents[1]
_counter = itertools.count()

#: Fast DDS derives UDP ports from the domain id: ids above 232 do not work on Linux.
_DOMAINS = 229  # a prime: consecutive counters give distinct ids


def fresh_domain() -> int:
    return 1 + (os.getpid() * 31 + next(_counter) * 7) % _DOMAINS


def fresh_namespace(tag: str = "t") -> str:
    return f"/{tag}{os.getpid()}_{next(_counter)}"


def ros_env(domain: int, **extra: str) -> dict[str, str]:
    """The child environment: this process's (LD_LIBRARY_PATH of the ROS wheels) + isolation."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0", **extra)


#: A test's wait asks whether something happens at all, not how fast: none is shorter than this,
#: which a loaded machine (load 10 on 2 cores) still meets. Speed is measured by
#: scripts/node_responsiveness.py (busy against idle, in the same run), never asserted here.
MIN_DEADLINE = 60.0


class RosGraph:
    """An initialized ``rclpy.Context`` in its own domain with an executor over its nodes."""

    def __init__(self, domain: int | None = None):
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.domain = fresh_domain() if domain is None else domain
        self.context = rclpy.Context()
        self.context.init(domain_id=self.domain)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def node(self, name: str = "tester", **kwargs):
        return self.add(rclpy.node.Node(name, context=self.context, **kwargs))

    def spin_until(self, condition: Callable[[], bool], timeout: float = 10.0,
                   what: str = "condition") -> None:
        timeout = max(timeout, MIN_DEADLINE)
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)

    def call(self, client, request, timeout: float = 10.0):
        self.spin_until(lambda: client.service_is_ready(), timeout,
                        f"service {client.srv_name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"response of {client.srv_name}")
        return future.result()

    def close(self):
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        self.context.try_shutdown()


def set_parameter_like_cli(graph: RosGraph, node, target: str, name: str, text: str):
    """What ``ros2 param set <target> <name> <text>`` does: guess the type from the string
    (YAML rules), call ``<target>/set_parameters``, return the result (and what the CLI prints)."""
    client = node.create_client(SetParameters, f"{target}/set_parameters")
    try:
        request = SetParameters.Request(
            parameters=[ParameterMsg(name=name, value=get_parameter_value(text))])
        (result,) = graph.call(client, request).results
    finally:
        node.destroy_client(client)
    return result, set_result_line(result.successful, result.reason)


def get_parameters(graph: RosGraph, node, target: str, names: list[str]):
    client = node.create_client(GetParameters, f"{target}/get_parameters")
    try:
        return graph.call(client, GetParameters.Request(names=names)).values
    finally:
        node.destroy_client(client)


class NodeProcess:
    """A node started as a separate process; :meth:`stop` sends a signal and returns the code."""

    def __init__(self, argv: list[str], env: dict[str, str], cwd: Path = ROOT):
        self.argv = argv
        self._log = tempfile.TemporaryFile(mode="w+")  # a pipe nobody reads could block the node
        self.proc = subprocess.Popen(argv, env=env, cwd=cwd, stdout=self._log,
                                     stderr=subprocess.STDOUT, text=True)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            raise
        return self.proc.returncode

    def output(self) -> str:
        self._log.flush()
        self._log.seek(0)
        return self._log.read()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self._log.close()
