"""The live shoot node: a :class:`morphorod_core.shoot.Shoot` advanced on a steady-clock timer.

Run it with ``ros2 run morphorod_ros shoot_node`` (after ``colcon build``), ``shoot_node`` from a
virtual environment with the package installed, or ``python -m morphorod_ros.shoot_node``; add
``--ros-args --params-file config/shoot.yaml`` for the default configuration. The interface is
described in docs/ros_interface.md:

* publishers ``centerline`` (PoseArray), ``tip`` (PointStamped), ``centerline_marker`` (Marker,
  transient local), ``diagnostics`` (1 Hz) and optionally ``/clock``; every message of one tick is
  stamped with the plant time;
* subscriber ``light_direction`` (Vector3Stamped; zero = darkness);
* services ``~/reset``, ``~/pause``, ``~/step``, ``~/save_state``, ``~/load_state``;
* every parameter of the core table plus the node's own (``morphorod_ros.node_parameters``).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections import deque
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseArray, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from morphorod_core import SolverError
from morphorod_core.parameters import ShootParams
from morphorod_core.shoot import Shoot

from . import ros_conversions as conv
from ._signals import ros_session
from .node_parameters import CORE_SPECS, NODE_SPECS, all_specs, find_spec, initial_values, \
    validate_value

#: Parameters rclpy itself declares or that apply to every node of a params file (``/**``).
_FOREIGN_PARAMETERS = ("use_sim_time", "start_type_description_service")

MARKER_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


class ConfigError(ValueError):
    """The start-up parameters are invalid; the message lists every problem."""


def tick_plan(time_scale: float, rate: float, time_step: float) -> tuple[float, int, float]:
    """Plant time per tick, number of equal sub-steps and sub-step length (<= ``time_step``)."""
    duration = time_scale / rate
    n_sub = max(1, math.ceil(duration / time_step - 1e-9))
    return duration, n_sub, duration / n_sub


#: Span (wall seconds) over which the achieved tick rate and real-time factor are measured.
RATE_SPAN = 5.0


class _Window:
    """Running figures over one diagnostics period."""

    def __init__(self):
        self.wall0 = time.perf_counter()
        self.cpu0 = time.process_time()
        self.ticks = 0
        self.steps = 0
        self.step_wall = 0.0
        self.publish_wall = 0.0
        self.latency_max = 0.0


class ShootNode(Node):
    """The ``shoot`` node. Raises :class:`ConfigError` if its start-up parameters are invalid."""

    def __init__(self, node_name: str = "shoot", **node_kwargs: Any):
        super().__init__(node_name, **node_kwargs)
        try:
            values = self._declare_parameters()
            try:
                params = ShootParams({name: values[name] for name in CORE_SPECS})
                self._shoot = Shoot(params, n_elements=values["n_elements"])
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
            except SolverError as exc:
                raise ConfigError(f"no initial equilibrium with these parameters: {exc}") from None
        except ConfigError:
            self.destroy_node()
            raise
        self._rate = values["rate"]
        self._time_scale = values["time_scale"]
        self._frame_id = values["frame_id"]
        self._state_file = values["state_file"]
        self._paused = False
        self._failure: str | None = None  # message of the last failed solve, until cleared
        self._light_rejections = 0

        self._pub_centerline = self.create_publisher(PoseArray, "centerline", 5)
        self._pub_tip = self.create_publisher(PointStamped, "tip", 10)
        self._pub_marker = self.create_publisher(Marker, "centerline_marker", MARKER_QOS)
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        self._pub_clock = (self.create_publisher(ClockMsg, "/clock", 10)
                           if values["publish_clock"] else None)
        self.create_subscription(Vector3Stamped, "light_direction", self._on_light, 10)
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self.create_service(SetBool, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/step", self._srv_step)
        self.create_service(Trigger, "~/save_state", self._srv_save)
        self.create_service(Trigger, "~/load_state", self._srv_load)

        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(1.0 / self._rate, self._on_tick, clock=self._steady)
        self._restart_window()
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)

        self._publish_state()
        duration, n_sub, sub = tick_plan(self._time_scale, self._rate,
                                         self._shoot.params["time_step"])
        self.get_logger().info(
            f"shoot of {self._shoot.length * 100:.2f} cm, {self._shoot.n_elements} elements; "
            f"{self._rate:g} Hz x {duration:g} s plant time per tick ({n_sub} sub-step(s) of "
            f"{sub:g} s, {self._time_scale:g}x real time), frame '{self._frame_id}'"
            + (", publishing /clock" if self._pub_clock else ""))

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> dict[str, Any]:
        """Declare every node and core parameter; return their validated start-up values.

        Overrides (params file, ``-p``) are read and coerced here (an integer for a double is
        accepted), the preset is applied under them, and the parameters are then declared with
        those values. All problems are collected into one :class:`ConfigError`.
        """
        overrides = dict(getattr(self, "_parameter_overrides", {}) or {})
        given: dict[str, Any] = {}
        errors = []
        for spec in all_specs():
            if spec.name not in overrides:
                continue
            param = overrides[spec.name]
            try:
                value = conv.ros_value_to_core(spec, param.type_.value, param.value)
                given[spec.name] = validate_value(spec, value)
            except ValueError as exc:
                errors.append(str(exc))
        node_values = {s.name: given.get(s.name, s.default) for s in NODE_SPECS.values()}
        try:
            core_values = initial_values(node_values["preset"], given)
        except ValueError as exc:
            errors.append(str(exc))
            core_values = {s.name: s.default for s in CORE_SPECS.values()}
        if errors:
            raise ConfigError("invalid parameters: " + "; ".join(errors))
        values = {**node_values, **core_values}
        for spec in all_specs():
            self.declare_parameter(spec.name, conv.to_ros_value(spec, values[spec.name]),
                                   conv.spec_to_descriptor(spec), ignore_override=True)
        unknown = sorted(n for n in overrides
                         if find_spec(n) is None and n not in _FOREIGN_PARAMETERS
                         and not n.startswith("qos_overrides."))
        for name in unknown:
            import difflib
            close = difflib.get_close_matches(name, [s.name for s in all_specs()], n=2)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            self.get_logger().warn(f"ignoring unknown parameter '{name}'{hint}")
        return values

    def _coerce_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        """Pre-set callback: ``2`` for a double, ``"1e-3"`` (``ros2 param set`` guesses a string)
        for a double and ``[0, 1, 0]`` for a double[] become the declared type."""
        out = []
        for param in parameters:
            spec = find_spec(param.name)
            if spec is not None:
                ros_type, value = conv.coerce_ros_value(spec, param.type_.value, param.value)
                if ros_type != param.type_.value:
                    param = Parameter(param.name, Parameter.Type(ros_type), value)
            out.append(param)
        return out

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a parameter change completely, then apply it (effective from the next step).

        Read-only parameters and ROS-range violations were already refused by rclpy. A bad value
        is refused with the reason; nothing changes then.
        """
        core_changes: dict[str, Any] = {}
        node_changes: dict[str, Any] = {}
        for param in parameters:
            spec = find_spec(param.name)
            if spec is None:
                continue
            try:
                value = validate_value(spec, conv.ros_value_to_core(spec, param.type_.value,
                                                                    param.value))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            (core_changes if spec.name in CORE_SPECS else node_changes)[spec.name] = value
        if core_changes:
            try:
                self._shoot.params.replace(**core_changes)  # whole-table rules, nothing applied
                self._shoot.update_params(**core_changes)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if core_changes or node_changes:
            self._apply_node_changes(node_changes)
            changes = ", ".join(f"{k}={v!r}" for k, v in {**node_changes, **core_changes}.items())
            self.get_logger().info(f"parameters changed at t = {self._shoot.t:g} s: {changes}")
        return SetParametersResult(successful=True)

    # rclpy checks a descriptor's numeric range before any callback, with a generic message
    # ("Parameter radius out of range Min: 0.0, Max: 0.1, value: -1.0"); give the table's reason
    # instead ("parameter 'radius': must be > 0 m, got -1.0"). The verdict stays rclpy's.
    def _apply_floating_point_range(self, parameter, floating_point_range):
        return self._table_reason(
            parameter, super()._apply_floating_point_range(parameter, floating_point_range))

    def _apply_integer_range(self, parameter, integer_range):
        return self._table_reason(parameter,
                                  super()._apply_integer_range(parameter, integer_range))

    def _apply_descriptor(self, parameter, descriptor=None, check_read_only=True):
        result = super()._apply_descriptor(parameter, descriptor, check_read_only)
        spec = find_spec(parameter.name)
        if result.successful or spec is None:
            return result
        if result.reason.startswith("Wrong parameter type"):  # rclpy keys on this prefix
            try:
                conv.ros_value_to_core(spec, parameter.type_.value, parameter.value)
            except ValueError as exc:
                result.reason = f"Wrong parameter type: {exc}"
        elif result.reason.startswith("Trying to set a read-only parameter"):
            result.reason = (f"Trying to set a read-only parameter: {spec.name} fixes the initial "
                             f"configuration; restart the node with it (-p {spec.name}:=... or a "
                             "params file)")
        return result

    @staticmethod
    def _table_reason(parameter, result):
        spec = find_spec(parameter.name)
        if not result.successful and spec is not None:
            try:
                validate_value(spec, parameter.value)
            except ValueError as exc:
                result.reason = str(exc)
        return result

    def _apply_node_changes(self, changes: dict[str, Any]) -> None:
        if "time_scale" in changes:
            self._time_scale = changes["time_scale"]
        if "frame_id" in changes:
            self._frame_id = changes["frame_id"]
        if "state_file" in changes:
            self._state_file = changes["state_file"]
        if "rate" in changes and changes["rate"] != self._rate:
            self._rate = changes["rate"]
            self._timer.timer_period_ns = int(round(1e9 / self._rate))
            self._timer.reset()
        if "rate" in changes or "time_scale" in changes:
            self._restart_window()

    # ------------------------------------------------------------------ simulation
    @property
    def shoot(self) -> Shoot:
        """The simulated shoot (read it, do not step it from outside the executor)."""
        return self._shoot

    @property
    def paused(self) -> bool:
        return self._paused

    def _on_tick(self) -> None:
        if not self._paused:
            self._advance_tick()

    def _advance_tick(self) -> bool:
        """Advance one tick (``time_scale / rate`` plant seconds) and publish; False on failure."""
        start = time.perf_counter()
        duration, n_sub, sub = tick_plan(self._time_scale, self._rate,
                                         self._shoot.params["time_step"])
        ok = True
        done = 0
        try:
            for _ in range(n_sub):
                self._shoot.step(sub)
                done += 1
        except SolverError as exc:
            ok = False
            self._failure = str(exc)
            self._paused = True
            self._restart_window()
            self.get_logger().error(
                f"solver failed at t = {self._shoot.t:g} s, simulation paused: {exc}. Change "
                "parameters and resume (~/pause false), or call ~/reset")
        stepped = time.perf_counter()
        self._publish_state()
        end = time.perf_counter()
        w = self._window
        w.ticks += 1
        w.steps += done
        w.step_wall += stepped - start
        w.publish_wall += end - stepped
        w.latency_max = max(w.latency_max, end - start)
        self._tick_log.append((end, self._shoot.t))
        while self._tick_log and end - self._tick_log[0][0] > RATE_SPAN:
            self._tick_log.popleft()
        return ok

    def _publish_state(self) -> None:
        """Publish /clock, centerline, tip and marker, all stamped with the current plant time."""
        shoot = self._shoot
        stamp = conv.plant_time_to_msg(shoot.t)
        frame = self._frame_id
        if self._pub_clock is not None:
            self._pub_clock.publish(ClockMsg(clock=stamp))
        positions = shoot.positions
        # the two large messages go out serialized (built with numpy: ros_conversions)
        self._pub_centerline.publish(conv.pose_array_cdr(positions, shoot.quaternions, frame,
                                                         stamp))
        self._pub_tip.publish(conv.point_stamped(positions[-1], frame, stamp))
        self._pub_marker.publish(conv.centerline_marker_cdr(positions, frame, stamp,
                                                            width=2.0 * shoot.params["radius"]))

    def _on_light(self, msg: Vector3Stamped) -> None:
        try:
            direction = conv.light_from_msg(msg, self._frame_id)
            self._shoot.set_light(direction)
        except ValueError as exc:  # LightRejected, or the core refusing it
            self._light_rejections += 1
            self.get_logger().warn(f"light_direction refused, light unchanged: {exc}",
                                   throttle_duration_sec=5.0)
            return
        if direction is None:
            self.get_logger().info(f"darkness from t = {self._shoot.t:g} s")
        else:
            x, y, z = direction.tolist()
            self.get_logger().info(f"light toward ({x:.3f}, {y:.3f}, {z:.3f}) from "
                                   f"t = {self._shoot.t:g} s")

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        shoot = self._shoot
        w = self._window
        wall = time.perf_counter() - w.wall0
        cpu = time.process_time() - w.cpu0
        solve = shoot.last_solve
        ticks = max(w.ticks, 1)
        tick_rate, rtf, logged = self.achieved_rates()
        figures = {
            "real_time_factor": rtf,
            "tick_rate": tick_rate,
            "step_wall_time": w.step_wall / max(w.steps, 1),
            "tick_compute_time": w.step_wall / ticks,
            "publish_wall_time": w.publish_wall / ticks,
            "tick_latency_max": w.latency_max,
            "cpu_fraction": cpu / wall if wall > 0 else 0.0,
        }
        if self._failure is not None:
            level, message = DiagnosticStatus.ERROR, f"solver failed: {self._failure}"
        elif self._paused:
            level, message = DiagnosticStatus.OK, "paused"
        elif logged >= 3 and rtf < 0.9 * self._time_scale:
            level, message = DiagnosticStatus.WARN, (
                f"falling behind: {rtf:.4g}x real time of {self._time_scale:g}x requested")
        elif logged < 2:
            level, message = DiagnosticStatus.OK, "running (measuring the rate)"
        else:
            level, message = DiagnosticStatus.OK, f"running at {rtf:.4g}x real time"
        light = shoot.light
        values = {
            "plant_time": shoot.t,
            "plant_time_hours": shoot.t / 3600.0,
            "length": shoot.length,
            "n_elements": shoot.n_elements,
            "time_scale": self._time_scale,
            "rate": self._rate,
            **figures,
            "solver_iterations": solve.iterations,
            "solver_residual": float(solve.residual),
            "solver_converged": bool(solve.converged),
            "solver_wall_time": float(solve.wall_time),
            "paused": self._paused,
            "light": "dark" if light is None else " ".join(f"{v:.4g}" for v in light),
            "light_rejections": self._light_rejections,
        }
        self._pub_diagnostics.publish(conv.diagnostic_array(
            conv.plant_time_to_msg(shoot.t), f"{self.get_name()}: simulation", "morphorod",
            level, message, values))
        self._restart_window(rates=False)

    def _restart_window(self, rates: bool = True) -> None:
        """Start a new diagnostics window; ``rates``: also forget the tick history (after
        pause/resume, reset, load, a failure), so rates are measured while running only."""
        self._window = _Window()
        if rates:
            self._tick_log = deque()

    def achieved_rates(self) -> tuple[float, float, int]:
        """Tick rate (Hz) and real-time factor over the last ``RATE_SPAN`` s, and tick count."""
        log = self._tick_log
        if len(log) < 2 or log[-1][0] <= log[0][0]:
            return 0.0, 0.0, len(log)
        wall = log[-1][0] - log[0][0]
        return (len(log) - 1) / wall, (log[-1][1] - log[0][1]) / wall, len(log)

    # ------------------------------------------------------------------ services
    def _srv_reset(self, request, response):
        self._shoot.reset()
        self._failure = None
        self._restart_window()
        self._publish_state()
        response.success = True
        response.message = (f"reset to t = 0 with the current parameters "
                            f"(length {self._shoot.length:g} m)")
        self.get_logger().info(response.message)
        return response

    def _srv_pause(self, request, response):
        if request.data != self._paused:
            self._restart_window()
        if request.data:
            self._paused = True
            response.message = f"paused at t = {self._shoot.t:g} s"
        else:
            self._paused = False
            response.message = f"running from t = {self._shoot.t:g} s"
            if self._failure is not None:
                response.message += " (retrying after the solver failure)"
                self._failure = None
        response.success = True
        self.get_logger().info(response.message)
        return response

    def _srv_step(self, request, response):
        if not self._paused:
            response.success = False
            response.message = "not paused: call ~/pause with data: true first"
            return response
        self._failure = None
        response.success = self._advance_tick()
        response.message = (f"t = {self._shoot.t:g} s" if response.success
                            else f"solver failed: {self._failure}")
        if response.success:
            self._paused = True
        return response

    def _state_path(self) -> str:
        return os.path.abspath(os.path.expanduser(self._state_file))

    def _srv_save(self, request, response):
        path = self._state_path()
        tmp = f"{path}.tmp-{os.getpid()}"
        try:
            self._shoot.save(tmp)
            os.replace(tmp, path)
        except OSError as exc:
            response.success = False
            response.message = f"cannot save state to {path}: {exc}"
            if os.path.exists(tmp):
                os.remove(tmp)
        else:
            response.success = True
            response.message = f"saved t = {self._shoot.t:g} s to {path}"
        log = self.get_logger().info if response.success else self.get_logger().error
        log(response.message)
        return response

    def _srv_load(self, request, response):
        path = self._state_path()
        try:
            loaded = Shoot.load(path)
        except Exception as exc:  # missing, unreadable, not a state file, other format version
            response.success = False
            response.message = f"cannot load state from {path}: {exc}"
            self.get_logger().error(response.message)
            return response
        current = self._shoot.params
        fixed = [f"{name}={loaded.params[name]!r} (node: {current[name]!r})"
                 for name, spec in CORE_SPECS.items()
                 if not spec.runtime and loaded.params[name] != current[name]]
        if fixed:
            response.success = False
            response.message = (f"{path} was saved with other read-only parameters: "
                                f"{', '.join(fixed)}; restart the node with those values")
            self.get_logger().error(response.message)
            return response
        self._shoot = loaded
        self._failure = None
        self._restart_window()
        changed = [CORE_SPECS[name] for name in sorted(loaded.params.changed(current))]
        if changed:
            # adopt the file's runtime parameters so that `ros2 param get` tells the truth
            self.set_parameters([Parameter(s.name, value=conv.to_ros_value(s, loaded.params[s.name]))
                                 for s in changed])
        self._publish_state()
        response.success = True
        response.message = (f"loaded t = {loaded.t:g} s from {path}"
                            + (f"; adopted {', '.join(s.name for s in changed)}" if changed else ""))
        self.get_logger().info(response.message)
        return response


def main(args: list[str] | None = None) -> int:
    """Entry point of ``shoot_node``: spin until SIGINT/SIGTERM, then exit 0."""
    with ros_session(args) as session:
        try:
            session.node = ShootNode()
        except ConfigError as exc:
            print(f"shoot_node: {exc}", file=sys.stderr)
            return 2
        rclpy.spin(session.node)
    return 0


if __name__ == "__main__":
    sys.exit(main())
