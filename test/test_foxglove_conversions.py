"""The Foxglove scene, tip and diagnostics messages, decoded from their own schemas (no server)."""

import json

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="foxglove-sdk (requirements.txt) is not installed")
pytest.importorskip("google.protobuf", reason="protobuf (requirements.txt) is not installed")

from foxglove.messages import Point3InFrame, SceneUpdate  # noqa: E402

from foxglove_helpers import decode_protobuf
from morphorod_core.parameters import ShootParams
from morphorod_core.shoot import Shoot
from morphorod_ros import foxglove_conversions as fc
from ros_helpers import ROOT


def decoded(msg, cls):
    schema = cls.get_schema()
    assert schema.encoding == "protobuf"
    return decode_protobuf(schema.name, bytes(schema.data), msg.encode())


def rotate_x(q):
    """World image of +x under the quaternion message ``q``."""
    return fc.rotation_matrices([[q.x, q.y, q.z, q.w]])[0][:, 0]


@pytest.fixture(scope="module")
def bent_shoot():
    shoot = Shoot(ShootParams(**{"gravitropism.sensitivity": 0.0,
                                 "perturbation.tip_force": (2e-5, 0.0, 0.0)}), n_elements=24)
    shoot.advance(600.0)
    return shoot


def scene_of(shoot, light=(1.0, 0.0, 0.0), width=1e-3, frame="world", t=None):
    msg = fc.scene_update(shoot.t if t is None else t, shoot.positions, shoot.quaternions,
                          shoot.curvature, width, light, frame)
    return decoded(msg, SceneUpdate)


def entity(scene, name):
    (found,) = [e for e in scene.entities if e.id == name]
    return found


def test_centreline_is_the_node_positions_with_the_stem_width(bent_shoot):
    scene = scene_of(bent_shoot, width=1.2e-3, frame="greenhouse", t=5400.25)
    shoot = entity(scene, "shoot")
    assert shoot.frame_id == "greenhouse"
    assert (shoot.timestamp.seconds, shoot.timestamp.nanos) == (5400, 250_000_000)
    (line,) = shoot.lines
    assert line.type == 0  # LINE_STRIP
    assert line.thickness == 1.2e-3 and not line.scale_invariant
    points = np.array([[p.x, p.y, p.z] for p in line.points])
    assert np.array_equal(points, bent_shoot.positions)  # exact: doubles all the way
    assert len(line.colors) == len(points)
    assert shoot.texts[0].text == "t = 1.50 h"


def test_colour_follows_bending_curvature(bent_shoot):
    kappa = fc.node_bending_curvature(bent_shoot.curvature)
    assert kappa.shape == (bent_shoot.n_elements + 1,)
    (line,) = entity(scene_of(bent_shoot), "shoot").lines
    colors = np.array([[c.r, c.g, c.b, c.a] for c in line.colors])
    length = np.sum(np.linalg.norm(np.diff(bent_shoot.positions, axis=0), axis=1))
    assert np.allclose(colors, fc.curvature_colors(kappa, fc.YELLOW_TURN / length), atol=1e-7)
    # the tip load bends the base most and leaves the tip straight: base yellow-red, tip green
    assert kappa[0] > 10 * kappa[-1]
    assert np.linalg.norm(colors[-1] - fc.STRAIGHT_COLOR) < np.linalg.norm(colors[0] -
                                                                         fc.STRAIGHT_COLOR)
    straight = fc.curvature_colors(np.zeros(3), 1.0)
    assert np.allclose(straight, fc.STRAIGHT_COLOR)
    assert np.allclose(fc.curvature_colors(np.array([2.0]), 2.0), [fc.HALF_COLOR])
    assert np.allclose(fc.curvature_colors(np.array([1e12]), 1.0), [fc.BENT_COLOR], atol=1e-9)


