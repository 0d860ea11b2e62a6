"""The live shoot node: a :class:`morphorod_core.shoot.Shoot` advanced in plant time, live.

Run it with ``ros2 run morphorod_ros shoot_node`` (after ``colcon build``), ``shoot_node`` from a
virtual environment with the package installed, or ``python -m morphorod_ros.shoot_node``; add
``--ros-args --params-file config/shoot.yaml`` for the default configuration. The interface is
described in docs/ros_interface.md:

* publishers ``centerline`` (PoseArray), ``tip`` (PointStamped), ``centerline_marker`` (Marker,
  transient local), ``diagnostics`` (1 Hz) and optionally ``/clock``; every message of one tick is
  stamped with the plant time;
* subscribers ``light_direction`` (Vector3Stamped; zero = darkness) and ``light_position``
  (PointStamped: the movable lamp), the LED array as parameters ``leds.*``; publisher
  ``lamps_marker`` (Marker, transient local);
* services ``~/reset``, ``~/pause``, ``~/step``, ``~/save_state``, ``~/load_state``;
* every parameter of the core table plus the node's own (``morphorod_ros.node_parameters``).

The physics runs in a worker thread (:mod:`morphorod_ros.sim_loop`); the callbacks here only
exchange state with it, so services, parameters and signals answer within a second whatever the
solver is doing.
"""

from __future__ import annotations

if __name__ == "__main__":  # python -m: record stop signals before the slow imports (_entry.py)
    from morphorod_ros._signals import defer_stop_signals
    defer_stop_signals()

import copy
import inspect
import logging
import math
import os
import sys
import threading
import time
from typing import Any, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseArray, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from morphorod_core import SolverError, StateFileError
from morphorod_core.parameters import ShootParams, excerpt
from morphorod_core.shoot import Shoot
from morphorod_core.biology.phototropism import normalize_light
from morphorod_core.state_file import save_atomically

from . import ros_args
from . import ros_conversions as conv
from ._signals import RosArgumentsError, exit_with_parent, ros_session, stop_requested
from .foxglove import FoxgloveError, FoxgloveSink, layout_note
from .parameter_services import AtomicParameterServices
from .node_parameters import CORE_SPECS, LED_PARAMETERS, NODE_SPECS, all_specs, find_spec, \
    initial_values, led_array, oversize, validate_value
from .sim_loop import SimulationLoop, tick_plan

#: Parameters rclpy itself declares or that apply to every node of a params file (``/**``).
_FOREIGN_PARAMETERS = ("use_sim_time", "start_type_description_service")

#: While paused the last state is published again at this period (s), so that a late subscriber
#: with volatile QoS (RViz's default) still sees the shoot and /clock keeps ticking.
PAUSED_REPUBLISH_PERIOD = 1.0

MARKER_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


class ConfigError(ValueError):
    """The start-up parameters are invalid; the message lists every problem."""


class _CoreLog(logging.Handler):
    """morphorod_core's log records (the kernels' first-start compile) on the node's logger."""

    def __init__(self, logger: Any):
        super().__init__(logging.INFO)
        self._logger = logger
        core = logging.getLogger("morphorod_core")
        if core.level == logging.NOTSET:
            core.setLevel(logging.INFO)
        core.addHandler(self)

    def emit(self, record: logging.LogRecord) -> None:
        level = "error" if record.levelno >= logging.ERROR else \
            "warning" if record.levelno >= logging.WARNING else "info"
        getattr(self._logger, level)(record.getMessage())

    def close(self) -> None:
        logging.getLogger("morphorod_core").removeHandler(self)
        super().close()


#: How long a service or parameter callback waits for the physics worker before it answers
#: that the request will be applied after the step in progress (s).
REPLY_WAIT = 0.5
#: Light log: a direction change is logged at most once per this many seconds (s).
LIGHT_LOG_PERIOD = 5.0


