"""The ROS node's own parameters, declared with the core's :class:`~morphorod_core.parameters.Spec`.

The node declares ``NODE_PARAMETERS`` followed by every entry of the core table
(:data:`morphorod_core.parameters.PARAMETERS`) under the same (dotted) names, so that the
parameter descriptors, ``config/shoot.yaml`` and the parameter documentation all come from these
two tuples. No rclpy import here: the documentation generator uses this module without ROS.
"""

from __future__ import annotations

import sys
from types import MappingProxyType
from typing import Any, Iterable, Iterator, Mapping

import numpy as np

from morphorod_core.parameters import (BOOL, BOOLS, DEFAULTS, FLOAT, FLOATS, INT, PARAMETERS, STR,
                                       VECTOR3, Spec, excerpt)
from morphorod_core.biology.phototropism import MAX_LAMPS, normalize_lamps
from morphorod_core.scenarios import LED_RING, NAMES, scenario_params

#: Parameter presets: the one list of ``morphorod_core.scenarios`` (the paper's two bases, every
#: scenario, and the aliases such as ``default`` = ``paper_growing``, the table itself). The node
#: takes a scenario's parameters only: it does not replay timed events, and ``n_elements`` stays
#: the node's own.
PRESETS: tuple[str, ...] = NAMES

#: Most LEDs of the array: the core's lamp limit, less the movable lamp.
MAX_LEDS = MAX_LAMPS - 1
#: Longest frame id, host name and path (characters): a longer value is refused unread.
MAX_FRAME_ID = 256
MAX_HOST = 253  # a DNS name
MAX_PATH = 4096  # Linux PATH_MAX

NODE_PARAMETERS: tuple[Spec, ...] = (
    Spec("rate", 10.0, "Hz", "simulation ticks per wall-clock second (steady clock); every tick "
         "publishes centerline, tip and marker. Each tick costs at least one step and a publish, "
         "which bounds what a machine reaches: on 2 cores with 128 elements about 137 ticks/s "
         "idle, 38 at load 15 (scripts/benchmark_node.py --rate 1000); beyond it the node warns "
         "once", low=0.0, high=1000.0, low_open=True),
    Spec("time_scale", 600.0, "-", "plant seconds per wall-clock second: each tick advances plant "
         "time by time_scale/rate, in equal sub-steps no longer than time_step",
         low=0.0, high=1e6, low_open=True),
    Spec("frame_id", "world", "-", "frame of every published message and of light_direction "
         "(z up)", kind=STR, size=MAX_FRAME_ID),
    Spec("publish_clock", False, "-", "publish plant time on /clock so that other nodes can run "
         "with use_sim_time", kind=BOOL, runtime=False),
    Spec("n_elements", 128, "-", "initial number of rod elements (growth refinement may add more)",
         kind=INT, low=2, high=100000, runtime=False),
    Spec("preset", "default", "-", "parameter preset: a name of `morphorod scenarios` (paper bases, "
         "scenarios of docs/model.md §9; default = paper_growing, the table): replaces the table "
         "defaults; a -p value still wins, and so does a params-file value that is not the "
         "table default",
         kind=STR, choices=PRESETS, runtime=False),
    Spec("state_file", "shoot_state.npz", "-", "file written by ~/save_state and read by "
         "~/load_state (relative to the working directory, ~ expanded)", kind=STR, size=MAX_PATH),
    Spec("foxglove_port", 0, "-", "TCP port of the Foxglove WebSocket server (the live 3D view "
         "without ROS: scene, tip, diagnostics; needs foxglove-sdk); 0 = no server",
         kind=INT, low=0, high=65535, runtime=False),
    Spec("foxglove_next_free_port", False, "-", "if foxglove_port is taken, serve on the next "
         "free port (a warning names it) instead of refusing to start; ./dev run sets it unless "
         "its command line gives foxglove_port", kind=BOOL, runtime=False),
    Spec("leds.positions", tuple(c for led in LED_RING for c in led), "m", "fixed LED array "
         "(docs/model.md §6 point lamps): x, y, z of each LED in frame_id, flattened (3 per LED; "
         "default: a ring of 8, radius 6 cm, 6 cm up); change its length together with leds.lit",
         kind=FLOATS, low=-1e6, high=1e6, size=3 * MAX_LEDS),
    Spec("leds.intensities", (0.01,), "W/sr", "intensity I of each LED (irradiance I/d² at "
         "distance d), one per LED or one for all", kind=FLOATS, low=0.0, high=1e12,
         size=MAX_LEDS),
    Spec("leds.lit", (False,) * len(LED_RING), "-", "which LEDs are lit, one per LED (switch them "
         "at runtime; all off = the far light alone)", kind=BOOLS, size=MAX_LEDS),
    Spec("lamp.intensity", 0.01, "W/sr", "intensity of the movable lamp placed by the "
         "light_position topic (off until the first message; 0 = off)", low=0.0, high=1e12),
    Spec("foxglove_host", "127.0.0.1", "-", "address the Foxglove server listens on (0.0.0.0: "
         "every interface, reachable from other machines)", kind=STR, runtime=False,
         size=MAX_HOST),
    Spec("support_capsule", -1, "-", "moving support: the index of the capsule in "
         "contact.capsules that follows the ~/support_pose topic (its midpoint at the pose's "
         "position, its axis along the pose's z axis, length and radius kept; docs/model.md "
         "§12); -1 = none", kind=INT, low=-1, high=63),
    Spec("tf_nodes", False, "-", "also publish one /tf frame per rod node (shoot_node_0, "
         "shoot_node_1, ... after the namespace), besides shoot_base and shoot_tip (needs "
         "tf2_msgs, as every ROS install has)",
         kind=BOOL, runtime=False),
)

