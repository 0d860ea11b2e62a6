"""The node's six standard parameter services, with ``set_parameters`` all or nothing.

rclpy's own ``ParameterService`` applies a ``set_parameters`` request one parameter at a time,
so two parameters tied by a rule (``youngs_modulus_mature >= youngs_modulus``) sent together are
judged each against the other's old value: one refused, the other applied. Here a request is
validated as a whole by the node's ``check`` (with the table's reasons), then applied with the
public ``Node.set_parameters_atomically``: every parameter of it is applied, or none.

Same service names, types and QoS as rclpy's (``ros2 param`` cannot tell the difference); built
only on the public ``Node`` API, so a changed rclpy cannot break it silently.
"""

from __future__ import annotations

from typing import Callable, Sequence

from rcl_interfaces.msg import ListParametersResult, SetParametersResult
from rcl_interfaces.srv import DescribeParameters, GetParameters, GetParameterTypes, \
    ListParameters, SetParameters, SetParametersAtomically
from rclpy.exceptions import ParameterNotDeclaredException, ParameterUninitializedException
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_parameters

#: ``check(parameters)`` → ``None`` if the request may be applied, else ``(name, reason)`` of
#: the first parameter refused.
Check = Callable[[Sequence[Parameter]], "tuple[str, str] | None"]


class AtomicParameterServices:
    """Create ``<node>/describe_parameters`` … ``<node>/set_parameters_atomically``."""

    def __init__(self, node, check: Check):
        self._node = node
        self._check = check
        name = node.get_name()
        for srv_type, suffix, callback in [
                (DescribeParameters, "describe_parameters", self._describe),
                (GetParameters, "get_parameters", self._get),
                (GetParameterTypes, "get_parameter_types", self._get_types),
                (ListParameters, "list_parameters", self._list),
                (SetParameters, "set_parameters", self._set),
                (SetParametersAtomically, "set_parameters_atomically", self._set_atomically)]:
            node.create_service(srv_type, f"{name}/{suffix}", callback,
                                qos_profile=qos_profile_parameters)

    # the read-only services: what rclpy's ParameterService answers, including its empty answer
    # when one name is unknown
    def _describe(self, request, response):
        try:
            response.descriptors = [self._node.describe_parameter(n) for n in request.names]
        except ParameterNotDeclaredException:
            response.descriptors = []
        return response

    def _get(self, request, response):
        try:
            response.values = [self._node.get_parameter(n).get_parameter_value()
                               for n in request.names]
        except (ParameterNotDeclaredException, ParameterUninitializedException):
            response.values = []
        return response

    def _get_types(self, request, response):
        try:
            response.types = [self._node.get_parameter_type(n) for n in request.names]
        except ParameterNotDeclaredException:
            response.types = []
        return response

    def _list(self, request, response):
        try:
            response.result = self._node.list_parameters(list(request.prefixes), request.depth)
        except (TypeError, ValueError):
            response.result = ListParametersResult()
        return response

    # the setters
    def apply(self, parameters: list[Parameter]) -> tuple[SetParametersResult, str | None]:
        """Check the whole request, then set it atomically: the one result for all of it, and
        the name of the parameter that was refused (``None`` if none or not known)."""
        if not parameters:
            return SetParametersResult(successful=True), None
        try:
            refused = self._check(parameters)
            if refused is not None:
                return SetParametersResult(successful=False, reason=refused[1]), refused[0]
            return self._node.set_parameters_atomically(parameters), None
        except ParameterNotDeclaredException as exc:
            return SetParametersResult(successful=False, reason=str(exc)), None
        except Exception as exc:  # a bad request must never take the node down
            return SetParametersResult(successful=False,
                                       reason=f"{type(exc).__name__}: {exc}"), None

    @staticmethod
    def _parameters(messages) -> list[Parameter]:
        return [Parameter.from_parameter_msg(p) for p in messages]

    def _set(self, request, response):
        try:
            parameters = self._parameters(request.parameters)
        except Exception as exc:
            result = SetParametersResult(successful=False, reason=f"malformed request: {exc}")
            response.results = [result] * len(request.parameters)
            return response
        result, refused = self.apply(parameters)
        if result.successful or len(parameters) == 1:
            response.results = [result] * len(parameters)
            return response
        response.results = [
            result if p.name == refused else SetParametersResult(successful=False, reason=(
                f"parameter '{p.name}' not applied: a request is all or nothing, and "
                f"{result.reason}")) for p in parameters]
        return response

    def _set_atomically(self, request, response):
        try:
            parameters = self._parameters(request.parameters)
        except Exception as exc:
            response.result = SetParametersResult(successful=False,
                                                  reason=f"malformed request: {exc}")
            return response
        response.result = self.apply(parameters)[0]
        return response


__all__ = ["AtomicParameterServices"]
