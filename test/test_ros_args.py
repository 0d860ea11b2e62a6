"""The node's own reading of the ROS command line (params files and -p, in order), no DDS."""

import pytest
from rcl_interfaces.msg import ParameterType

from morphorod_ros import ros_args
from morphorod_ros.ros_args import ArgsError, check_files, given_values, typed


def test_parameter_type_numbers_are_rcl_interfaces():
    for name in ("NOT_SET", "BOOL", "INTEGER", "DOUBLE", "STRING", "BOOL_ARRAY",
                 "INTEGER_ARRAY", "DOUBLE_ARRAY", "STRING_ARRAY"):
        assert getattr(ros_args, name) == getattr(ParameterType, f"PARAMETER_{name}"), name


def test_typed_like_rcl():
    assert typed(True) == (ros_args.BOOL, True)
    assert typed(3) == (ros_args.INTEGER, 3)
    assert typed(3.0) == (ros_args.DOUBLE, 3.0)
    assert typed("abc") == (ros_args.STRING, "abc")
    assert typed([0, 1.5, 2]) == (ros_args.DOUBLE_ARRAY, [0.0, 1.5, 2.0])
    assert typed([1, 2]) == (ros_args.INTEGER_ARRAY, [1, 2])
    assert typed(None) == (ros_args.NOT_SET, None)


def test_values_in_command_line_order_with_node_matching(tmp_path):
    a = tmp_path / "a.yaml"
    a.write_text("/**:\n  ros__parameters:\n    radius: 0.0005\n    gravitropism:\n"
                 "      sensitivity: 0.8\n/ns/shoot:\n  ros__parameters:\n    radius: 0.0006\n"
                 "other:\n  ros__parameters:\n    radius: 0.1\n")
    argv = ["prog", "--ros-args", "-r", "__ns:=/ns", "--params-file", str(a), "-p",
            "radius:=abc", "--", "not-ros", "--ros-args", "-p", "length:=0.068"]
    got = [(g.name, g.value, g.explicit) for g in given_values(argv, "/ns/shoot")]
    assert got == [("radius", 0.0005, False), ("gravitropism.sensitivity", 0.8, False),
                   ("radius", 0.0006, False), ("radius", "abc", True), ("length", 0.068, True)]
    assert [g.name for g in given_values(argv, "/shoot")][:2] == ["radius",
                                                                  "gravitropism.sensitivity"]


@pytest.mark.parametrize("argv, needle", [
    (["--ros-args", "--params-file", "/nonexistent/p.yaml"], "/nonexistent/p.yaml: no such"),
    (["--ros-args", "-p", "radius"], "expected name:=value"),
    (["--ros-args", "-p", "radius:=[1"], "malformed YAML"),
    (["--ros-args", "--params-file"], "needs a value"),
])
def test_bad_arguments_are_one_line(argv, needle):
    with pytest.raises(ArgsError, match=needle) as info:
        check_files(["prog", *argv])
    assert "\n" not in str(info.value)


def test_a_malformed_file_names_the_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("shoot:\n  ros__parameters:\n    radius: 1\n   length: [\n")
    with pytest.raises(ArgsError, match=r"bad.yaml: malformed YAML at line \d+"):
        check_files(["prog", "--ros-args", "--params-file", str(bad)])
