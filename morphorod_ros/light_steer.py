"""``light_steer``: a closed loop that steers the shoot's tip to a target point with the lamp.

Subscribes to ``tip`` (PointStamped, plant-time stamps) and publishes ``light_position``
(PointStamped, the shoot node's movable lamp, docs/model.md §6 point lamps). Phototropism turns
the apex toward the lamp, but gravitropism and proprioception pull back, so a lamp held at the
target leaves the tip short of it. The lamp is placed at ``target + offset`` with an integral
law in plant time, ``d offset/dt = gain (target − tip)`` (``offset`` kept within
``max_offset``; reset when plant time jumps back): the steady state has the tip on the target
whenever the target is reachable. Parameters (all runtime): ``target`` (double[3], m, in
``frame_id``), ``gain`` (1/s of plant time), ``max_offset`` (m), ``frame_id``.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from .ros_args import plain_args
from .ros_conversions import msg_to_seconds, same_frame

#: name → (default, description) of the node's parameters.
PARAMETERS = {
    "target": ([0.02, 0.0, 0.03], "target point of the tip (m, frame_id): x, y, z"),
    "gain": (1.0 / 1800.0, "integral gain of the lamp offset (1/s of plant time), > 0"),
    "max_offset": (0.5, "largest distance of the lamp from the target (m), > 0"),
    "frame_id": ("world", "frame of tip, target and light_position (no tf: the shoot's frame)"),
}


def check_value(name: str, value) -> object:
    """A parameter value of the steering node, or ``ValueError`` naming it and saying why."""
    if name == "target":
        v = list(value) if isinstance(value, (list, tuple)) or hasattr(value, "__len__") else None
        if v is None or len(v) != 3 or not all(isinstance(x, (int, float)) and
                                               not isinstance(x, bool) and math.isfinite(x)
                                               for x in v):
            raise ValueError(f"parameter 'target': expected 3 finite numbers (m), got {value!r}")
        return np.array(v, float)
    if name in ("gain", "max_offset"):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or not value > 0:
            raise ValueError(f"parameter '{name}': must be a finite number > 0, got {value!r}")
        return float(value)
    if name == "frame_id":
        if not isinstance(value, str) or not value.strip():
            raise ValueError(f"parameter 'frame_id': must be a non-empty string, got {value!r}")
        return value
    return value


class LightSteer(Node):
    """Integral steering of the movable lamp from the tip error (see the module docstring)."""

    def __init__(self, node_name: str = "light_steer", **kwargs):
        super().__init__(node_name, **kwargs)
        for name, (default, text) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=text))
        self._values = {name: check_value(name, self.get_parameter(name).value)
                        for name in PARAMETERS}
        self._offset = np.zeros(3)
        self._last_t: float | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._pub = self.create_publisher(PointStamped, "light_position", 10)
        self.create_subscription(PointStamped, "tip", self._on_tip, 10)

    @property
    def offset(self) -> np.ndarray:
        return self._offset.copy()

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        new = dict(self._values)
        for param in parameters:
            if param.name in PARAMETERS:
                try:
                    new[param.name] = check_value(param.name, param.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        self._values = new
        return SetParametersResult(successful=True)

    def lamp_position(self) -> np.ndarray:
        return self._values["target"] + self._offset

    def _on_tip(self, msg: PointStamped) -> None:
        frame = self._values["frame_id"]
        if msg.header.frame_id and not same_frame(msg.header.frame_id, frame):
            self.get_logger().warn(f"tip in frame '{msg.header.frame_id}', expected '{frame}': "
                                   "ignored", throttle_duration_sec=5.0)
            return
        tip = np.array([msg.point.x, msg.point.y, msg.point.z])
        t = msg_to_seconds(msg.header.stamp)
        if not np.all(np.isfinite(tip)):
            return
        if self._last_t is not None and t < self._last_t:
            self._offset[:] = 0.0  # plant time went back (reset, load): start over
        elif self._last_t is not None:
            self._offset += self._values["gain"] * (self._values["target"] - tip) * (t - self._last_t)
            norm = float(np.linalg.norm(self._offset))
            if norm > self._values["max_offset"]:
                self._offset *= self._values["max_offset"] / norm
        self._last_t = t
        out = PointStamped()
        out.header = msg.header
        out.header.frame_id = frame
        out.point.x, out.point.y, out.point.z = (float(c) for c in self.lamp_position())
        self._pub.publish(out)


def usage_parser():
    """``light_steer``'s own options (only ``--help``); everything else is a ROS argument."""
    import argparse
    lines = "\n".join(f"  {name}: {text}" for name, (_, text) in PARAMETERS.items())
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