def test_light_arrow_points_at_the_tip_from_the_light(bent_shoot):
    direction = np.array([0.0, -2.0, 1.0]) / np.sqrt(5.0)
    (arrow,) = entity(scene_of(bent_shoot, light=direction), "light").arrows
    assert np.allclose(rotate_x(arrow.pose.orientation), -direction, atol=1e-12)
    tail = np.array([arrow.pose.position.x, arrow.pose.position.y, arrow.pose.position.z])
    head_end = tail - direction * (arrow.shaft_length + arrow.head_length)
    gap = head_end - bent_shoot.tip
    assert np.allclose(np.cross(gap, direction), 0.0, atol=1e-12) and gap @ direction > 0
    assert not entity(scene_of(bent_shoot, light=None), "light").arrows  # darkness: no arrow


def test_base_frame_shows_the_directors_at_the_base():
    tilted = Shoot(ShootParams(base_direction=(1.0, 0.0, 1.0)), n_elements=8)
    base = entity(scene_of(tilted), "base")
    axes = fc.rotation_matrices(tilted.quaternions[:1])[0]
    assert len(base.arrows) == 3
    for k, arrow in enumerate(base.arrows):
        assert np.allclose(rotate_x(arrow.pose.orientation), axes[:, k], atol=1e-12)
        assert (arrow.color.r, arrow.color.g, arrow.color.b) == pytest.approx(
            fc.AXIS_COLORS[k][:3])
    assert np.allclose(axes[:, 2], np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0))


@pytest.mark.parametrize("v", [(1, 0, 0), (-1, 0, 0), (0, 0, -1), (0.3, -0.2, 0.9), (-1, 1e-9, 0)])
def test_quaternion_x_to(v):
    q = fc.quaternion_x_to(v)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert np.allclose(fc.rotation_matrices([q])[0][:, 0], np.array(v) / np.linalg.norm(v),
                       atol=1e-9)


def test_bad_input_is_refused_by_name(bent_shoot):
    p, q, u = bent_shoot.positions, bent_shoot.quaternions, bent_shoot.curvature
    with pytest.raises(ValueError, match="positions contains non-finite"):
        fc.scene_update(0.0, np.where(p > 0.03, np.nan, p), q, u, 1e-3, None, "world")
    with pytest.raises(ValueError, match="quaternions"):
        fc.scene_update(0.0, p, q[:-1], u, 1e-3, None, "world")
    with pytest.raises(ValueError, match="curvature elements"):
        fc.scene_update(0.0, p, q, u[:-1], 1e-3, None, "world")
    with pytest.raises(ValueError, match="width"):
        fc.scene_update(0.0, p, q, u, 0.0, None, "world")
    with pytest.raises(ValueError, match="plant time"):
        fc.scene_update(-1.0, p, q, u, 1e-3, None, "world")
    with pytest.raises(ValueError, match="non-zero"):
        fc.quaternion_x_to((0, 0, 0))


def test_tip_and_diagnostics():
    tip = decoded(fc.tip_point(7.5, (1e-3, -2e-3, 0.07), "world"), Point3InFrame)
    assert (tip.point.x, tip.point.y, tip.point.z) == (1e-3, -2e-3, 0.07)
    assert (tip.timestamp.seconds, tip.timestamp.nanos, tip.frame_id) == (7, 500_000_000, "world")
    msg = fc.diagnostics_message(3600.0, 1, "falling behind", {
        "real_time_factor": np.float64(512.5), "n_elements": np.int64(130), "paused": False,
        "light": "dark", "solver_residual": float("nan")})
    assert json.loads(json.dumps(msg, allow_nan=False)) == {
        "timestamp": {"sec": 3600, "nsec": 0}, "level": 1, "message": "falling behind",
        "real_time_factor": 512.5, "n_elements": 130, "paused": False, "light": "dark",
        "solver_residual": None}
    schema = fc.diagnostics_schema()["properties"]
    assert schema["real_time_factor"] == {"type": ["number", "null"]}
    assert schema["n_elements"] == {"type": "integer"} and schema["paused"] == {"type": "boolean"}
    assert schema["solver_iterations"] == {"type": ["integer", "string"]}