NODE_SPECS: Mapping[str, Spec] = MappingProxyType({s.name: s for s in NODE_PARAMETERS})
CORE_SPECS: Mapping[str, Spec] = MappingProxyType({s.name: s for s in PARAMETERS})

assert not set(NODE_SPECS) & set(CORE_SPECS), "node and core parameter names must not clash"


def all_specs() -> Iterator[Spec]:
    """Every parameter the node declares, node parameters first, then the core table in order."""
    yield from NODE_PARAMETERS
    yield from PARAMETERS


def find_spec(name: str) -> Spec | None:
    """The spec of a node or core parameter, ``None`` if the node does not declare ``name``."""
    return NODE_SPECS.get(name) or CORE_SPECS.get(name)


_NON_EMPTY = ("frame_id", "state_file", "foxglove_host")


def range_text(spec: Spec) -> str:
    """``spec.range_text()``, saying which strings must not be empty."""
    if spec.kind == STR and not spec.choices and spec.name in _NON_EMPTY:
        return f"non-empty string of at most {spec.max_size} characters"
    return spec.range_text()


#: Longest string accepted for a number (``ros2 param set`` sends ``1e-3`` as a string).
_NUMBER_TEXT = 64


def oversize(spec: Spec, value: Any) -> str | None:
    """The refusal of a ROS value too large for ``spec`` (``None`` if not), checked first of
    all, in O(1) (a length), so a huge request is refused before any conversion, copy or
    ``repr`` of it: strings beyond the spec's ``max_size`` (or, for a number or list given as
    text, beyond what its text can take), arrays beyond its ``max_size`` entries (one for a
    scalar), string arrays beyond the spec's characters in all."""
    if isinstance(value, str):
        if spec.kind == STR:
            limit = spec.max_size
        else:
            limit = _NUMBER_TEXT * (spec.max_size or 1) + 2
        if len(value) > limit:
            return (f"parameter '{spec.name}': too long, at most {limit} characters, got "
                    f"{len(value)}: {excerpt(value)}")
        return None
    try:
        n = len(value)
    except TypeError:
        return None
    limit = spec.max_size if spec.kind in (VECTOR3, FLOATS, BOOLS) else 1
    if n > limit:
        return (f"parameter '{spec.name}': too long, at most {limit} "
                f"{'entries' if limit > 1 else 'value'}, got {n}: {excerpt(value)}")
    if n and isinstance(value[0], (str, bytes)):
        chars = sum(len(v) for v in value)
        if chars > (spec.max_size if spec.kind == STR else _NUMBER_TEXT * limit):
            return f"parameter '{spec.name}': too long, {chars} characters: {excerpt(value)}"
    return None


_TINY = sys.float_info.min  # the smallest normal double


