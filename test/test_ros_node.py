"""The shoot node in-process: real DDS, each test in its own rclpy.Context, domain and namespace."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseArray, Vector3Stamped
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from morphorod_core.mechanics import relax
from morphorod_core.errors import SolverError
from morphorod_core.parameters import DEFAULTS, PARAMETERS
from morphorod_ros.node_parameters import NODE_PARAMETERS, all_specs
from morphorod_ros.ros_conversions import diagnostic_values, msg_to_seconds
from morphorod_ros.shoot_node import ConfigError, ShootNode
from ros_helpers import ROOT, fresh_namespace, get_parameters, set_parameter_like_cli

FAST = dict(n_elements=24, rate=20.0, time_scale=3600.0)  # 180 s of plant time per tick


def start(graph, cli_args=None, **params):
    overrides = [Parameter(k, value=v) for k, v in {**FAST, **params}.items()]
    return graph.add(ShootNode(context=graph.context, namespace=fresh_namespace(),
                               parameter_overrides=overrides, cli_args=cli_args))


def collect(graph, tester, msg_type, topic, qos=10):
    box = []
    tester.create_subscription(msg_type, topic, box.append, qos)
    return box


def collect_diagnostics(graph, tester, node):
    """The node's DiagnosticArrays on the absolute /diagnostics (its status named after it)."""
    box = []
    name = node.get_fully_qualified_name()
    tester.create_subscription(DiagnosticArray, "/diagnostics",
                               lambda m: box.append(m) if m.status[0].name == name else None, 10)
    return box


def service(graph, tester, node, srv_type, name, request):
    client = tester.create_client(srv_type, f"{node.get_fully_qualified_name()}/{name}")
    return graph.call(client, request)


def pause(graph, tester, node, on=True):
    response = service(graph, tester, node, SetBool, "pause", SetBool.Request(data=on))
    assert response.success, response.message
    return response


def stamp_seconds(msg):
    return msg_to_seconds(msg.header.stamp)


# ------------------------------------------------------------------------------------ topics
def test_topics_carry_well_formed_messages(graph):
    node = start(graph)
    ns = node.get_namespace()
    tester = graph.node()
    tips = collect(graph, tester, PointStamped, f"{ns}/tip")
    lines = collect(graph, tester, PoseArray, f"{ns}/centerline")
    diags = collect_diagnostics(graph, tester, node)
    graph.spin_until(lambda: len(tips) >= 6 and len(lines) >= 6 and diags, 20, "messages")

    # a tick (180 s: 2 sub-steps of time_step 90 s) is published when it ends, and also half-way
    # when its sub-steps overran the slice budget of 1/rate s (sim_loop._slice: a busy machine
    # keeps the publish rate and loses real-time factor), so the stamps step by one or two
    # sub-steps and every tick's end is among them
    tick = FAST["time_scale"] / FAST["rate"]
    sub = tick / 2
    times = np.array([stamp_seconds(m) for m in tips])
    steps = np.diff(times) / sub
    assert np.allclose(steps, np.round(steps), rtol=0, atol=1e-6), times
    assert set(np.round(steps).astype(int)) <= {1, 2}, times
    ends = np.arange(math.ceil(times[0] / tick - 1e-9), math.floor(times[-1] / tick + 1e-9) + 1)
    assert all(np.any(np.isclose(times, k * tick, rtol=0, atol=1e-6)) for k in ends), times
    by_stamp = {stamp_seconds(m): m for m in lines}
    matched = 0
    for tip in tips:
        assert tip.header.frame_id == "world"
        line = by_stamp.get(stamp_seconds(tip))
        if line is None:
            continue
        matched += 1
        last = line.poses[-1].position
        assert (tip.point.x, tip.point.y, tip.point.z) == (last.x, last.y, last.z)
    assert matched >= 4
    for line in lines:
        assert line.header.frame_id == "world"
        assert len(line.poses) >= FAST["n_elements"] + 1  # refinement only adds nodes
        q = np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
                      for p in line.poses])
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
        z = np.array([p.position.z for p in line.poses])
        assert z[0] == 0.0 and z[-1] > 0.05  # base at the origin, z up
        # the tangent d3 (local z of each pose) points along the centreline
        p = np.array([[s.position.x, s.position.y, s.position.z] for s in line.poses])
        seg = np.diff(p, axis=0)
        x, y, zq, w = q[1:].T
        d3 = np.stack([2 * (x * zq + w * y), 2 * (y * zq - w * x), 1 - 2 * (x * x + y * y)], 1)
        cos = np.sum(seg * d3, 1) / np.linalg.norm(seg, axis=1)
        assert np.all(cos > 0.99)

    (status,) = diags[-1].status
    values = diagnostic_values(status)
    # WARN only says the machine is too busy to hold time_scale (e.g. tests run in parallel)
    assert status.level == DiagnosticStatus.OK or (
        status.level == DiagnosticStatus.WARN and "falling behind" in status.message), \
        status.message
    for key in ("plant_time", "length", "real_time_factor", "step_wall_time",
                "solver_iterations", "solver_residual"):
        assert key in values
    assert float(values["length"]) == pytest.approx(node.shoot.length, rel=0.1)
    assert float(values["real_time_factor"]) > 0
    # publishing's own CPU cost per tick is reported apart from its wall time (which the
    # machine's load inflates); the thread's CPU time cannot exceed the wall time it took
    assert 0.0 < float(values["publish_cpu_time"]) <= float(values["publish_wall_time"]) + 1e-3