class ShootNode(Node):
    """The ``shoot`` node. Raises :class:`ConfigError` if its start-up parameters are invalid."""

    def __init__(self, node_name: str = "shoot", *, ros_argv: Sequence[str] | None = None,
                 **node_kwargs: Any):
        """``ros_argv``: the process's command line (``main`` passes ``sys.argv``), read for
        the params files and ``-p`` given to every node; ``node_kwargs`` go to ``Node``."""
        services = node_kwargs.pop("start_parameter_services", True)
        node_kwargs["automatically_declare_parameters_from_overrides"] = True
        super().__init__(node_name, start_parameter_services=False, **node_kwargs)
        self._closed = False
        self._core_log = _CoreLog(self.get_logger())
        use_global = node_kwargs.get("use_global_arguments", True)
        try:
            values = self._declare_parameters(
                ros_argv if use_global and ros_argv is not None else [],
                node_kwargs.get("cli_args"), node_kwargs.get("parameter_overrides") or [])
            try:
                params = ShootParams({name: values[name] for name in CORE_SPECS})
                tick_plan(values["time_scale"], values["rate"], params["time_step"])
                leds = led_array(values)
                shoot = Shoot(params, n_elements=values["n_elements"])
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
            except SolverError as exc:
                raise ConfigError(f"no initial equilibrium with these parameters: {exc}") from None
        except ConfigError:
            self.destroy_node()
            raise
        self._frame_id = values["frame_id"]
        self._state_file = values["state_file"]
        self._params = shoot.params  # the last accepted parameters (the worker may lag behind)
        self._node_values = {"rate": values["rate"], "time_scale": values["time_scale"]}
        self._adopting = False  # set_parameters from ~/load_state: values already in the shoot
        self._loading: str | None = None  # the state file ~/load_state is reading
        self._light_rejections = 0  # light_direction refused
        self._light_messages = 0  # light_direction received
        self._lamp_rejections = 0  # light_position refused
        self._lamp_messages = 0  # light_position received
        self._leds = leds  # (positions, intensities, on) of the LED array parameters
        self._led_values = {name: values[name] for name in (*LED_PARAMETERS, "lamp.intensity")}
        self._lamp: np.ndarray | None = None  # the movable lamp (light_position), off until set
        shoot.set_lights(*self._lights())
        self._light_logged: tuple[float, Any] | None = None  # (wall time, direction) last logged
        self._io_lock = threading.Lock()  # publishers vs destroy_node
        self._foxglove = self._start_foxglove(values)  # ConfigError if it cannot start

        self._pub_centerline = self.create_publisher(PoseArray, "centerline", 5)
        self._pub_tip = self.create_publisher(PointStamped, "tip", 10)
        self._pub_marker = self.create_publisher(Marker, "centerline_marker", MARKER_QOS)
        self._pub_lamps = self.create_publisher(Marker, "lamps_marker", MARKER_QOS)
        # absolute, where diagnostic_aggregator and rqt_robot_monitor listen
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._pub_clock = (self.create_publisher(ClockMsg, "/clock", 10)
                           if values["publish_clock"] else None)
        self._tf = self._start_tf(values["tf_nodes"])
        self.create_subscription(Vector3Stamped, "light_direction",
                                 self._contained(self._on_light), 10)
        self.create_subscription(PointStamped, "light_position",
                                 self._contained(self._on_light_position), 10)
        for srv_type, name, callback in [(Trigger, "reset", self._srv_reset),
                                         (SetBool, "pause", self._srv_pause),
                                         (Trigger, "step", self._srv_step),
                                         (Trigger, "save_state", self._srv_save),
                                         (Trigger, "load_state", self._srv_load)]:
            # ~/load_state awaits its worker: in a group of its own, or it would hold the
            # default (mutually exclusive) group, and every other callback, while it waits
            group = ReentrantCallbackGroup() if name == "load_state" else None
            self.create_service(srv_type, f"~/{name}", self._contained(callback, service=True),
                                callback_group=group)

        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if services:
            AtomicParameterServices(
                self, self._check_request, screen=self._screen,
                unchanged=self._unchanged_read_only,
                check_value=lambda p: self._check_request([p], rules=False))

        self._loop = SimulationLoop(shoot, values["rate"], values["time_scale"],
                                    self._publish_state, self.get_logger())
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._contained(self._publish_diagnostics), clock=self._steady)
        self.create_timer(PAUSED_REPUBLISH_PERIOD, self._contained(self._republish_paused),
                          clock=self._steady)
        self._publish_state(self._loop.stable)
        duration, n_sub, sub = tick_plan(values["time_scale"], values["rate"],
                                         shoot.params["time_step"])
        self.get_logger().info(
            f"shoot of {shoot.length * 100:.2f} cm, {shoot.n_elements} elements; "
            f"{values['rate']:g} Hz x {duration:g} s plant time per tick ({n_sub} sub-step(s) "
            f"of {sub:g} s, {values['time_scale']:g}x real time), frame '{self._frame_id}'"
            + (", publishing /clock" if self._pub_clock else ""))
        self._loop.start()

    def _contained(self, callback, service: bool = False):
        """``callback`` for the executor: an exception is logged (and a service answers
        ``success: false`` with it) instead of ending ``spin`` and so the node."""
        name = callback.__name__.lstrip("_")

        def failed(exc, args):
            text = f"{name} failed: {type(exc).__name__}: {exc}"
            self.get_logger().error(text, throttle_duration_sec=5.0)
            if not service:
                return None
            response = args[1]
            response.success = False
            response.message = text
            return response

        if inspect.iscoroutinefunction(callback):  # awaits work done off the executor
            async def contained_async(*args):
                try:
                    return await callback(*args)
                except Exception as exc:
                    return failed(exc, args)

            return contained_async

        def contained(*args):
            try:
                return callback(*args)
            except Exception as exc:
                return failed(exc, args)

        return contained

    def destroy_node(self) -> None:
        """Stop the physics worker (it may still finish a long solve: it is a daemon thread,
        and publishes nothing once the node is closed), then destroy the node; idempotent."""
        with getattr(self, "_io_lock", threading.Lock()):
            if self._closed:
                return
            self._closed = True
        loop = getattr(self, "_loop", None)
        if loop is not None:
            loop.stop(timeout=0.5)
        sink = getattr(self, "_foxglove", None)
        if sink is not None:  # nothing publishes to it any more: _closed is set
            sink.close()
        if getattr(self, "_core_log", None) is not None:
            self._core_log.close()
        super().destroy_node()

    def _start_foxglove(self, values: dict[str, Any]) -> FoxgloveSink | None:
        """The Foxglove server if ``foxglove_port`` is set; ConfigError if it cannot start."""
        if not values["foxglove_port"]:
            return None
        try:
            sink = FoxgloveSink(values["foxglove_port"], values["foxglove_host"],
                                self.get_namespace(), name=self.get_fully_qualified_name(),
                                logger=self.get_logger(),
                                next_free=values["foxglove_next_free_port"])
        except FoxgloveError as exc:
            self.destroy_node()
            raise ConfigError(str(exc)) from None
        if sink.port != values["foxglove_port"]:
            self.get_logger().warning(
                f"Foxglove: port {values['foxglove_port']} is taken (another node or user); "
                f"serving on port {sink.port} instead (-p foxglove_port:=N to choose one)")
        self.get_logger().info(
            f"Foxglove: connect to {sink.url} (Open connection > Foxglove WebSocket), layout "
            f"{layout_note(self.get_namespace())}; channels {', '.join(sink.topics)}")
        return sink

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self, ros_argv: Sequence[str], cli_args: Sequence[str] | None,
                            overrides: Sequence[Parameter]) -> dict[str, Any]:
        """Declare every node and core parameter; return their validated start-up values.

        The values given are, in order: what rcl parsed (declared automatically from the
        overrides, read through the public API), the ROS arguments read again here in
        command-line order (``ros_args``: rcl drops a later value of another type), then the
        constructor's ``parameter_overrides``; the last valid one wins. Every value is checked
        (an integer for a double is accepted), the preset is applied under them, and all
        problems are collected into one :class:`ConfigError`.
        """
        given: list[ros_args.Given] = []
        for name in self.list_parameters([], 0).names:
            if find_spec(name) is not None:
                param = self.get_parameter(name)
                given.append(ros_args.Given(name, param.type_.value, param.value,
                                            "ROS arguments", explicit=False))
                self.undeclare_parameter(name)
            elif name not in _FOREIGN_PARAMETERS and not name.startswith("qos_overrides."):
                self._warn_unknown(name)
                self.undeclare_parameter(name)
        fqn = self.get_fully_qualified_name()
        local = list(cli_args or [])
        if local and "--ros-args" not in local:
            local = ["--ros-args", *local]
        try:
            given += ros_args.given_values(list(ros_argv), fqn) + ros_args.given_values(local, fqn)
        except ros_args.ArgsError as exc:
            raise ConfigError(str(exc)) from None
        given += [ros_args.Given(p.name, p.type_.value, p.value, "parameter_overrides", True)
                  for p in overrides]
        errors = []
        final: dict[str, Any] = {}
        explicit: dict[str, bool] = {}
        for item in given:
            spec = find_spec(item.name)
            if spec is None:
                continue
            try:
                value = validate_value(spec, conv.ros_value_to_core(spec, item.ros_type,
                                                                    item.value))
            except ValueError as exc:
                _add_error(errors, str(exc), item.source)
                continue
            final[spec.name] = value
            explicit[spec.name] = item.explicit
        node_values = {s.name: final.get(s.name, s.default) for s in NODE_SPECS.values()}
        try:
            core_values = initial_values(node_values["preset"], final,
                                         explicit=[n for n, e in explicit.items() if e])
        except ValueError as exc:
            errors.append(str(exc))
            core_values = {s.name: s.default for s in CORE_SPECS.values()}
        if errors:
            raise ConfigError("invalid parameters: " + "; ".join(errors))
        values = {**node_values, **core_values}
        for spec in all_specs():
            self.declare_parameter(spec.name, conv.to_ros_value(spec, values[spec.name]),
                                   conv.spec_to_descriptor(spec), ignore_override=True)
        return values

    def _warn_unknown(self, name: str) -> None:
        import difflib
        close = difflib.get_close_matches(name, [s.name for s in all_specs()], n=2)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        self.get_logger().warn(f"ignoring unknown parameter '{name}'{hint}")

    def _coerce_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        """Pre-set callback: ``2`` for a double, ``"1e-3"`` (``ros2 param set`` guesses a string)
        for a double and ``[0, 1, 0]`` for a double[] become the declared type."""
        out = []
        for param in parameters:
            spec = find_spec(param.name)
            if spec is not None and oversize(spec, param.value) is None:
                ros_type, value = conv.coerce_ros_value(spec, param.type_.value, param.value)
                if ros_type != param.type_.value:
                    param = Parameter(param.name, Parameter.Type(ros_type), value)
            out.append(param)
        return out

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a parameter change completely, then hand it to the physics worker (effective
        from the next step).

        A request through the parameter services was already judged as a whole by
        :meth:`_check_request` (and the descriptors by rclpy); this also guards a programmatic
        ``set_parameters``. A bad value is refused with the reason; nothing changes then.
        """
        core_changes: dict[str, Any] = {}
        node_changes: dict[str, Any] = {}
        for param in parameters:
            spec = find_spec(param.name)
            if spec is None:
                continue
            too_large = oversize(spec, param.value)
            if too_large is not None:
                return SetParametersResult(successful=False, reason=too_large)
            try:
                value = validate_value(spec, conv.ros_value_to_core(spec, param.type_.value,
                                                                    param.value))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            (core_changes if spec.name in CORE_SPECS else node_changes)[spec.name] = value
        if not (core_changes or node_changes):
            return SetParametersResult(successful=True)
        led_values = {**self._led_values,
                      **{k: v for k, v in node_changes.items() if k in self._led_values}}
        try:
            leds = led_array(led_values) if led_values != self._led_values else self._leds
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        try:
            params = self._params.replace(**core_changes)  # whole-table rules, nothing applied
            rates = {**self._node_values,
                     **{k: v for k, v in node_changes.items() if k in ("rate", "time_scale")}}
            tick_plan(rates["time_scale"], rates["rate"], params["time_step"])
        except ValueError as exc:
            named = [n for n in ("rate", "time_scale", "time_step")
                     if n in core_changes or n in node_changes]
            prefix = f"parameter '{named[0]}': " if named and "parameter '" not in str(exc) else ""
            return SetParametersResult(successful=False, reason=prefix + str(exc))
        if self._adopting:  # ~/load_state: the loaded shoot has these values already
            self._params = params
            return SetParametersResult(successful=True)

        lights = self._lights(leds, led_values["lamp.intensity"])

        def apply(loop: SimulationLoop) -> None:
            if core_changes:
                loop.shoot.update_params(**core_changes)
            if led_values != self._led_values:
                loop.shoot.set_lights(*lights)
            if (loop.rate, loop.time_scale) != (rates["rate"], rates["time_scale"]):
                loop.rate, loop.time_scale = rates["rate"], rates["time_scale"]
                loop.restart_window()
            loop.changed()

        command = self._loop.call(apply, REPLY_WAIT)
        if command.error is not None:
            return SetParametersResult(successful=False, reason=str(command.error))
        self._params = params
        self._node_values = rates
        self._leds, self._led_values = leds, led_values
        if "frame_id" in node_changes:
            self._frame_id = node_changes["frame_id"]
        if "state_file" in node_changes:
            self._state_file = node_changes["state_file"]
        changes = ", ".join(f"{k}={v!r}" for k, v in {**node_changes, **core_changes}.items())
        later = "" if command.done.is_set() else " (applied after the step in progress)"
        self.get_logger().info(f"parameters changed at t = {self._loop.stable.t:g} s: "
                               f"{changes}{later}")
        return SetParametersResult(successful=True)

    def _screen(self, name: str, value: Any) -> str | None:
        """The refusal of a value too large for the parameter ``name`` (before anything else)."""
        spec = find_spec(name)
        if spec is None:
            if len(name) > 256:
                return f"parameter name of {len(name)} characters is not declared by this node"
            return None
        return oversize(spec, value)

    def _unchanged_read_only(self, param: Parameter) -> bool:
        """A read-only parameter sent with its current value (``ros2 param load`` of a dump)."""
        name = param.name
        if not self.has_parameter(name) or not self.describe_parameter(name).read_only:
            return False
        current = self.get_parameter(name)
        spec = find_spec(name)
        if spec is None:
            return param.type_ == current.type_ and param.value == current.value
        if oversize(spec, param.value) is not None:
            return False
        try:
            return (conv.ros_value_to_core(spec, param.type_.value, param.value)
                    == conv.ros_value_to_core(spec, current.type_.value, current.value))
        except ValueError:
            return False

    def _check_request(self, parameters: list[Parameter],
                       rules: bool = True) -> tuple[str, str] | None:
        """A whole ``set_parameters`` request judged with the table's reasons, before rclpy's own
        descriptor checks (whose messages are generic): ``(name, reason)`` of the first refusal.
        ``rules=False``: each value alone, without the rules between parameters."""
        core_changes: dict[str, Any] = {}
        rates = dict(self._node_values)
        led_values = dict(self._led_values)
        names = []
        for param in parameters:
            name = param.name
            spec = find_spec(name)
            if spec is None:
                if self.has_parameter(name):  # use_sim_time & co: rclpy judges the value
                    want = self.get_parameter(name).type_
                    if param.type_ != want and not self.describe_parameter(name).dynamic_typing:
                        return name, (f"Wrong parameter type: parameter '{name}': expected "
                                      f"{conv.ROS_TYPE_NAMES.get(want.value, want.name)}, got "
                                      f"{conv.ROS_TYPE_NAMES.get(param.type_.value, '?')} "
                                      f"{excerpt(param.value)}")
                    continue
                import difflib
                close = difflib.get_close_matches(name, [s.name for s in all_specs()], n=2)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                return name, (f"parameter '{excerpt(name)}' is not declared by this "
                              f"node{hint}")
            names.append(name)
            too_large = oversize(spec, param.value)
            if too_large is not None:
                return name, too_large
            if not spec.runtime:
                return name, (f"Trying to set a read-only parameter: {name} fixes the initial "
                              f"configuration; restart the node with it (-p {name}:=... or a "
                              "params file)")
            ros_type, value = conv.coerce_ros_value(spec, param.type_.value, param.value)
            if ros_type != conv.ROS_TYPES[spec.kind]:
                try:
                    conv.ros_value_to_core(spec, param.type_.value, param.value)
                except ValueError as exc:
                    return name, f"Wrong parameter type: {exc}"
            try:
                value = validate_value(spec, conv.ros_value_to_core(spec, ros_type, value))
            except ValueError as exc:
                return name, str(exc)
            if name in CORE_SPECS:
                core_changes[name] = value
            elif name in rates:
                rates[name] = value
            elif name in led_values:
                led_values[name] = value
        if not rules:
            return None
        try:
            params = self._params.replace(**core_changes)
        except ValueError as exc:
            reason = str(exc)
            named = next((n for n in names if f"'{n}'" in reason), None)
            if named is not None:
                return named, reason
            name = next(n for n in names if n in core_changes)  # a rule naming the other one
            return name, (f"parameter '{name}' = {core_changes[name]!r} breaks a rule of the "
                          f"table: {reason}")
        try:
            tick_plan(rates["time_scale"], rates["rate"], params["time_step"])
        except ValueError as exc:
            name = next(n for n in ("rate", "time_scale", "time_step") if n in names)
            return name, f"parameter '{name}': {exc}"
        if led_values != self._led_values:
            try:
                led_array(led_values)
            except ValueError as exc:
                name = next((n for n in LED_PARAMETERS if f"'{n}'" in str(exc)),
                            next(n for n in names if n in led_values))
                return name, str(exc)
        return None

    # ------------------------------------------------------------------ simulation
    @property
    def shoot(self) -> Shoot:
        """The simulated shoot, owned by the physics worker: read it, never step or change it."""
        return self._loop.shoot

    @property
    def paused(self) -> bool:
        return self._loop.paused

    @property
    def loop(self) -> SimulationLoop:
        return self._loop

    def _busy_text(self) -> str:
        since = self._loop.busy_since
        running = "" if since is None else f" (running for {time.monotonic() - since:.1f} s)"
        return f"after the step in progress{running}"

    def _publish_state(self, shoot: Shoot, again: bool = False) -> None:
        """Publish /clock, centerline, tip and marker (and the Foxglove scene), all stamped with
        the shoot's plant time.

        Called by the physics worker with a copy that nobody mutates; nothing once closed.
        ``again``: a republication of the paused state, dropped if a newer state went out."""
        stamp = conv.plant_time_to_msg(shoot.t)
        frame = self._frame_id
        positions = shoot.positions
        # the two large messages go out serialized (built with numpy: ros_conversions)
        messages = [(self._pub_centerline, conv.pose_array_cdr(positions, shoot.quaternions, frame,
                                                           stamp)),
                    (self._pub_tip, conv.point_stamped(positions[-1], frame, stamp)),
                    (self._pub_marker, conv.centerline_marker_cdr(
                        positions, frame, stamp, width=2.0 * shoot.params["radius"]))]
        lamps = shoot.lamps
        lit = lamps["on"] & (lamps["intensities"] > 0.0)
        messages.append((self._pub_lamps, conv.lamps_marker(lamps["positions"], lit, frame, stamp)))
        if self._pub_clock is not None:
            messages.insert(0, (self._pub_clock, ClockMsg(clock=stamp)))
        if self._tf is not None:
            tf_type, tf_pub, prefix, nodes = self._tf
            messages.append((tf_pub, tf_type(transforms=conv.frame_transforms(
                positions, shoot.quaternions, frame, stamp, prefix, nodes))))
        with self._io_lock:
            if self._closed or not self.context.ok():  # a signal shut rclpy down
                return
            if again and shoot is not self._loop.stable:
                return
            try:
                for publisher, msg in messages:
                    publisher.publish(msg)
            except Exception:
                if not self.context.ok():  # a signal shut rclpy down since the check: stopping
                    return
                raise
            if self._foxglove is not None:
                self._foxglove.publish_state(shoot.t, positions, shoot.quaternions,
                                             shoot.curvature, 2.0 * shoot.params["radius"],
                                             shoot.light, frame,
                                             lamps=(lamps["positions"], lit))

    #: QoS of /tf as tf2_ros's TransformBroadcaster offers it (DynamicBroadcasterQoS).
    TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

    def _tf_publisher(self, msg_type):
        """The /tf publisher (absolute, where tf2 listens)."""
        return self.create_publisher(msg_type, "/tf", self.TF_QOS)

    def _start_tf(self, nodes: bool) -> tuple | None:
        """``(TFMessage, publisher, prefix, nodes)`` for the shoot's frames on /tf when tf2_msgs
        is importable (every ROS install has it; the pip-only setup has no wheel), else None."""
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self.get_logger().info("no tf2_msgs here: the shoot's frames are not published on /tf"
                                   " (a ROS install has it)")
            return None
        prefix = conv.tf_prefix(self.get_namespace())
        self.get_logger().info(
            f"/tf: {prefix}{conv.BASE_FRAME} and {prefix}{conv.TIP_FRAME}"
            + (f" and {prefix}{conv.NODE_FRAME.format('<i>')}" if nodes else "")
            + f" in '{self._frame_id}'")
        return TFMessage, self._tf_publisher(TFMessage), prefix, nodes

    def _republish_paused(self) -> None:
        """While paused (or stopped by a failure), publish the frozen state again."""
        if self._loop.paused:
            self._publish_state(self._loop.stable, again=True)

    def _log_time_jump(self, before: float, after: float, why: str) -> None:
        """Say that plant time (the stamps and /clock) jumped, as reset and load make it."""
        if after != before:
            self.get_logger().info(
                f"plant time jumped {'back' if after < before else 'forward'} from t = "
                f"{before:g} s to t = {after:g} s ({why}): stamps"
                + (" and /clock" if self._pub_clock is not None else "") + " jump too")

    @property
    def light_messages(self) -> int:
        """``light_direction`` messages received (accepted or refused)."""
        return self._light_messages

    def _on_light(self, msg: Vector3Stamped) -> None:
        self._light_messages += 1
        try:
            direction = conv.light_from_msg(msg, self._frame_id)
            normalize_light(direction)  # the core's own check, before it reaches the worker
        except ValueError as exc:  # LightRejected, or the core refusing it
            self._light_rejections += 1
            self.get_logger().warn(f"light_direction refused, light unchanged: {exc}",
                                   throttle_duration_sec=5.0)
            return

        def apply(loop: SimulationLoop) -> None:
            loop.shoot.set_light(direction)
            loop.changed()

        self._loop.post(apply)
        self._log_light(direction)

    def _lights(self, leds=None, lamp_intensity=None) -> tuple:
        """``Shoot.set_lights`` arguments: the LED array, then the movable lamp if placed."""
        pos, inten, on = self._leds if leds is None else leds
        if lamp_intensity is None:
            lamp_intensity = self._led_values["lamp.intensity"]
        if self._lamp is None:
            return pos, inten, on
        return (np.vstack([pos, self._lamp]), np.append(inten, lamp_intensity),
                np.append(on, lamp_intensity > 0.0))

    def _on_light_position(self, msg: PointStamped) -> None:
        """The movable lamp moves to the message's point (it is lit from the first message)."""
        self._lamp_messages += 1
        try:
            position = conv.lamp_from_msg(msg, self._frame_id)
        except ValueError as exc:
            self._lamp_rejections += 1
            self.get_logger().warn(f"light_position refused, lamp unchanged: {exc}",
                                   throttle_duration_sec=5.0)
            return
        first = self._lamp is None
        self._lamp = position
        lights = self._lights()

        def apply(loop: SimulationLoop) -> None:
            loop.shoot.set_lights(*lights)
            loop.changed()

        self._loop.post(apply)
        if first:
            x, y, z = position.tolist()
            self.get_logger().info(f"movable lamp at ({x:.3f}, {y:.3f}, {z:.3f}) m from "
                                   f"t = {self._loop.stable.t:g} s")

    def _log_light(self, direction) -> None:
        """Log a change of light state: darkness <-> light at once, a new direction at most once
        per ``LIGHT_LOG_PERIOD`` (a burst of messages is not a burst of log lines)."""
        now = time.monotonic()
        last = self._light_logged
        if last is not None:
            then, before = last
            if (before is None) == (direction is None):
                if direction is None or now - then < LIGHT_LOG_PERIOD \
                        or float(before @ direction) > math.cos(math.radians(1.0)):
                    return
        self._light_logged = (now, direction)
        t = self._loop.stable.t
        if direction is None:
            self.get_logger().info(f"darkness from t = {t:g} s")
        else:
            x, y, z = direction.tolist()
            self.get_logger().info(f"light toward ({x:.3f}, {y:.3f}, {z:.3f}) from t = {t:g} s")

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        loop = self._loop
        shoot = loop.stable
        w = loop.window
        wall = time.perf_counter() - w.wall0
        cpu = time.process_time() - w.cpu0
        solve = shoot.last_solve
        ticks = max(w.ticks, 1)
        tick_rate, rtf, logged = loop.achieved_rates()
        time_scale = loop.time_scale
        figures = {
            "real_time_factor": rtf,
            "tick_rate": tick_rate,
            "step_wall_time": w.step_wall / max(w.steps, 1),
            "tick_compute_time": w.step_wall / ticks,
            "publish_wall_time": w.publish_wall / ticks,
            "publish_cpu_time": w.publish_cpu / ticks,
            "tick_latency_max": w.latency_max,
            "tip_jump_max": w.tip_jump_max,
            "snap_throughs": w.snap_throughs,
            "cpu_fraction": cpu / wall if wall > 0 else 0.0,
        }
        failure = loop.failure
        since = loop.busy_since
        if failure is not None:
            level, message = DiagnosticStatus.ERROR, failure.message
        elif loop.paused:
            level, message = DiagnosticStatus.OK, "paused"
        elif logged >= 3 and rtf < 0.9 * time_scale:
            level, message = DiagnosticStatus.WARN, (
                f"falling behind: {rtf:.4g}x real time of {time_scale:g}x requested")
        elif since is not None and time.monotonic() - since > 2.0:
            level, message = DiagnosticStatus.WARN, (
                f"a step has been running for {time.monotonic() - since:.1f} s")
        elif logged < 2:
            level, message = DiagnosticStatus.OK, "running (measuring the rate)"
        else:
            level, message = DiagnosticStatus.OK, f"running at {rtf:.4g}x real time"
        if failure is not None:  # the failed attempt, not the last good solve
            solver = {"solver_iterations": failure.iterations if failure.iterations is not None
                      else "n/a",
                      "solver_residual": float(failure.residual) if failure.residual is not None
                      else "n/a",
                      "solver_converged": False, "solver_wall_time": "n/a",
                      "solver_energy_minimum": False}
        else:
            solver = {"solver_iterations": solve.iterations,
                      "solver_residual": float(solve.residual),
                      "solver_converged": bool(solve.converged),
                      "solver_wall_time": float(solve.wall_time),
                      "solver_energy_minimum": bool(solve.energy_minimum)}
        light = shoot.light
        values = {
            "plant_time": shoot.t,
            "plant_time_hours": shoot.t / 3600.0,
            "length": shoot.length,
            "n_elements": shoot.n_elements,
            "time_scale": time_scale,
            "rate": loop.rate,
            **figures,
            **solver,
            "step_in_progress": 0.0 if since is None else time.monotonic() - since,
            "paused": loop.paused,
            "error": "" if failure is None else failure.message,
            "light": "dark" if light is None else " ".join(f"{v:.4g}" for v in light),
            "light_rejections": self._light_rejections,
            "light_messages": self._light_messages,
            "light_position_rejections": self._lamp_rejections,
            "light_position_messages": self._lamp_messages,
        }
        self._pub_diagnostics.publish(conv.diagnostic_array(
            conv.plant_time_to_msg(shoot.t), self.get_fully_qualified_name(), "morphorod",
            level, message, values))
        if self._foxglove is not None:
            self._foxglove.publish_diagnostics(shoot.t, level, message, values)
        loop.restart_window(rates=False)

    def achieved_rates(self) -> tuple[float, float, int]:
        """Tick rate (Hz) and real-time factor over the last ``RATE_SPAN`` s, and tick count."""
        return self._loop.achieved_rates()

    # ------------------------------------------------------------------ services
    def _refuse(self, response, message: str):
        """A failed service call: ``success`` false, the reason in the reply and in the log (one
        call site with one severity, as rclpy requires)."""
        response.success = False
        response.message = message
        self.get_logger().error(message)
        return response

    def _srv_reset(self, request, response):
        def reset(loop: SimulationLoop) -> float:
            new = copy.deepcopy(loop.shoot)  # a failed initial solve leaves the old one intact
            new.reset()
            before = loop.stable.t  # the last published plant time
            loop.replace_shoot(new)
            self._log_time_jump(before, new.t, "reset")
            return new.length

        command = self._loop.call(reset, REPLY_WAIT)
        if not command.done.is_set():
            response.success = True
            response.message = f"reset requested: applied {self._busy_text()}"
        elif command.error is not None:
            error = command.error
            return self._refuse(response, f"reset failed, state unchanged: "
                                          f"{type(error).__name__}: {error}")
        else:
            response.success = True
            response.message = (f"reset to t = 0 with the current parameters "
                                f"(length {command.value:g} m)")
        self.get_logger().info(response.message)
        return response

    def _srv_pause(self, request, response):
        on = bool(request.data)

        def pause(loop: SimulationLoop) -> str:
            retry = not on and loop.failure is not None
            loop.set_paused(on)
            t = loop.shoot.t
            if on:
                return f"paused at t = {t:g} s"
            return f"running from t = {t:g} s" + (
                " (retrying after the failure)" if retry else "")

        command = self._loop.call(pause, REPLY_WAIT)
        response.success = True
        if command.done.is_set():
            response.message = command.value
        else:
            response.message = (f"{'pause' if on else 'resume'} requested: applied "
                                f"{self._busy_text()}")
        self.get_logger().info(response.message)
        return response

    def _srv_step(self, request, response):
        deadline = time.monotonic() + REPLY_WAIT

        def step(loop: SimulationLoop):
            if not loop.paused:
                return None
            return loop.request_step()

        command = self._loop.call(step, REPLY_WAIT)
        if command.done.is_set() and command.value is None:
            response.success = False
            response.message = "not paused: call ~/pause with data: true first"
            return response
        if not command.done.is_set() or not command.value.wait(
                max(0.0, deadline - time.monotonic())):
            response.success = True
            response.message = f"step requested: it ends {self._busy_text()}"
            return response
        failure = self._loop.failure
        response.success = failure is None
        response.message = (f"t = {self._loop.stable.t:g} s" if failure is None
                            else failure.message)
        return response

    def _state_path(self) -> str:
        return os.path.abspath(os.path.expanduser(self._state_file))

    def _srv_save(self, request, response):
        path = self._state_path()
        shoot = self._loop.stable  # the last published state: consistent, never mutated
        try:
            save_atomically(shoot, path)
        except StateFileError as exc:  # names the path
            return self._refuse(response, f"cannot save state: {exc}")
        else:
            response.success = True
            response.message = f"saved t = {shoot.t:g} s to {path}"
            self.get_logger().info(response.message)
        return response

    def _off_executor(self, work) -> Future:
        """``work()`` in a daemon thread; the returned future (awaitable in a callback) holds
        ``(value, None)`` or ``(None, exception)`` and wakes the executor when it is set."""
        future = Future(executor=self.executor)
        future.add_done_callback(lambda _: None)  # run as a task on the executor: it wakes up

        def run():
            try:
                outcome = (work(), None)
            except Exception as exc:  # noqa: BLE001 - handed to the callback
                outcome = (None, exc)
            if not self._closed:
                future.set_result(outcome)

        threading.Thread(target=run, name="load_state", daemon=True).start()
        return future

    async def _srv_load(self, request, response):
        """Read and check the file in a worker thread (a slow or hostile file never holds the
        executor: parameters, services and signals keep answering), then adopt it here."""
        path = self._state_path()
        if self._loading is not None:
            return self._refuse(response, f"cannot load state from {path}: the load of "
                                          f"{self._loading} is still in progress")
        self._loading = path
        try:
            loaded, error = await self._off_executor(lambda: _read_checked(path))
        finally:
            self._loading = None
        if isinstance(error, StateFileError):  # it names the path
            return self._refuse(response, f"cannot load state: {error}")
        if error is not None:
            return self._refuse(response, f"cannot load state from {path}: {error}")
        current = self._params
        fixed = [f"{name}={loaded.params[name]!r} (node: {current[name]!r})"
                 for name, spec in CORE_SPECS.items()
                 if not spec.runtime and loaded.params[name] != current[name]]
        n_node = self.get_parameter("n_elements").value
        if loaded.initial_elements != n_node:  # ~/reset would start from the file's count
            fixed.append(f"n_elements={loaded.initial_elements} (node: {n_node})")
        if fixed:
            return self._refuse(response, f"{path} was saved with other read-only parameters: "
                                          f"{', '.join(fixed)}; restart the node with those values")
        try:
            tick_plan(self._node_values["time_scale"], self._node_values["rate"],
                      loaded.params["time_step"])
        except ValueError as exc:
            return self._refuse(response, f"cannot load state from {path}: {exc}")
        loaded.set_lights(*self._lights())  # the node's lamps (its parameters) stay in force

        def load(loop: SimulationLoop) -> None:
            before = loop.stable.t  # the last published plant time
            loop.replace_shoot(loaded)
            self._log_time_jump(before, loaded.t, f"loaded {path}")

        command = self._loop.call(load, REPLY_WAIT)
        changed = [CORE_SPECS[name] for name in sorted(loaded.params.changed(current))]
        if changed:
            # adopt the file's runtime parameters so that `ros2 param get` tells the truth
            self._adopting = True
            try:
                self.set_parameters([Parameter(s.name, value=conv.to_ros_value(
                    s, loaded.params[s.name])) for s in changed])
            finally:
                self._adopting = False
        self._params = loaded.params
        response.success = True
        response.message = (f"loaded t = {loaded.t:g} s from {path}"
                            + (f"; adopted {', '.join(s.name for s in changed)}" if changed else "")
                            + ("" if command.done.is_set() else f" (applied {self._busy_text()})"))
        self.get_logger().info(response.message)
        return response


