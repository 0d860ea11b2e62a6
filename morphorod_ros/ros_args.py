"""The ROS command line as the node reads it: params files and ``-p`` in the order given.

rcl merges ``--params-file`` and ``-p`` overrides in order, but keeps the first *type* it saw:
after ``config/shoot.yaml`` (``radius: 0.0005``), ``-p radius:=abc`` is dropped without a word
and the node would start on the default. So the node reads the same arguments itself, checks
every value it is given (whatever the order) and lets the last one win, as rcl does when the
types agree. Also checked before ``rclpy.init``: each params file exists and is valid YAML (rcl
would print a 20-line traceback).

Pure Python (PyYAML), no rclpy: tested without ROS.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

import yaml

#: ROS flags that take a value (rcl's list); every other token in a ROS section is a flag alone.
_WITH_VALUE = {"-p", "--param", "-r", "--remap", "--params-file", "-e", "--enclave",
               "--log-level", "--log-file-name", "--log-config-file"}


class ArgsError(ValueError):
    """A ROS argument the node cannot start with; the message is one line naming it."""


@dataclass(frozen=True)
class Given:
    """One value given for a parameter: where from, its ROS type (``ParameterType`` number) and
    the value; ``explicit`` for a ``-p`` (a params-file value counts only if not the default)."""

    name: str
    ros_type: int
    value: Any
    source: str
    explicit: bool


def ros_tokens(argv: Sequence[str]) -> Iterator[str]:
    """The tokens inside ``--ros-args`` … ``--`` sections (several sections allowed)."""
    inside = False
    for token in argv:
        if token == "--ros-args":
            inside = True
        elif token == "--" and inside:
            inside = False
        elif inside:
            yield token


def plain_args(argv: Sequence[str]) -> list[str]:
    """The tokens outside ``--ros-args`` … ``--`` sections (what rclpy's ``remove_ros_args``
    keeps), for an executable's own options such as ``--help``."""
    out, inside = [], False
    for token in argv:
        if token == "--ros-args":
            inside = True
        elif token == "--" and inside:
            inside = False
        elif not inside:
            out.append(token)
    return out


def _pairs(tokens: Sequence[str]) -> Iterator[tuple[str, str | None]]:
    tokens = list(tokens)
    i = 0
    while i < len(tokens):
        flag = tokens[i]
        if flag in _WITH_VALUE:
            yield flag, tokens[i + 1] if i + 1 < len(tokens) else None
            i += 2
        else:
            yield flag, None
            i += 1


def check_files(argv: Sequence[str]) -> None:
    """``ArgsError`` for a missing or unreadable params file or malformed YAML (file or -p)."""
    for flag, value in _pairs(list(ros_tokens(argv))):
        if flag in _WITH_VALUE and value is None:
            raise ArgsError(f"ROS argument {flag} needs a value")
        if flag == "--params-file":
            _load_file(value)
        elif flag in ("-p", "--param"):
            _parse_assignment(value)


def _load_file(path: str) -> Any:
    if not os.path.isfile(path):
        raise ArgsError(f"params file {path}: no such file")
    try:
        with open(path, encoding="utf-8") as fh:
            return yaml.safe_load(fh)
    except OSError as exc:
        raise ArgsError(f"params file {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ArgsError(f"params file {path}: malformed YAML{where}: {problem}") from None


def _parse_assignment(text: str) -> tuple[str, Any]:
    name, sep, value = text.partition(":=")
    if not sep or not name:
        raise ArgsError(f"-p {text}: expected name:=value")
    try:
        return name, yaml.safe_load(value)
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ArgsError(f"-p {text}: malformed YAML value: {problem}") from None


# ParameterType numbers (rcl_interfaces/ParameterType), kept here to stay free of rclpy
NOT_SET, BOOL, INTEGER, DOUBLE, STRING = 0, 1, 2, 3, 4
BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY, STRING_ARRAY = 6, 7, 8, 9


def typed(value: Any) -> tuple[int, Any]:
    """A YAML value → ``(ParameterType, value)`` the way rcl types it."""
    if value is None:
        return NOT_SET, None
    if isinstance(value, bool):
        return BOOL, value
    if isinstance(value, int):
        return INTEGER, value
    if isinstance(value, float):
        return DOUBLE, value
    if isinstance(value, str):
        return STRING, value
    if isinstance(value, list):
        if value and all(isinstance(v, bool) for v in value):
            return BOOL_ARRAY, value
        if value and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return INTEGER_ARRAY, value
        if value and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return DOUBLE_ARRAY, [float(v) for v in value]
        if value and all(isinstance(v, str) for v in value):
            return STRING_ARRAY, value
    return STRING, str(value)  # a mixed list or a mapping: refused by the type check


def _flatten(prefix: str, mapping: dict) -> Iterator[tuple[str, Any]]:
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from _flatten(name + ".", value)
        else:
            yield name, value


def _matches(key: str, fqn: str) -> bool:
    """rcl's node-name keys: ``/**`` (every node), ``*`` one name token, ``**`` any number."""
    key = key if key.startswith("/") else "/" + key
    pattern = re.escape(key).replace(r"\*\*", "\0").replace(r"\*", "[^/]*").replace("\0", ".*")
    return re.fullmatch(pattern, fqn) is not None


def file_values(path: str, fqn: str) -> Iterator[tuple[str, Any]]:
    """The parameters ``path`` gives the node ``fqn``: wildcard keys first, then its own."""
    data = _load_file(path)
    if not isinstance(data, dict):
        raise ArgsError(f"params file {path}: not a ROS params file (expected node: "
                        "{ros__parameters: ...})")
    keys = [k for k in data if isinstance(k, str) and _matches(k, fqn)]
    keys.sort(key=lambda k: "*" not in k)
    for key in keys:
        section = data[key]
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ArgsError(f"params file {path}: '{key}' has no ros__parameters mapping")
        yield from _flatten("", section["ros__parameters"])


def given_values(argv: Sequence[str], fqn: str) -> list[Given]:
    """Every parameter value ``argv`` gives the node ``fqn``, in command-line order."""
    out = []
    for flag, value in _pairs(list(ros_tokens(argv))):
        if flag == "--params-file":
            for name, v in file_values(value, fqn):
                ros_type, v = typed(v)
                out.append(Given(name, ros_type, v, f"params file {value}", explicit=False))
        elif flag in ("-p", "--param"):
            name, v = _parse_assignment(value)
            if ":" in name:  # node-specific (node:name:=value): not ours to interpret
                continue
            ros_type, v = typed(v)
            out.append(Given(name, ros_type, v, f"-p {value}", explicit=True))
    return out


__all__ = ["ArgsError", "Given", "check_files", "given_values", "plain_args", "ros_tokens", "typed"]