def _strings(obj):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield k
            yield from _strings(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _strings(v)
    elif isinstance(obj, str):
        yield obj


def test_shipped_layout_is_the_generated_one_and_names_the_channels():
    shipped = json.loads((ROOT / "config" / "foxglove_layout.json").read_text())
    assert shipped == json.loads(fc.layout().to_json()), "run scripts/gen_docs.py"
    content = shipped["content"]
    panels = [item["content"] for item in content["items"]]
    assert panels[0]["panelType"] == "ThreeDee"  # opens on the 3D view
    assert "/scene" in panels[0]["config"]["topics"]
    plots = [item["content"] for item in panels[1]["items"]]
    top, height = plots[0]["config"], plots[1]["config"]
    assert top["xAxisVal"] == "custom" and top["xAxisPath"]["value"] == "/tip.point.x"
    assert top["paths"][0]["value"] == "/tip.point.y"
    assert height["xAxisVal"] == "timestamp" and height["paths"][0]["value"] == "/tip.point.z"
    topics = {s.split(".")[0] for s in _strings(shipped) if s.startswith("/")}
    assert topics == {"/scene", "/tip", "/diagnostics"}
    assert fc.channel_topic("/lab1/", "tip") == "/lab1/tip" and fc.channel_topic("/", "tip") == "/tip"


def test_diagnostics_level_of_rclpy_is_a_byte():
    from diagnostic_msgs.msg import DiagnosticStatus
    assert fc.diagnostics_message(0.0, DiagnosticStatus.ERROR, "x", {})["level"] == 2


def test_scene_draws_the_point_lamps_lit_and_dark(bent_shoot):
    lamps = (np.array([[0.05, 0.0, 0.05], [0.0, 0.05, 0.05]]), [True, False])
    msg = fc.scene_update(bent_shoot.t, bent_shoot.positions, bent_shoot.quaternions,
                          bent_shoot.curvature, 1e-3, None, "world", lamps=lamps)
    spheres = entity(decoded(msg, SceneUpdate), "lamps").spheres
    assert [(s.pose.position.x, s.pose.position.y) for s in spheres] == [(0.05, 0.0), (0.0, 0.05)]
    assert spheres[0].color.r == pytest.approx(fc.LIGHT_COLOR[0])
    assert spheres[1].color.a == pytest.approx(fc.LAMP_OFF_COLOR[3])
    assert not entity(scene_of(bent_shoot), "lamps").spheres  # no lamps given: none drawn
    with pytest.raises(ValueError, match="2 lamp positions but 1"):
        fc.scene_update(0.0, bent_shoot.positions, bent_shoot.quaternions, bent_shoot.curvature,
                        1e-3, None, "world", lamps=(lamps[0], [True]))



def test_obstacles_and_contact_arrows_in_the_scene(bent_shoot):
    """§12 in the 3D view: the obstacles' solids and the contact forces, the ROS markers' twins;
    without them the two entities are empty, so removed obstacles vanish."""
    from morphorod_ros import contact_conversions as cc
    shapes = cc.obstacle_shapes(0.0, [(0.0, -0.05, 0.0, 0.0, 1.0, 0.0)],
                                [(0.02, 0.0, 0.0, 0.02, 0.0, 0.1, 0.004)])
    arrows = cc.contact_arrows({"points": [[0.0, 0.0, 0.001]], "normals": [[0.0, 0.0, 1.0]],
                                "forces": [2e-3], "kinds": ["plane"]})
    msg = fc.scene_update(bent_shoot.t, bent_shoot.positions, bent_shoot.quaternions,
                          bent_shoot.curvature, 1e-3, None, "world", obstacles=shapes,
                          contacts=arrows)
    scene = decoded(msg, SceneUpdate)
    obstacles = entity(scene, "obstacles")
    (cyl,) = obstacles.cylinders
    assert (cyl.pose.position.x, cyl.pose.position.z) == pytest.approx((0.02, 0.05))
    assert (cyl.size.x, cyl.size.z) == pytest.approx((0.008, 0.1))
    assert [s.pose.position.z for s in obstacles.spheres] == pytest.approx([0.0, 0.1])
    assert len(obstacles.cubes) == 2  # the ground and the wall
    (arrow,) = entity(scene, "contacts").arrows
    q = arrow.pose.orientation
    assert rotate_x(q) == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)  # along the normal
    assert arrow.shaft_length + arrow.head_length == pytest.approx(cc.FORCE_SCALE * 2e-3)
    bare = scene_of(bent_shoot)
    assert not entity(bare, "obstacles").cylinders and not entity(bare, "contacts").arrows