def _add_error(errors: list[str], reason: str, source: str) -> None:
    """Collect one start-up problem once: rcl's parse of a ``-p`` ("ROS arguments") and the
    node's own reading of the same ``-p`` give the same reason, shown with the ``-p`` itself."""
    for i, known in enumerate(errors):
        if known.startswith(reason + " ("):
            if known == f"{reason} (ROS arguments)":
                errors[i] = f"{reason} ({source})"
            return
    errors.append(f"{reason} ({source})")


def _read_checked(path: str) -> Shoot:
    """The shoot of the state file ``path``, checked for what the node needs (any error is the
    file's: missing, unreadable, not a state file, bad values)."""
    loaded = Shoot.load(path)
    check_loaded_state(loaded)
    return loaded


def check_loaded_state(shoot: Shoot) -> None:
    """``ValueError`` naming the first value of a loaded state that the node cannot run from.

    The core loader checks the file's structure; this checks what the node needs to go on:
    a plant time that is a valid stamp, finite geometry and fields, a unit light (or darkness).
    """
    t = shoot.t
    try:
        conv.plant_time_to_msg(t)
    except ValueError as exc:
        raise ValueError(f"t = {t!r}: {exc}") from None
    first = shoot.first_growing_element  # the biology is kept from here to the tip
    fields = {"positions": shoot.positions, "quaternions": shoot.quaternions,
              "rest_curvature": shoot.rest_curvature, "curvature": shoot.curvature,
              "statoliths": shoot.statoliths[first:],
              "material_coordinates": shoot.material_coordinates,
              **{f"memory.{k}": v[first:] for k, v in shoot.memory.items()}}
    for name, value in fields.items():
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{name} has non-finite values")
    light = shoot.light
    if light is not None:
        if light.shape != (3,) or not np.all(np.isfinite(light)) \
                or abs(float(np.linalg.norm(light)) - 1.0) > 1e-6:
            raise ValueError(f"light must be a unit vector or absent (darkness), got "
                             f"{light.tolist()}")
    if not (math.isfinite(shoot.length) and shoot.length > 0.0):
        raise ValueError(f"length {shoot.length!r} m is not a positive length")


