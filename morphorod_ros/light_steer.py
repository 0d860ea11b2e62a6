"""``light_steer``: a closed loop that steers the shoot's tip to a target point with the lamp.

Subscribes to ``tip`` (PointStamped, plant-time stamps) and publishes ``light_position``
(PointStamped, the shoot node's movable lamp, docs/model.md §6 point lamps). Phototropism turns
the apex toward the lamp, but gravitropism and proprioception pull back, so a lamp held at the
target leaves the tip short of it: the lamp is placed at ``target + offset`` with an integral
law in plant time (:class:`morphorod_ros.steering.LampSteering`: filtered error, gain scheduled
on the shoot's response time, a bounded lamp workspace with anti-windup, out-of-reach detection).
At start it reads the shoot node's parameters (``shoot_node``) and refuses, with the reason and
exit code 2, a shoot it cannot steer (no phototropism, the lamp off, a target beyond the shoot's
length, a shoot growing faster than the loop settles: :func:`steering_feasibility`); then it logs
one line with the target, the gain in use and the workspace. Parameters (all runtime, see
``light_steer --help``): ``target``, ``gain``, ``max_offset``, ``standoff``, ``tolerance``,
``response_time``, ``shoot_node``, ``frame_id``.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from .ros_args import plain_args
from .ros_conversions import msg_to_seconds, same_frame
from .steering import GAIN_MARGIN, LampSteering, response_time, steering_feasibility

#: name → (default, description, numeric range or None) of the node's parameters.
PARAMETERS = {
    "target": ([0.02, 0.0, 0.03], "target point of the tip (m, frame_id): x, y, z", None),
    "gain": (1.0 / 1800.0, "integral gain of the lamp offset (1/s of plant time); scheduled "
             "down to 1/(1.25 response_time) so the loop outwaits the shoot's delay", (1e-7, 0.1)),
    "max_offset": (0.5, "largest distance of the lamp from the target (m)", (1e-3, 100.0)),
    "standoff": (0.02, "nearest the lamp comes to the tip (m): closer, the light direction "
                 "flips as the tip passes it", (1e-3, 1.0)),
    "tolerance": (0.005, "tip error (m) below which the target counts as reached; held above it "
                  "at a workspace bound, the target is reported out of reach", (1e-4, 1.0)),
    "response_time": (0.0, "the shoot's phototropic delay + memory (s of plant time) the gain is "
                      "scheduled on; 0: read from shoot_node (else 1440 s, the node's default)",
                      (0.0, 1e6)),
    "shoot_node": ("shoot", "the shoot node whose parameters are checked at start (relative to "
                   "this node's namespace, or absolute; empty: no check)", None),
    "frame_id": ("world", "frame of tip, target and light_position (no tf: the shoot's frame)",
                 None),
}

#: The shoot node's default response time (phototropism.reaction_time + memory_time), s.
DEFAULT_RESPONSE_TIME = 1440.0
#: What the start-up check reads from the shoot node.
SHOOT_PARAMETERS = ("phototropism.sensitivity", "lamp.intensity", "length", "reduced_model",
                    "growth_zone_length", "growth_time", "phototropism.reaction_time",
                    "phototropism.memory_time")


def _shown(value) -> str:
    """A parameter value as a user wrote it: ``[0.0, 1.0]``, not ``array('d', [0.0, 1.0])``."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    elif isinstance(value, (list, tuple)):
        value = list(value)
    return repr(value)