def test_late_subscriber_gets_the_latched_marker(graph):
    node = start(graph)
    tester = graph.node()
    pause(graph, tester, node)
    t_paused = node.shoot.t
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    markers = collect(graph, tester, Marker, f"{node.get_namespace()}/centerline_marker", qos)
    graph.spin_until(lambda: markers, 10, "the transient-local marker")
    (marker,) = markers
    assert marker.type == Marker.LINE_STRIP and marker.header.frame_id == "world"
    assert stamp_seconds(marker) == pytest.approx(t_paused, abs=1e-6)
    assert len(marker.points) == node.shoot.n_elements + 1
    assert marker.scale.x == pytest.approx(2 * DEFAULTS["radius"])


def test_publish_clock_follows_plant_time(graph):
    node = start(graph, publish_clock=True)
    tester = graph.node()
    clocks = collect(graph, tester, ClockMsg, "/clock")
    tips = collect(graph, tester, PointStamped, f"{node.get_namespace()}/tip")
    graph.spin_until(lambda: len(clocks) >= 3 and len(tips) >= 3, 20, "/clock and tip")
    clock_times = {msg_to_seconds(c.clock) for c in clocks}
    assert any(stamp_seconds(t) in clock_times for t in tips)
    assert np.all(np.diff([msg_to_seconds(c.clock) for c in clocks]) > 0)


# ------------------------------------------------------------------------------------ parameters
def test_every_parameter_is_declared_with_a_descriptor(graph):
    node = start(graph)
    tester = graph.node()
    names = [s.name for s in all_specs()]
    client = tester.create_client(DescribeParameters,
                                  f"{node.get_fully_qualified_name()}/describe_parameters")
    descriptors = graph.call(client, DescribeParameters.Request(names=names)).descriptors
    for spec, d in zip(all_specs(), descriptors):
        assert d.name == spec.name
        assert d.read_only == (not spec.runtime), spec.name
        assert d.description.startswith(spec.description)
    values = get_parameters(graph, tester, node.get_fully_qualified_name(), names)
    expected = {**DEFAULTS, **{s.name: s.default for s in NODE_PARAMETERS}, **FAST}
    for spec, v in zip(all_specs(), values):
        want = expected[spec.name]
        if v.type == ParameterType.PARAMETER_DOUBLE_ARRAY:
            assert tuple(v.double_array_value) == tuple(want)
        elif v.type == ParameterType.PARAMETER_DOUBLE:
            assert v.double_value == want
        elif v.type == ParameterType.PARAMETER_INTEGER:
            assert v.integer_value == want
        elif v.type == ParameterType.PARAMETER_BOOL:
            assert v.bool_value == want
        elif v.type == ParameterType.PARAMETER_BOOL_ARRAY:
            assert tuple(v.bool_array_value) == tuple(want)
        else:
            assert v.string_value == want


def test_params_file_is_read_by_rcl(graph):
    """config/shoot.yaml through rcl's own parser (--params-file), with -p overrides on top."""
    node = start(graph, cli_args=["--ros-args", "--params-file", str(ROOT / "config/shoot.yaml"),
                                  "-p", "n_elements:=24", "-p", "gravitropism.sensitivity:=1"])
    assert node.shoot.params["gravitropism.sensitivity"] == 1.0  # an integer for a double
    assert node.shoot.params["solver.tolerance"] == DEFAULTS["solver.tolerance"]
    assert node.shoot.params["perturbation.load"] == DEFAULTS["perturbation.load"]
    assert node.get_parameter("gravitropism.sensitivity").type_ == Parameter.Type.DOUBLE


def test_preset_is_not_masked_by_the_default_params_file(graph):
    node = start(graph, cli_args=["--ros-args", "--params-file", str(ROOT / "config/shoot.yaml"),
                                  "-p", "preset:=paper_constant"])
    assert node.shoot.params["reduced_model"] is True
    assert node.get_parameter("reduced_model").value is True


