"""morphorod_ros conversions, node parameter table and generated docs: no DDS, no node."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray, Vector3Stamped
from rclpy.serialization import deserialize_message, serialize_message
from rcl_interfaces.msg import ParameterType
from visualization_msgs.msg import Marker

from morphorod_core.parameters import BOOL, BOOLS, FLOATS, DEFAULTS, FLOAT, INT, PARAMETERS, STR, VECTOR3, \
    ShootParams
from morphorod_ros import param_docs
from morphorod_ros import ros_conversions as conv
from morphorod_ros.node_parameters import CORE_SPECS, NODE_PARAMETERS, NODE_SPECS, PRESETS, \
    all_specs, find_spec, initial_values, preset_values, validate_value

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------ time
@pytest.mark.parametrize("t, sec, nanosec", [
    (0.0, 0, 0), (1.5, 1, 500_000_000), (60.000000001, 60, 1), (1.9999999999, 2, 0),
    (86400.25, 86400, 250_000_000)])
def test_plant_time_to_msg(t, sec, nanosec):
    stamp = conv.plant_time_to_msg(t)
    assert (stamp.sec, stamp.nanosec) == (sec, nanosec)
    assert conv.msg_to_seconds(stamp) == pytest.approx(t, abs=1e-9)


@pytest.mark.parametrize("t", [-1.0, math.nan, math.inf, 3e9])
def test_plant_time_rejects(t):
    with pytest.raises(ValueError):
        conv.plant_time_to_msg(t)


# ------------------------------------------------------------------------------------ geometry
def _bent_rod(n=6):
    s = np.linspace(0.0, 0.05, n + 1)
    positions = np.stack([0.1 * s**2, np.zeros_like(s), s], axis=1)
    angles = 0.2 * s / s[-1]
    q = np.stack([np.zeros_like(s), np.sin(angles / 2), np.zeros_like(s), np.cos(angles / 2)], 1)
    return positions, q


def test_pose_array_one_pose_per_node_with_unit_quaternions():
    positions, q = _bent_rod()
    q_off = q * 1.001  # the core's are unit to round-off; the message must be exactly unit
    stamp = conv.plant_time_to_msg(90.0)
    msg = conv.pose_array(positions, q_off, "world", stamp)
    assert msg.header.frame_id == "world" and msg.header.stamp == stamp
    assert len(msg.poses) == len(positions)
    for pose, p, qq in zip(msg.poses, positions, q):
        assert (pose.position.x, pose.position.y, pose.position.z) == pytest.approx(tuple(p))
        o = pose.orientation
        assert math.sqrt(o.x**2 + o.y**2 + o.z**2 + o.w**2) == pytest.approx(1.0, abs=1e-12)
        assert (o.x, o.y, o.z, o.w) == pytest.approx(tuple(qq), abs=1e-12)


def test_pose_array_rejects_bad_input():
    positions, q = _bent_rod()
    stamp = conv.plant_time_to_msg(0.0)
    with pytest.raises(ValueError, match="positions"):
        conv.pose_array(positions[:, :2], q, "world", stamp)
    with pytest.raises(ValueError, match="quaternions"):
        conv.pose_array(positions, q[:-1], "world", stamp)
    with pytest.raises(ValueError, match="zero"):
        conv.pose_array(positions, np.zeros_like(q), "world", stamp)
    bad = positions.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        conv.pose_array(bad, q, "world", stamp)


def test_tip_and_marker():
    positions, _ = _bent_rod()
    stamp = conv.plant_time_to_msg(12.0)
    tip = conv.point_stamped(positions[-1], "lab", stamp)
    assert tip.header.frame_id == "lab" and tip.header.stamp == stamp
    assert (tip.point.x, tip.point.y, tip.point.z) == pytest.approx(tuple(positions[-1]))
    marker = conv.centerline_marker(positions, "lab", stamp, width=1e-3)
    assert marker.type == Marker.LINE_STRIP and marker.action == Marker.ADD
    assert marker.header.frame_id == "lab" and marker.header.stamp == stamp
    assert len(marker.points) == len(positions)
    assert marker.scale.x == 1e-3 and marker.color.a == 1.0 and marker.pose.orientation.w == 1.0
    with pytest.raises(ValueError):
        conv.centerline_marker(positions, "lab", stamp, width=0.0)


def _round_trip(msg):
    """A message as a subscriber receives it (float32 fields rounded)."""
    return deserialize_message(serialize_message(msg), type(msg))


@pytest.mark.parametrize("frame", ["", "w", "ab", "abc", "world", "a/long/frame_id"])
@pytest.mark.parametrize("n", [1, 2, 7, 129])
def test_serialized_messages_equal_the_messages(frame, n):
    """The CDR bytes built with numpy carry exactly the message the object converters build."""
    positions, q = _bent_rod(n - 1) if n > 1 else (np.array([[0.1, -0.2, 0.3]]),
                                                    np.array([[0.0, 0.0, 0.6, 0.8]]))
    stamp = conv.plant_time_to_msg(86400.123456789 + n)
    raw = conv.pose_array_cdr(positions, q * 1.001, frame, stamp)
    assert isinstance(raw, bytes)
    assert deserialize_message(raw, PoseArray) == conv.pose_array(positions, q * 1.001, frame,
                                                                  stamp)
    raw = conv.centerline_marker_cdr(positions, frame, stamp, width=1e-3, ns="n" * n,
                                     marker_id=n, color=(0.1, 0.2, 0.3, 0.4))
    assert deserialize_message(raw, Marker) == _round_trip(conv.centerline_marker(
        positions, frame, stamp, width=1e-3, ns="n" * n, marker_id=n, color=(0.1, 0.2, 0.3, 0.4)))


def test_serialized_messages_reject_bad_input():
    positions, q = _bent_rod()
    stamp = conv.plant_time_to_msg(0.0)
    with pytest.raises(ValueError, match="quaternions"):
        conv.pose_array_cdr(positions, q[:-1], "world", stamp)
    bad = positions.copy()
    bad[2, 1] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        conv.pose_array_cdr(bad, q, "world", stamp)
    with pytest.raises(ValueError, match="non-finite"):
        conv.centerline_marker_cdr(bad, "world", stamp, width=1e-3)
    with pytest.raises(ValueError, match="width"):
        conv.centerline_marker_cdr(positions, "world", stamp, width=math.nan)


def test_serialized_messages_fall_back_when_the_layout_check_fails(monkeypatch):
    """A middleware with another layout: the self-check fails and rclpy serializes instead."""
    positions, q = _bent_rod()
    stamp = conv.plant_time_to_msg(5.0)
    real_build = conv._SequenceSplice.build
    monkeypatch.setattr(conv._SequenceSplice, "build",
                        lambda self, values, stamp: real_build(self, values[:1], stamp))
    conv._pose_array_splice.cache_clear()
    conv._marker_splice.cache_clear()
    try:
        assert not conv._pose_array_splice("world").ok
        raw = conv.pose_array_cdr(positions, q, "world", stamp)
        assert deserialize_message(raw, PoseArray) == conv.pose_array(positions, q, "world", stamp)
        raw = conv.centerline_marker_cdr(positions, "world", stamp, width=1e-3)
        assert len(deserialize_message(raw, Marker).points) == len(positions)
    finally:
        conv._pose_array_splice.cache_clear()
        conv._marker_splice.cache_clear()


# ------------------------------------------------------------------------------------ light
def _light(x, y, z, frame="world"):
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
    return msg


def test_light_direction_is_normalized():
    assert conv.light_from_msg(_light(3.0, 0.0, 4.0), "world") == pytest.approx([0.6, 0.0, 0.8])
    # tiny and huge vectors neither underflow to darkness nor overflow
    assert conv.light_from_msg(_light(1e-300, 0.0, 0.0), "world") == pytest.approx([1, 0, 0])
    assert conv.light_from_msg(_light(1e308, 1e308, 0.0), "world") == \
        pytest.approx([math.sqrt(0.5), math.sqrt(0.5), 0.0])


def test_zero_light_is_darkness():
    assert conv.light_from_msg(_light(0.0, 0.0, 0.0), "world") is None


def test_light_frames():
    assert conv.light_from_msg(_light(1.0, 0.0, 0.0, ""), "world") is not None  # empty = ours
    assert conv.light_from_msg(_light(1.0, 0.0, 0.0, "/world"), "world") is not None
    with pytest.raises(conv.LightRejected, match="frame 'map'.*expected 'world'"):
        conv.light_from_msg(_light(1.0, 0.0, 0.0, "map"), "world")


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 1.0), (0.0, math.inf, 0.0), (0, 0, -math.inf)])
def test_non_finite_light_is_refused(bad):
    with pytest.raises(conv.LightRejected, match="non-finite"):
        conv.light_from_msg(_light(*bad), "world")


@pytest.mark.parametrize("bad", [(1e-320, 0.0, 0.0), (0.0, -5e-324, 1.0)])
def test_subnormal_light_is_refused_like_a_subnormal_parameter(bad):
    with pytest.raises(conv.LightRejected, match="subnormal"):
        conv.light_from_msg(_light(*bad), "world")


# ------------------------------------------------------------------------------------ parameters
@pytest.mark.parametrize("spec", list(all_specs()), ids=lambda s: s.name)
def test_descriptor_of_every_parameter(spec):
    d = conv.spec_to_descriptor(spec)
    assert d.name == spec.name
    assert d.type == conv.ROS_TYPES[spec.kind]
    assert d.read_only == (not spec.runtime)
    assert d.dynamic_typing is False
    assert d.description.startswith(spec.description)
    if spec.unit not in ("", "-"):
        assert d.description.endswith(f"[{spec.unit}]")
    if not spec.runtime:
        assert "read-only" in d.additional_constraints
    if spec.kind == FLOAT and spec.low is not None and spec.high is not None:
        (r,) = d.floating_point_range
        assert r.to_value == spec.high
        # the range starts at the smallest accepted value (issue 15 item 24: radius 1e-6 m)
        validate_value(spec, r.from_value)
        with pytest.raises(ValueError):
            validate_value(spec, math.nextafter(r.from_value, -math.inf))
    if spec.kind == INT:
        (r,) = d.integer_range
        assert r.from_value <= spec.default <= r.to_value


def test_integer_choices_become_a_stepped_range():
    (r,) = conv.spec_to_descriptor(CORE_SPECS["oscillator.sense"]).integer_range
    assert (r.from_value, r.to_value, r.step) == (-1, 1, 2)


@pytest.mark.parametrize("spec", list(all_specs()), ids=lambda s: s.name)
def test_default_round_trips_through_ros(spec):
    ros = conv.to_ros_value(spec, spec.default)
    core = conv.ros_value_to_core(spec, conv.ROS_TYPES[spec.kind], ros)
    assert core == spec.default and type(core) is type(spec.default)


P = ParameterType
_T = CORE_SPECS["growth_time"]
_V = CORE_SPECS["perturbation.load"]
_I = CORE_SPECS["solver.max_iterations"]


@pytest.mark.parametrize("spec, ros_type, value, want_type, want", [
    (_T, P.PARAMETER_INTEGER, 3600, P.PARAMETER_DOUBLE, 3600.0),
    (_T, P.PARAMETER_STRING, "1e4", P.PARAMETER_DOUBLE, 1e4),  # ros2 param set: YAML 1.1 string
    (_T, P.PARAMETER_STRING, "fast", P.PARAMETER_STRING, "fast"),  # left for ROS to refuse
    (_T, P.PARAMETER_BOOL, True, P.PARAMETER_BOOL, True),
    (_V, P.PARAMETER_INTEGER_ARRAY, [0, 1, 0], P.PARAMETER_DOUBLE_ARRAY, [0.0, 1.0, 0.0]),
    (_V, P.PARAMETER_STRING, "[0, 1e-6, 0]", P.PARAMETER_DOUBLE_ARRAY, [0.0, 1e-6, 0.0]),
    (_V, P.PARAMETER_STRING, "[0, a, 0]", P.PARAMETER_STRING, "[0, a, 0]"),
    (_I, P.PARAMETER_DOUBLE, 40.0, P.PARAMETER_INTEGER, 40),
    (_I, P.PARAMETER_DOUBLE, 40.5, P.PARAMETER_DOUBLE, 40.5),
])
def test_coerce_ros_value(spec, ros_type, value, want_type, want):
    got_type, got = conv.coerce_ros_value(spec, ros_type, value)
    assert got_type == want_type and got == want and type(got) is type(want)


def test_integer_for_double_is_accepted():
    value = conv.ros_value_to_core(_T, P.PARAMETER_INTEGER, 36000)
    assert value == 36000.0 and isinstance(value, float)


@pytest.mark.parametrize("name, ros_type, value, reason", [
    ("growth_time", P.PARAMETER_STRING, "fast", "parameter 'growth_time': expected double, got "
                                                "string 'fast'"),
    ("growth_time", P.PARAMETER_DOUBLE, 0.0, "parameter 'growth_time': must be > 0 s"),
    ("growth_time", P.PARAMETER_DOUBLE, math.nan, "NaN"),
    ("radius", P.PARAMETER_DOUBLE, 0.5, "parameter 'radius': must be <= 0.1 m"),
    ("perturbation.load", P.PARAMETER_DOUBLE_ARRAY, [0.0, 1.0], "expected 3 numbers"),
    ("perturbation.load", P.PARAMETER_DOUBLE_ARRAY, [0.0, math.inf, 0.0], "finite"),
    ("oscillator.sense", P.PARAMETER_INTEGER, 0, "must be one of {-1, 1}"),
    ("growth_profile", P.PARAMETER_STRING, "cubic", "must be one of {uniform, linear, bell}"),
])
def test_rejections_carry_reasons(name, ros_type, value, reason):
    with pytest.raises(ValueError) as info:
        conv.ros_value_to_core(find_spec(name), ros_type, value)
    assert reason in str(info.value)


@pytest.mark.parametrize("name, value, reason", [
    ("frame_id", "", "must not be empty"), ("frame_id", "my frame", "white space"),
    ("state_file", " ", "must not be empty"), ("rate", 0.0, "must be > 0 Hz"),
    ("preset", "nope", "must be one of"), ("n_elements", 1, "must be >= 2")])
def test_node_parameter_rules(name, value, reason):
    with pytest.raises(ValueError, match=reason):
        validate_value(NODE_SPECS[name], value)


def test_node_and_core_tables():
    names = [s.name for s in all_specs()]
    assert len(names) == len(set(names)) == len(NODE_PARAMETERS) + len(PARAMETERS)
    assert {"rate", "time_scale", "frame_id", "publish_clock", "n_elements", "preset",
            "state_file", "foxglove_port", "foxglove_next_free_port", "foxglove_host",
            "leds.positions", "leds.intensities", "leds.lit", "lamp.intensity",
            "tf_nodes", "support_capsule"} == set(NODE_SPECS)
    for s in all_specs():
        assert validate_value(s, s.default) == s.default


def test_presets_and_initial_values():
    assert "default" in PRESETS and preset_values("default") == {}
    constant = preset_values("paper_constant")
    assert constant == {k: v for k, v in ShootParams.paper_constant().items() if v != DEFAULTS[k]}
    assert constant  # the reduced model differs from the table
    with pytest.raises(ValueError, match="preset"):
        preset_values("nope")
    # a params file restating every default does not mask the preset ...
    values = initial_values("paper_constant", dict(DEFAULTS))
    assert all(values[k] == v for k, v in constant.items())
    # ... but a non-default value given explicitly wins over it
    values = initial_values("paper_constant", {"reduced_model": False, "radius": 6e-4})
    assert values["radius"] == 6e-4
    assert values["reduced_model"] == ShootParams.paper_constant()["reduced_model"]


# ------------------------------------------------------------------------------------ diagnostics
def test_diagnostic_array():
    stamp = conv.plant_time_to_msg(5.0)
    msg = conv.diagnostic_array(stamp, "shoot: simulation", "morphorod", DiagnosticStatus.ERROR,
                                "solver failed", {"length": 0.068, "converged": False, "n": 3})
    (status,) = msg.status
    assert msg.header.stamp == stamp and status.level == DiagnosticStatus.ERROR
    assert conv.diagnostic_values(status) == {"length": "0.068", "converged": "false", "n": "3"}


# ------------------------------------------------------------------------------------ docs/YAML
def test_generated_files_are_up_to_date():
    """config/shoot.yaml and docs/parameters.md match the tables (else run scripts/gen_docs.py)."""
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "gen_docs.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert (ROOT / "config" / "shoot.yaml").read_text() == param_docs.render_yaml()


def _flatten(tree, prefix=""):
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_yaml_lists_every_parameter_with_its_default_and_type():
    data = yaml.safe_load((ROOT / "config" / "shoot.yaml").read_text())
    values = _flatten(data["/**"]["ros__parameters"])
    assert set(values) == {s.name for s in all_specs()}
    pytypes = {FLOAT: float, INT: int, BOOL: bool, STR: str, VECTOR3: list, FLOATS: list,
               BOOLS: list}
    for s in all_specs():
        v = values[s.name]
        assert type(v) is pytypes[s.kind], s.name  # PyYAML (YAML 1.1) reads the declared type
        if s.kind in (VECTOR3, FLOATS):
            assert all(type(c) is float for c in v) and tuple(v) == s.default
        elif s.kind == BOOLS:
            assert all(type(c) is bool for c in v) and tuple(v) == s.default
        else:
            assert v == s.default


def test_markdown_table_has_every_parameter():
    text = (ROOT / "docs" / "parameters.md").read_text()
    table = text.split(param_docs.BEGIN)[1].split(param_docs.END)[0]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == [s.name for s in all_specs()]
    for row, s in zip(rows, all_specs()):
        assert ("read-only" if not s.runtime else "runtime") in row


def test_splice_keeps_the_surrounding_text():
    doc = f"intro\n{param_docs.BEGIN}\nold\n{param_docs.END}\noutro\n"
    assert param_docs.splice(doc, "new\n") == f"intro\n{param_docs.BEGIN}\nnew\n{param_docs.END}\noutro\n"
    with pytest.raises(ValueError, match="markers"):
        param_docs.splice("no markers", "x")


def test_yaml_float_is_read_as_float_by_pyyaml():
    for x in (1e-10, 1e7, 2.5e-7, 45.0, 1e22, -3e-5):
        text = param_docs.yaml_float(x)
        assert yaml.safe_load(text) == x and isinstance(yaml.safe_load(text), float), text


def test_package_import_does_not_need_rclpy():
    code = ("import sys, morphorod_ros, morphorod_ros.node_parameters, morphorod_ros.param_docs; "
            "assert 'rclpy' not in sys.modules, 'rclpy imported'")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr


def test_watch_line_and_length():
    from geometry_msgs.msg import PoseArray, Pose

    from morphorod_ros.watch import centerline_length, format_line
    line = format_line(4500.0, 0.0712, (0.00123, -0.00045, 0.0701), "world")
    assert line == ("t =     1.250 h  length =    71.20 mm  tip = (    1.23,    -0.45,    70.10) mm "
                    "[world]  offset =    1.31 mm")
    assert "length =        ? mm" in format_line(0.0, None, (0, 0, 0.068), "world")
    msg = PoseArray()
    for x, z in [(0.0, 0.0), (0.0, 0.03), (0.04, 0.06)]:
        pose = Pose()
        pose.position.x, pose.position.z = x, z
        msg.poses.append(pose)
    assert centerline_length(msg) == pytest.approx(0.08)