def check_value(name: str, value) -> object:
    """A parameter value of the steering node, or ``ValueError`` naming it and saying why."""
    if name == "target":
        v = list(value) if isinstance(value, (list, tuple)) or hasattr(value, "__len__") else None
        if isinstance(value, str) or v is None or len(v) != 3 or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                for x in v):
            raise ValueError(f"parameter 'target': expected 3 finite numbers (m), got "
                             f"{_shown(value)}")
        return np.array(v, float)
    if name in ("gain", "max_offset", "standoff", "tolerance", "response_time"):
        low, high = PARAMETERS[name][2]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or not (value > 0 or (name == "response_time"
                                                                   and value == 0)) \
                or value > high:
            bound = ">= 0" if name == "response_time" else "> 0"
            raise ValueError(f"parameter '{name}': must be a finite number {bound} and <= "
                             f"{high:g}, got {_shown(value)}")
        return float(value)
    if name in ("frame_id", "shoot_node"):
        if not isinstance(value, str) or (name == "frame_id" and not value.strip()):
            raise ValueError(f"parameter '{name}': must be a non-empty string, got "
                             f"{_shown(value)}")
        return value
    return value


def _descriptor(name: str) -> ParameterDescriptor:
    _, text, bounds = PARAMETERS[name]
    descriptor = ParameterDescriptor(description=text)
    if bounds is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=bounds[0],
                                                              to_value=bounds[1], step=0.0)]
        descriptor.additional_constraints = f"[{bounds[0]:g}, {bounds[1]:g}]"
    return descriptor


