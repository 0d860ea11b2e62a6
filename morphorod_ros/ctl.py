"""``shoot_ctl``: control a running shoot node over rclpy, without the ``ros2`` CLI.

    shoot_ctl list                          # ros2 param list /shoot
    shoot_ctl get gravitropism.sensitivity  # ros2 param get /shoot gravitropism.sensitivity
    shoot_ctl set radius 6e-4               # ros2 param set /shoot radius 6e-4
    shoot_ctl pause | resume | step | reset | save | load     # the node's ~/ services
    shoot_ctl light 1 0 0                   # a far light toward +x (ros2 topic pub light_direction)
    shoot_ctl dark                          # darkness
    shoot_ctl --namespace /lab1 --node shoot pause      # the node /lab1/shoot

``set`` guesses the type of VALUE by the YAML rules of ``ros2 param set`` and prints the same
lines: ``Set parameter successful``, or ``Setting parameter failed: <reason>`` on stderr (and
exits 1). ``get`` prints ``ros2 param get``'s ``Double value is: 0.8``. Services print the node's
answer; exit 1 when it refuses. The node must be in this process's ``ROS_DOMAIN_ID``.
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import get_parameter_value
from std_srvs.srv import SetBool, Trigger

from ._signals import ros_session
from .ros_conversions import LightRejected, normalize_direction

#: ``ros2 param get``'s label of each parameter type.
GET_LABELS = {
    ParameterType.PARAMETER_BOOL: ("Boolean value is:", "bool_value"),
    ParameterType.PARAMETER_INTEGER: ("Integer value is:", "integer_value"),
    ParameterType.PARAMETER_DOUBLE: ("Double value is:", "double_value"),
    ParameterType.PARAMETER_STRING: ("String value is:", "string_value"),
    ParameterType.PARAMETER_BYTE_ARRAY: ("Byte values are:", "byte_array_value"),
    ParameterType.PARAMETER_BOOL_ARRAY: ("Boolean values are:", "bool_array_value"),
    ParameterType.PARAMETER_INTEGER_ARRAY: ("Integer values are:", "integer_array_value"),
    ParameterType.PARAMETER_DOUBLE_ARRAY: ("Double values are:", "double_array_value"),
    ParameterType.PARAMETER_STRING_ARRAY: ("String values are:", "string_array_value"),
}

#: ``ros2 param list --param-type``'s name of each type (ros2param.api.get_parameter_type_string).
CLI_TYPE_NAMES = {
    ParameterType.PARAMETER_BOOL: "boolean",
    ParameterType.PARAMETER_INTEGER: "integer",
    ParameterType.PARAMETER_DOUBLE: "double",
    ParameterType.PARAMETER_STRING: "string",
    ParameterType.PARAMETER_BYTE_ARRAY: "byte array",
    ParameterType.PARAMETER_BOOL_ARRAY: "boolean array",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
    ParameterType.PARAMETER_STRING_ARRAY: "string array",
    ParameterType.PARAMETER_NOT_SET: "not set",
}

#: What ``ros2 param get`` says (on stderr, exit 1) when the node has no such parameter.
NOT_DECLARED = "Parameter not set"

#: Trigger services of the node (``~/NAME``) by command.
TRIGGERS = {"step": "step", "reset": "reset", "save": "save_state", "load": "load_state"}


class CtlError(RuntimeError):
    """The node cannot be reached or did not answer in time (the message says which)."""


def set_result_line(successful: bool, reason: str) -> str:
    """What ``ros2 param set`` prints for one result."""
    line = "Set parameter successful" if successful else "Setting parameter failed"
    return line + (f": {reason}" if reason else "")


def get_value_line(value) -> str:
    """What ``ros2 param get`` prints for one ``rcl_interfaces/ParameterValue`` (Jazzy: integer
    and double arrays as lists, ``[0.0, 1.0]``, not ``array('d', [...])``)."""
    if value.type == ParameterType.PARAMETER_NOT_SET:
        return "Parameter not set."
    label, field = GET_LABELS[value.type]
    shown = getattr(value, field)
    if value.type in (ParameterType.PARAMETER_INTEGER_ARRAY,
                      ParameterType.PARAMETER_DOUBLE_ARRAY):
        shown = shown.tolist() if hasattr(shown, "tolist") else list(shown)
    return f"{label} {shown}"


def target_name(node: str, namespace: str) -> str:
    """Fully qualified name of the target: ``--node`` if absolute, else under ``namespace``."""
    if node.startswith("/"):
        return node
    return namespace.rstrip("/") + "/" + node


class ShootCtl(Node):
    """A short-lived client node; every call waits at most ``timeout`` seconds."""

    def __init__(self, target: str, timeout: float):
        super().__init__("shoot_ctl", start_parameter_services=False)
        self.target = target
        self.timeout = timeout

    def _call(self, srv_type, name: str, request):
        client = self.create_client(srv_type, f"{self.target}/{name}")
        try:
            if not client.wait_for_service(timeout_sec=self.timeout):
                raise CtlError(f"node {self.target} not found (no {client.srv_name} within "
                               f"{self.timeout:g} s; same ROS_DOMAIN_ID? right --node and "
                               "--namespace?)")
            future = client.call_async(request)
            rclpy.spin_until_future_complete(self, future, timeout_sec=self.timeout)
            if not future.done():
                raise CtlError(f"{client.srv_name} did not answer within {self.timeout:g} s")
            return future.result()
        finally:
            self.destroy_client(client)

    def list(self, with_types: bool = False) -> list[str]:
        names = sorted(self._call(ListParameters, "list_parameters",
                                  ListParameters.Request()).result.names)
        if not with_types:
            return [f"  {name}" for name in names]
        descriptors = self._call(DescribeParameters, "describe_parameters",
                                 DescribeParameters.Request(names=names)).descriptors
        return [f"  {d.name} (type: {CLI_TYPE_NAMES.get(d.type, d.type)})" for d in descriptors]

    def get(self, name: str) -> str:
        """The ``ros2 param get`` line, or :data:`NOT_DECLARED` (rclpy answers no value)."""
        values = self._call(GetParameters, "get_parameters",
                            GetParameters.Request(names=[name])).values
        return get_value_line(values[0]) if values else NOT_DECLARED

    def set(self, name: str, text: str) -> tuple[bool, str]:
        request = SetParameters.Request(parameters=[
            ParameterMsg(name=name, value=get_parameter_value(string_value=text))])
        (result,) = self._call(SetParameters, "set_parameters", request).results
        return result.successful, set_result_line(result.successful, result.reason)

    def pause(self, on: bool) -> tuple[bool, str]:
        response = self._call(SetBool, "pause", SetBool.Request(data=on))
        return response.success, response.message

    def trigger(self, command: str) -> tuple[bool, str]:
        response = self._call(Trigger, TRIGGERS[command], Trigger.Request())
        return response.success, response.message

    def light(self, vector: tuple[float, float, float]) -> str:
        """Publish one ``light_direction`` (empty frame = the node's ``frame_id``), delivered."""
        topic = self.target.rsplit("/", 1)[0] + "/light_direction"
        publisher = self.create_publisher(Vector3Stamped, topic, 10)
        try:
            deadline = self.get_clock().now().nanoseconds + int(self.timeout * 1e9)
            while publisher.get_subscription_count() == 0:
                if self.get_clock().now().nanoseconds > deadline:
                    raise CtlError(f"nobody subscribes to {topic} within {self.timeout:g} s "
                                   "(is the node running, in this ROS_DOMAIN_ID?)")
                rclpy.spin_once(self, timeout_sec=0.05)
            msg = Vector3Stamped()
            msg.vector.x, msg.vector.y, msg.vector.z = vector
            publisher.publish(msg)
            if not publisher.wait_for_all_acked(Duration(seconds=self.timeout)):
                raise CtlError(f"{topic}: the node did not acknowledge the message within "
                               f"{self.timeout:g} s")
        finally:
            self.destroy_publisher(publisher)
        return topic


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shoot_ctl", description=__doc__.splitlines()[0].replace("``", ""),
        epilog="ROS arguments go after --ros-args as usual (e.g. -r __ns:=/lab1 sets the "
               "namespace too).")
    parser.add_argument("--node", default="shoot",
                        help="node name, relative to the namespace or absolute (default: shoot)")
    parser.add_argument("--namespace", "-n", default=None,
                        help="namespace of the node (default: this tool's, i.e. / or __ns)")
    parser.add_argument("--timeout", type=float, default=10.0,
                        help="seconds to wait for the node and for each answer (default: 10)")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    listing = commands.add_parser("list", help="parameter names (ros2 param list)")
    listing.add_argument("--param-type", action="store_true", help="also print each type")
    commands.add_parser("get", help="a parameter's value (ros2 param get)").add_argument("name")
    setting = commands.add_parser("set", help="set a parameter (ros2 param set)")
    setting.add_argument("name")
    setting.add_argument("value", help="YAML value, as ros2 param set takes it")
    commands.add_parser("pause", help="stop the ticks (~/pause true)")
    commands.add_parser("resume", help="resume the ticks (~/pause false)")
    commands.add_parser("step", help="one tick while paused (~/step)")
    commands.add_parser("reset", help="back to t = 0 (~/reset)")
    commands.add_parser("save", help="write state_file (~/save_state)")
    commands.add_parser("load", help="continue from state_file (~/load_state)")
    light = commands.add_parser("light", help="direction toward a far light, in frame_id")
    for axis in "xyz":
        light.add_argument(axis, type=float)
    commands.add_parser("dark", help="darkness (a zero light_direction)")
    return parser