def test_scenario_preset(graph):
    from morphorod_core.scenarios import scenario_params
    node = start(graph, preset="graviceptive", **{"gravitropism.sensitivity": 1.0})
    want = scenario_params("graviceptive", **{"gravitropism.sensitivity": 1.0})
    assert node.shoot.params == want
    assert node.get_parameter("length").value == want["length"] != DEFAULTS["length"]


def test_runtime_changes_round_trip_and_take_effect(graph):
    node = start(graph)
    tester = graph.node()
    target = node.get_fully_qualified_name()
    for name, text, value in [("growth_time", "36000", 36000.0),  # integer for a double
                              ("radius", "6e-4", 6e-4),  # YAML 1.1 makes this a string
                              ("perturbation.load", "[0, 2e-6, 0]", (0.0, 2e-6, 0.0)),
                              ("oscillator.sense", "-1", -1),
                              ("time_scale", "1800", 1800.0)]:
        result, printed = set_parameter_like_cli(graph, tester, target, name, text)
        assert printed == "Set parameter successful", (name, printed)
        (got,) = get_parameters(graph, tester, target, [name])
        if name == "time_scale":
            assert got.double_value == value
            continue
        assert node.shoot.params[name] == value
        if isinstance(value, float):
            assert got.type == ParameterType.PARAMETER_DOUBLE and got.double_value == value
    tips = collect(graph, tester, PointStamped, f"{node.get_namespace()}/tip")
    graph.spin_until(lambda: len(tips) >= 3, 10, "tips")
    assert np.allclose(np.diff([stamp_seconds(m) for m in tips]), 1800.0 / FAST["rate"])
    markers = collect(graph, tester, Marker, f"{node.get_namespace()}/centerline_marker")
    graph.spin_until(lambda: markers, 10, "marker")
    assert markers[-1].scale.x == pytest.approx(1.2e-3)


def test_rate_and_frame_change_at_runtime(graph):
    node = start(graph)
    tester = graph.node()
    target, ns = node.get_fully_qualified_name(), node.get_namespace()
    for name, text in [("rate", "40"), ("frame_id", "greenhouse")]:
        assert set_parameter_like_cli(graph, tester, target, name, text)[0].successful
    tips = collect(graph, tester, PointStamped, f"{ns}/tip")
    graph.spin_until(lambda: len(tips) >= 4, 10, "tips")
    assert np.allclose(np.diff([stamp_seconds(m) for m in tips]), FAST["time_scale"] / 40)
    assert {m.header.frame_id for m in tips} == {"greenhouse"}
    pub = tester.create_publisher(Vector3Stamped, f"{ns}/light_direction", 10)
    graph.spin_until(lambda: pub.get_subscription_count() > 0, 10, "the light subscription")
    pub.publish(_light(1, 0, 0, "world"))  # the old frame is now a foreign one
    graph.spin_until(lambda: node._light_rejections == 1, 10, "the refusal")
    pub.publish(_light(1, 0, 0, "greenhouse"))
    graph.spin_until(lambda: node.shoot.light is not None, 10, "the light")


@pytest.mark.parametrize("name, text, reason", [
    ("radius", "-1", "parameter 'radius': must be > 0 m, got -1.0"),  # the descriptor's range
    ("radius", "0.5", "parameter 'radius': must be <= 0.1 m, got 0.5"),
    ("growth_time", "0", "parameter 'growth_time': must be > 0 s"),
    ("growth_time", "fast", "Wrong parameter type"),
    ("length", "0.05", "read-only parameter: length fixes the initial configuration"),
    ("youngs_modulus_mature", "1000", "must be >= youngs_modulus"),
    ("perturbation.load", "[1, 2]", "expected 3 numbers"),
    ("oscillator.sense", "0", "parameter 'oscillator.sense': must be one of {-1, 1}, got 0"),
    ("frame_id", "''", "must not be empty"),
    ("rate", "0", "parameter 'rate': must be > 0 Hz"),
])
def test_bad_values_are_rejected_with_reasons(graph, name, text, reason):
    node = start(graph)
    tester = graph.node()
    target = node.get_fully_qualified_name()
    before = node.shoot.params
    (old,) = get_parameters(graph, tester, target, [name])
    result, printed = set_parameter_like_cli(graph, tester, target, name, text)
    assert not result.successful
    assert printed.startswith("Setting parameter failed: ") and reason in printed, printed
    assert node.shoot.params == before
    (now,) = get_parameters(graph, tester, target, [name])
    assert now == old
    t0 = node.shoot.t
    graph.spin_until(lambda: node.shoot.t > t0, 10, "the simulation to go on")