class LightSteer(Node):
    """The steering node: :class:`morphorod_ros.steering.LampSteering` between ``tip`` and
    ``light_position`` (see the module docstring)."""

    def __init__(self, node_name: str = "light_steer", **kwargs):
        super().__init__(node_name, **kwargs)
        for name, (default, _, _) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(name))
        self._values = {name: check_value(name, self.get_parameter(name).value)
                        for name in PARAMETERS}
        v = self._values
        self._loop = LampSteering(v["target"], v["gain"], v["response_time"]
                                  or DEFAULT_RESPONSE_TIME, v["max_offset"], v["standoff"],
                                  tolerance=v["tolerance"])
        self._reported = False  # the out-of-reach warning, once per episode
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._pub = self.create_publisher(PointStamped, "light_position", 10)
        self.create_subscription(PointStamped, "tip", self._on_tip, 10)

    @property
    def offset(self) -> np.ndarray:
        return self._loop.offset.copy()

    @property
    def loop(self) -> LampSteering:
        return self._loop

    def start_line(self) -> str:
        """What the node says at start: the target, the gain in use and the workspace."""
        loop, v = self._loop, self._values
        return (f"steering the tip to {_shown(v['target'])} m in '{v['frame_id']}': gain "
                f"{loop.gain:.3g} 1/s (requested {loop.gain_requested:.3g}, at most "
                f"1/({GAIN_MARGIN:g} x {loop.response_time:g} s response time)), lamp within "
                f"{loop.max_offset:g} m of the target and at least {loop.standoff:g} m from the "
                f"tip, tolerance {loop.tolerance * 1000:g} mm")

    def shoot_parameters(self, executor=None, timeout: float = 5.0) -> dict | None:
        """The shoot node's parameters of :data:`SHOOT_PARAMETERS`, None if it does not answer
        within ``timeout`` s (or ``shoot_node`` is empty)."""
        name = self._values["shoot_node"].strip()
        if not name:
            return None
        target = name if name.startswith("/") else \
            self.get_namespace().rstrip("/") + "/" + name
        client = self.create_client(GetParameters, f"{target}/get_parameters")
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                return None
            future = client.call_async(GetParameters.Request(names=list(SHOOT_PARAMETERS)))
            rclpy.spin_until_future_complete(self, future, executor=executor,
                                             timeout_sec=timeout)
            if not future.done() or future.result() is None \
                    or len(future.result().values) != len(SHOOT_PARAMETERS):
                return None
            return {n: Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                    for n, v in zip(SHOOT_PARAMETERS, future.result().values)}
        finally:
            self.destroy_client(client)

    def check_shoot(self, executor=None, timeout: float = 5.0) -> str | None:
        """Read the shoot's parameters: schedule the gain on its response time and return why it
        cannot be steered to the target (None: it can, or the shoot node was not found)."""
        values = self.shoot_parameters(executor, timeout)
        if values is None:
            if self._values["shoot_node"].strip():
                self.get_logger().warn(
                    f"shoot node '{self._values['shoot_node']}' did not answer within "
                    f"{timeout:g} s: its parameters are not checked (response time "
                    f"{self._loop.response_time:g} s assumed)")
            return None
        if not self._values["response_time"]:
            self._loop.response_time = response_time(values)
        return steering_feasibility(values, self._values["target"], self._loop.gain_requested,
                                    self._loop.tolerance)

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        new = dict(self._values)
        for param in parameters:
            if param.name in PARAMETERS:
                try:
                    new[param.name] = check_value(param.name, param.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        loop = self._loop
        if not new["standoff"] <= new["max_offset"]:
            return SetParametersResult(successful=False, reason=(
                f"parameter 'standoff' ({new['standoff']:g} m) must not exceed max_offset "
                f"({new['max_offset']:g} m)"))
        self._values = new
        loop.target = np.array(new["target"], float)
        loop.gain_requested, loop.max_offset = new["gain"], new["max_offset"]
        loop.standoff, loop.tolerance = new["standoff"], new["tolerance"]
        if new["response_time"]:
            loop.response_time = new["response_time"]
        loop.status.out_of_reach, loop.stalled_for, self._reported = False, 0.0, False
        return SetParametersResult(successful=True)

    def lamp_position(self) -> np.ndarray:
        return self._loop.lamp()

    def _on_tip(self, msg: PointStamped) -> None:
        frame = self._values["frame_id"]
        if msg.header.frame_id and not same_frame(msg.header.frame_id, frame):
            self.get_logger().warn(f"tip in frame '{msg.header.frame_id}', expected '{frame}': "
                                   "ignored", throttle_duration_sec=5.0)
            return
        tip = np.array([msg.point.x, msg.point.y, msg.point.z])
        if not np.all(np.isfinite(tip)):
            return
        lamp = self._loop.update(msg_to_seconds(msg.header.stamp), tip)
        status = self._loop.status
        if status.out_of_reach and not self._reported:
            self._reported = True
            self.get_logger().warn(
                f"target out of reach: the tip stays {status.error * 1000:.0f} mm from it with "
                f"the lamp at the edge of its workspace for {status.stalled_for / 3600:.1f} h; "
                "the lamp is held there (change target, max_offset or standoff)")
        elif not status.out_of_reach:
            self._reported = False
        out = PointStamped()
        out.header = msg.header
        out.header.frame_id = frame
        out.point.x, out.point.y, out.point.z = (float(c) for c in lamp)
        self._pub.publish(out)


def usage_parser():
    """``light_steer``'s own options (only ``--help``); everything else is a ROS argument."""
    import argparse
    lines = "\n".join(f"  {name}: {text}" for name, (_, text, _) in PARAMETERS.items())
    return argparse.ArgumentParser(
        prog="light_steer", formatter_class=argparse.RawDescriptionHelpFormatter,
        description=__doc__.splitlines()[0].strip("`").replace("``", ""),
        usage="light_steer [-h] [--ros-args [-p NAME:=VALUE] [-r __ns:=/NS] ...]",
        epilog=f"parameters (-p NAME:=VALUE, or ros2 param set at runtime):\n{lines}\n"
               "example:\n  light_steer --ros-args -p target:=[0.03,0.01,0.05] "
               "-r __ns:=/plant1")


def main(args: list[str] | None = None) -> int:
    """Entry point of ``light_steer``: init, spin until Ctrl-C or shutdown, clean up;
    ``--help`` prints the usage and exits 0 without starting a node."""
    argv = list(sys.argv if args is None else args)
    usage_parser().parse_args(plain_args(argv)[1:])  # --help exits here, before rclpy.init
    rclpy.init(args=argv)
    node = None
    try:
        node = LightSteer()
        reason = node.check_shoot()
        if reason is not None:
            print(f"light_steer: cannot steer the shoot to {_shown(node._values['target'])}: "
                  f"{reason}", file=sys.stderr)
            return 2
        node.get_logger().info(node.start_line())
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