def _run(ctl: ShootCtl, options) -> int:
    command = options.command
    if command == "list":
        print("\n".join(ctl.list(options.param_type)))
        return 0
    if command == "get":
        line = ctl.get(options.name)
        missing = line == NOT_DECLARED
        print(line, file=sys.stderr if missing else sys.stdout)
        return 1 if missing else 0
    if command == "set":
        ok, line = ctl.set(options.name, options.value)
    elif command in ("pause", "resume"):
        ok, line = ctl.pause(command == "pause")
    elif command in TRIGGERS:
        ok, line = ctl.trigger(command)
    elif command == "light":
        vector = (options.x, options.y, options.z)
        try:
            if normalize_direction(vector) is None:
                raise LightRejected("light direction must not be zero (use `shoot_ctl dark`)")
        except LightRejected as exc:
            print(f"shoot_ctl: {exc}", file=sys.stderr)
            return 2
        ok, line = True, f"light toward ({', '.join(f'{v:g}' for v in vector)}) published on " \
                         f"{ctl.light(vector)}"
    else:  # dark
        ok, line = True, f"darkness published on {ctl.light((0.0, 0.0, 0.0))}"
    print(line, file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1


def main(args: list[str] | None = None) -> int:
    """Entry point of ``shoot_ctl``: one command, then exit (0 done, 1 refused or unreachable)."""
    argv = sys.argv if args is None else args
    options = _parser().parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    code = 1
    with ros_session(argv) as session:
        ctl = session.node = ShootCtl("/", options.timeout)
        namespace = ctl.get_namespace() if options.namespace is None else options.namespace
        ctl.target = target_name(options.node, "/" + namespace.strip("/"))
        try:
            code = _run(ctl, options)
        except CtlError as exc:
            print(f"shoot_ctl: {exc}", file=sys.stderr)
            code = 1
    return code


if __name__ == "__main__":
    sys.exit(main())