def validate_value(spec: Spec, value: Any) -> Any:
    """``spec.validate(value)`` plus the node's rules that a table range cannot express.

    A subnormal number (0 < |x| < 2.2e-308) is refused for every real parameter: no physical
    quantity is that small, and its reciprocal overflows (a rate of 1e-320 Hz).
    """
    value = spec.validate(value)
    if spec.kind == STR and any(ord(c) < 32 or ord(c) == 127 for c in value):
        # a NUL would be cut off by the C string of the ROS message: what you set is not what
        # you get back
        raise ValueError(f"parameter '{spec.name}': must not contain control characters, got "
                         f"{excerpt(value)}")
    if spec.kind in (FLOAT, VECTOR3, FLOATS):
        for x in (value if spec.kind != FLOAT else (value,)):
            if x != 0.0 and abs(x) < _TINY:
                raise ValueError(f"parameter '{spec.name}': {x!r} is subnormal (0 < |x| < "
                                 f"{_TINY:.4g}): use 0 or a normal number")
    if spec.name in _NON_EMPTY and not value.strip():
        raise ValueError(f"parameter '{spec.name}': must not be empty")
    if spec.name == "frame_id" and any(c.isspace() for c in value):
        raise ValueError(f"parameter 'frame_id': must not contain white space, got "
                         f"{excerpt(value)}")
    return value


LED_PARAMETERS = ("leds.positions", "leds.intensities", "leds.lit")


def led_array(values: Mapping[str, Any]):
    """The LED array of the node's values → ``(positions (K, 3), intensities (K,), on (K,))``.

    ``ValueError`` naming the parameter when the lists do not fit together (3 numbers per LED;
    one intensity per LED or one for all; one on/off per LED).
    """
    flat = values["leds.positions"]
    if len(flat) % 3:
        raise ValueError(f"parameter 'leds.positions': 3 numbers (x, y, z) per LED, got "
                         f"{len(flat)} numbers")
    n = len(flat) // 3
    inten = values["leds.intensities"]
    if len(inten) not in (1, n):
        raise ValueError(f"parameter 'leds.intensities': one per LED ({n}) or one for all, got "
                         f"{len(inten)}")
    if len(values["leds.lit"]) != n:
        raise ValueError(f"parameter 'leds.lit': one per LED ({n} in leds.positions), got "
                         f"{len(values['leds.lit'])}")
    try:
        return normalize_lamps(np.reshape(np.array(flat, float), (n, 3)),
                               inten[0] if len(inten) == 1 else np.array(inten),
                               np.array(values["leds.lit"], bool))
    except ValueError as exc:
        raise ValueError(f"parameter 'leds.positions': {exc}") from None


def preset_values(preset: str) -> dict[str, Any]:
    """The core values of ``preset`` that differ from the table defaults.

    ``ValueError`` naming the known presets if ``preset`` is unknown.
    """
    if preset not in PRESETS:
        raise ValueError(f"parameter 'preset': must be one of {{{', '.join(PRESETS)}}}, "
                         f"got {preset!r}")
    params = scenario_params(preset)
    return {k: v for k, v in params.items() if v != DEFAULTS[k]}


def initial_values(preset: str, given: Mapping[str, Any],
                   explicit: Iterable[str] = ()) -> dict[str, Any]:
    """Starting values of the core parameters: table defaults, then the preset, then ``given``.

    A value in ``given`` that equals the table default does not mask the preset unless its
    name is in ``explicit`` (a ``-p``): so a params file listing every default
    (``config/shoot.yaml``) can be combined with ``preset:=...``, and ``-p length:=0.068``
    still wins over the preset. Values in ``given`` must already be validated core values.
    """
    explicit = set(explicit)
    values = dict(DEFAULTS)
    values.update(preset_values(preset))
    for name, value in given.items():
        if name in CORE_SPECS and (value != DEFAULTS[name] or name in explicit):
            values[name] = value
    return values


__all__ = ["NODE_PARAMETERS", "NODE_SPECS", "CORE_SPECS", "PRESETS", "all_specs", "find_spec",
           "preset_values", "initial_values", "validate_value", "range_text", "led_array",
           "LED_PARAMETERS", "oversize", "MAX_LEDS"]