def test_invalid_start_up_parameters_raise_config_error(graph):
    with pytest.raises(ConfigError, match="radius.*must be > 0 m.*youngs_modulus"):
        start(graph, radius=-1.0, youngs_modulus=0)
    with pytest.raises(ConfigError, match="youngs_modulus_mature"):
        start(graph, youngs_modulus_mature=1.0)


# ------------------------------------------------------------------------------------ services
def test_pause_step_reset(graph):
    node = start(graph)
    tester = graph.node()
    tick = FAST["time_scale"] / FAST["rate"]
    response = service(graph, tester, node, Trigger, "step", Trigger.Request())
    assert not response.success and "not paused" in response.message
    graph.spin_until(lambda: node.shoot.t >= 3 * tick, 10, "three ticks")
    pause(graph, tester, node)
    t0 = node.shoot.t
    tips = collect(graph, tester, PointStamped, f"{node.get_namespace()}/tip")
    for _ in range(2):
        response = service(graph, tester, node, Trigger, "step", Trigger.Request())
        assert response.success, response.message
    assert node.shoot.t == pytest.approx(t0 + 2 * tick)
    graph.spin_until(lambda: any(stamp_seconds(m) == pytest.approx(t0 + 2 * tick) for m in tips),
                     10, "the stepped tips")
    # (a paused node publishes its state again every second: drop the repeats)
    stamps = [stamp_seconds(m) for m in tips]
    distinct = [t for i, t in enumerate(stamps) if i == 0 or t != stamps[i - 1]]
    assert distinct[-2:] == pytest.approx([t0 + tick, t0 + 2 * tick])
    response = service(graph, tester, node, Trigger, "reset", Trigger.Request())
    assert response.success
    assert node.shoot.t == 0.0 and node.paused
    graph.spin_until(lambda: stamp_seconds(tips[-1]) == 0.0, 10, "the reset state")
    pause(graph, tester, node, False)
    graph.spin_until(lambda: node.shoot.t > 0.0, 10, "running again")


def test_save_and_load_state(graph, tmp_path):
    state = tmp_path / "run" / "state.npz"
    state.parent.mkdir()
    node = start(graph, state_file=str(state))
    tester = graph.node()
    graph.spin_until(lambda: node.shoot.t >= 1800.0, 10, "half an hour")
    pause(graph, tester, node)
    saved_t, saved_tip = node.shoot.t, node.shoot.tip
    response = service(graph, tester, node, Trigger, "save_state", Trigger.Request())
    assert response.success and state.exists(), response.message
    service(graph, tester, node, Trigger, "step", Trigger.Request())
    assert node.shoot.t > saved_t
    response = service(graph, tester, node, Trigger, "load_state", Trigger.Request())
    assert response.success, response.message
    assert node.shoot.t == saved_t and np.array_equal(node.shoot.tip, saved_tip)
    # a missing file is refused with the path
    set_parameter_like_cli(graph, tester, node.get_fully_qualified_name(), "state_file",
                           str(tmp_path / "missing.npz"))
    response = service(graph, tester, node, Trigger, "load_state", Trigger.Request())
    assert not response.success and "missing.npz" in response.message
    garbage = tmp_path / "garbage.npz"
    garbage.write_text("not a state file")
    set_parameter_like_cli(graph, tester, node.get_fully_qualified_name(), "state_file",
                           str(garbage))
    response = service(graph, tester, node, Trigger, "load_state", Trigger.Request())
    assert not response.success and "garbage.npz" in response.message
    assert node.shoot.t == saved_t


def test_load_state_adopts_runtime_parameters_and_refuses_other_read_only_ones(graph, tmp_path):
    state = tmp_path / "state.npz"
    node = start(graph, state_file=str(state), **{"gravitropism.sensitivity": 1.5})
    tester = graph.node()
    assert service(graph, tester, node, Trigger, "save_state", Trigger.Request()).success
    other = start(graph, state_file=str(state))
    response = service(graph, tester, other, Trigger, "load_state", Trigger.Request())
    assert response.success and "gravitropism.sensitivity" in response.message
    assert other.get_parameter("gravitropism.sensitivity").value == 1.5
    different = start(graph, state_file=str(state), length=0.05)
    response = service(graph, tester, different, Trigger, "load_state", Trigger.Request())
    assert not response.success and "length" in response.message


# ------------------------------------------------------------------------------------ light
def _light(x, y, z, frame="world"):
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.vector.x, msg.vector.y, msg.vector.z = float(x), float(y), float(z)
    return msg