def usage_parser():
    """``shoot_node``'s own options (only ``--help``); everything else is a ROS argument."""
    import argparse
    return argparse.ArgumentParser(
        prog="shoot_node", formatter_class=argparse.RawDescriptionHelpFormatter,
        description=__doc__.splitlines()[0],
        usage="shoot_node [-h] [--ros-args [-p NAME:=VALUE] [--params-file FILE] "
              "[-r __ns:=/NS] ...]",
        epilog="examples:\n"
               "  shoot_node --ros-args --params-file config/shoot.yaml\n"
               "  shoot_node --ros-args -p time_scale:=3600 -p preset:=paper_growing "
               "-r __ns:=/plant1\n"
               "parameters: docs/parameters.md, or `shoot_ctl list --param-type` on a running "
               "node;\ntopics, services and frames: docs/ros_interface.md")


def main(args: list[str] | None = None) -> int:
    """Entry point of ``shoot_node``: spin until SIGINT/SIGTERM, then exit 0; exit 2 with one
    line for a bad command line or start-up parameter; ``--help`` prints the usage, exit 0."""
    argv = list(sys.argv if args is None else args)
    usage_parser().parse_args(ros_args.plain_args(argv)[1:])  # --help exits here, before rclpy
    if stop_requested():  # Ctrl-C or SIGTERM during the imports (_entry.py): nothing to stop
        return 0
    exit_with_parent()  # only under shoot.launch.py (MORPHOROD_EXIT_WITH_PARENT)
    try:
        ros_args.check_files(argv)  # before rclpy.init, whose errors are tracebacks
        with ros_session(argv) as session:
            try:
                session.node = ShootNode(ros_argv=argv)
            except ConfigError as exc:
                print(f"shoot_node: {exc}", file=sys.stderr)
                return 2
            session.executor.add_node(session.node)
            session.executor.spin()
    except (ros_args.ArgsError, RosArgumentsError) as exc:
        print(f"shoot_node: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