def test_light_changes_the_bending_direction(graph):
    node = start(graph)
    tester = graph.node()
    ns = node.get_namespace()
    pub = tester.create_publisher(Vector3Stamped, f"{ns}/light_direction", 10)
    tips = collect(graph, tester, PointStamped, f"{ns}/tip")
    graph.spin_until(lambda: pub.get_subscription_count() > 0, 10, "the light subscription")
    reset = tester.create_client(Trigger, f"{node.get_fully_qualified_name()}/reset")
    results = {}
    for name, direction in [("+x", (1, 0, 0)), ("-y", (0, -2, 0))]:
        pause(graph, tester, node)
        pub.publish(_light(*direction))
        graph.spin_until(lambda: node.shoot.light is not None
                         and np.allclose(node.shoot.light, np.array(direction) /
                                         np.linalg.norm(direction)), 10, "the light")
        assert graph.call(reset, Trigger.Request()).success
        pause(graph, tester, node, False)
        graph.spin_until(lambda: tips and stamp_seconds(tips[-1]) >= 1800.0, 20, "half an hour")
        p = tips[-1].point
        results[name] = (p.x, p.y, p.z)
    x, y, _ = results["+x"]
    assert x > 5e-3 and abs(y) < 1e-3, results
    x, y, _ = results["-y"]
    assert y < -5e-3 and abs(x) < 1e-3, results
    pub.publish(_light(0, 0, 0))
    graph.spin_until(lambda: node.shoot.light is None, 10, "darkness")


def test_bad_light_is_refused_and_changes_nothing(graph):
    node = start(graph)
    tester = graph.node()
    ns = node.get_namespace()
    pub = tester.create_publisher(Vector3Stamped, f"{ns}/light_direction", 10)
    diags = collect_diagnostics(graph, tester, node)
    graph.spin_until(lambda: pub.get_subscription_count() > 0, 10, "the light subscription")
    pub.publish(_light(0, 1, 0))
    graph.spin_until(lambda: node.shoot.light is not None, 10, "the light")
    for bad in (_light(math.nan, 0, 1), _light(0, math.inf, 0), _light(1, 0, 0, "map")):
        pub.publish(bad)
    graph.spin_until(lambda: node._light_rejections >= 3, 10, "three refusals")
    assert np.allclose(node.shoot.light, [0, 1, 0])
    graph.spin_until(lambda: diags and int(diagnostic_values(diags[-1].status[0])
                                           ["light_rejections"]) == 3, 10, "diagnostics")


# ------------------------------------------------------------------------------------ failure
def test_solver_failure_is_an_error_and_the_state_is_kept(graph, monkeypatch):
    # the energy minimization (relax.minimize_energy) would rescue the step below: make it fail
    # too, so that every retry of the core fails as in a solve that really cannot be done
    def no_minimum(*args, **kwargs):
        raise SolverError("energy minimization disabled by the test", 0, float("nan"))

    monkeypatch.setattr(relax, "minimize_energy", no_minimum)
    node = start(graph)
    tester = graph.node()
    target = node.get_fully_qualified_name()
    ns = node.get_namespace()
    diags = collect_diagnostics(graph, tester, node)
    graph.spin_until(lambda: node.shoot.t > 0, 10, "a tick")
    # one Newton iteration cannot follow a sudden 10 mN sideways pull on the tip
    for name, text in [("solver.max_iterations", "1"), ("perturbation.tip_force", "[1e-2, 0, 0]")]:
        assert set_parameter_like_cli(graph, tester, target, name, text)[0].successful
    graph.spin_until(lambda: node.paused, 30, "the solver to fail")
    t_fail = node.shoot.t
    graph.spin_until(lambda: diags and diags[-1].status[0].level == DiagnosticStatus.ERROR,
                     10, "an ERROR diagnostic")
    assert "solver failed" in diags[-1].status[0].message
    assert diagnostic_values(diags[-1].status[0])["solver_converged"] == "false"  # not the last good
    assert node.shoot.t == t_fail
    assert set_parameter_like_cli(graph, tester, target, "solver.max_iterations", "30")[0].successful
    assert "retrying" in pause(graph, tester, node, False).message
    graph.spin_until(lambda: node.shoot.t > t_fail, 10, "recovery")
    graph.spin_until(lambda: diags[-1].status[0].level != DiagnosticStatus.ERROR, 10,
                     "no ERROR any more")


def test_every_core_parameter_is_a_ros_parameter(graph):
    node = start(graph)
    for spec in PARAMETERS:
        assert node.has_parameter(spec.name)
        assert node.describe_parameter(spec.name).read_only == (not spec.runtime)
