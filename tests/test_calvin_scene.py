"""CALVIN scene geometry: cameras, block slots per scene, and object boxes against the simulator's own numbers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from oe_data.errors import SourceError
from oe_data.sources.calvin import scene as cs

GEOMETRY_NAMES = {"block_red": "red_block", "block_blue": "blue_block", "block_pink": "pink_block", "table_top": "table"}


@pytest.fixture(scope="module")
def geometry(shared_calvin):
    return json.loads((shared_calvin / "scene_geometry.json").read_text())


def test_static_camera_rebuilds_pybullet_matrices():
    cfg = cs.camera_settings("static")
    cam = cs.static_camera("calvin_scene_A")
    view = cs.look_at(cfg["look_from"], cfg["look_at"], cfg["up_vector"])
    proj = cs.perspective(cfg["fov_deg"], cfg["aspect"], cfg["near"], cfg["far"])
    assert np.abs(view - cam.view).max() < 1e-6  # stored matrices are float32 in pybullet
    assert np.abs(proj - cam.projection).max() < 1e-6
    # The look-at point lands on the image centre; depth there is the camera distance (4.20 m).
    assert np.allclose(cam.project(cfg["look_at"]), (100, 100), atol=1e-3)
    assert cam.depth(cfg["look_at"]) == pytest.approx(np.linalg.norm(np.subtract(cfg["look_from"], cfg["look_at"])), abs=1e-5)


def test_camera_matches_every_scene(sim_mini):
    cams = json.loads((sim_mini / "cameras.json").read_text())["scenes"]
    for scene, c in cams.items():
        view = np.asarray(c["static"]["view_matrix_pybullet_column_major"]).reshape(4, 4).T
        assert np.allclose(cs.static_camera(scene).view, view)


def test_projection_and_boxes_match_simulator_verification(geometry):
    """Anchors and box2d recorded from the real calvin_env for one frame per scene are reproduced."""
    checked = 0
    for scene, s in geometry["scenes"].items():
        frame = s["verification"]["frame"]
        obs = np.asarray(frame["scene_obs"])
        boxes = cs.object_boxes(scene, obs)
        for raw_name, r in frame["results"].items():
            name = GEOMETRY_NAMES.get(raw_name, raw_name)
            uv = cs.project(cs.anchor(scene, obs, name), scene)
            assert np.allclose(uv, r["anchor_px"], atol=0.01), (scene, name)
            if name != "drawer":  # our drawer box keeps only the part in front of the desk (below)
                assert np.allclose(boxes[name].raw, r["box2d_from_facts"], atol=0.01), (scene, name)
            checked += 1
    assert checked == 48


def test_drawer_box_is_its_visible_front(geometry):
    """The whole drawer link sits mostly inside the desk; the box keeps the front and covers the visible mask."""
    for scene, s in geometry["scenes"].items():
        frame = s["verification"]["frame"]
        r = frame["results"]["drawer"]
        box = cs.object_boxes(scene, np.asarray(frame["scene_obs"]))["drawer"]
        mx0, my0, mx1, my1 = r["mask_bbox"]
        full = r["box2d_from_facts"]
        assert box.y0 > full[1] + 20  # far tighter than the link box at the top
        assert box.x0 <= mx0 + 0.5 and box.y0 <= my0 + 1.5 and box.x1 >= mx1 - 1 and box.y1 >= my1 - 1


def test_block_slots_follow_each_scene_order():
    assert cs.block_slots("calvin_scene_A") == {"red": slice(18, 24), "blue": slice(12, 18), "pink": slice(6, 12)}
    assert cs.block_slots("C") == {"red": slice(12, 18), "blue": slice(6, 12), "pink": slice(18, 24)}
    for scene in ("calvin_scene_B", "calvin_scene_D"):
        assert cs.block_slots(scene) == {"red": slice(6, 12), "blue": slice(12, 18), "pink": slice(18, 24)}


def test_remap_scene_obs_to_documented_order():
    obs = np.arange(24, dtype=np.float64)
    a = cs.remap_scene_obs("calvin_scene_A", obs)
    assert np.array_equal(a[:6], obs[:6])
    assert np.array_equal(a[6:12], obs[18:24])  # red first
    assert np.array_equal(a[18:24], obs[6:12])  # pink last
    batch = np.stack([obs, obs + 100])
    assert np.array_equal(cs.remap_scene_obs("calvin_scene_C", batch)[1, 6:12], obs[12:18] + 100)
    assert np.array_equal(cs.remap_scene_obs("calvin_scene_D", obs), obs)


def test_block_sizes_per_scene():
    """Scene-specific block sizes (FACTS 5.3): the red block is big in C, small in B."""
    assert np.allclose(cs.block_half_extents("calvin_scene_C")["red"], (0.04, 0.02, 0.02))
    assert np.allclose(cs.block_half_extents("calvin_scene_B")["red"], (0.02, 0.02, 0.02))
    assert list(cs.block_files("calvin_scene_A")) == ["pink", "blue", "red"]


def test_unknown_scene_and_bad_vectors_are_source_errors():
    with pytest.raises(SourceError, match="unknown CALVIN scene 'calvin_scene_E'"):
        cs.block_slots("calvin_scene_E")
    with pytest.raises(SourceError, match=r"scene_obs must have shape \(24,\)"):
        cs.object_boxes("calvin_scene_D", np.zeros(23))


def test_canonical_names():
    assert set(cs.CALVIN_OBJECTS) >= {"red_block", "blue_block", "pink_block", "drawer", "slider", "lightbulb", "led", "switch", "button"}
    assert cs.canonical_object("block_red") == "red_block"
    assert cs.canonical_object("Sliding door") == "slider"
    assert cs.canonical_object("cup") is None


def test_border_cut_lightbulb_in_a_and_d_only():
    """The bulb sits at the top border in A and D (its top is about 5 px above the image)."""
    obs = np.zeros(24)
    for scene, cut in (("A", True), ("B", False), ("C", False), ("D", True)):
        box = cs.object_boxes(scene, obs)["lightbulb"]
        assert cs.cut_by_border(box) is cut
        assert box.y0 >= 0 and box.visible
    # A block pushed far off the table is outside the image: zero area, not visible.
    far = np.zeros(24)
    far[6:9] = (3.0, 3.0, 0.46)
    box = cs.object_boxes("D", far)["red_block"]
    assert box.area == 0 and not box.visible and box.clipped


def test_block_behind_door(geometry):
    """D's designated frame has the pink block behind the door (the simulator's segmentation shows none of it)."""
    frame = geometry["scenes"]["calvin_scene_D"]["verification"]["frame"]
    obs = np.asarray(frame["scene_obs"])
    assert frame["results"]["block_pink"]["mask_bbox"] is None
    assert cs.block_behind_door("calvin_scene_D", obs, "pink")
    boxes = cs.object_boxes("calvin_scene_D", obs)
    assert boxes["pink_block"].hidden and not boxes["pink_block"].visible
    assert not boxes["red_block"].hidden and not boxes["blue_block"].hidden
    # Sliding the door to the other side uncovers it.
    opened = obs.copy()
    opened[0] = 0.28 if obs[0] < 0.14 else 0.0
    assert not cs.block_behind_door("calvin_scene_D", opened, "pink")


def test_gripper_overlap():
    robot = np.zeros(15)
    robot[:6] = (0.1, -0.1, 0.5, np.pi, 0.0, 1.5)
    grip = cs.gripper_box(robot, "D")
    tcp = cs.project(robot[:3], "D")
    assert grip.x0 < tcp[0] < grip.x1 and grip.y0 < tcp[1] < grip.y1
    hand = cs.project(robot[:3] + (0, 0, 0.1), "D")
    assert hand[1] < tcp[1] and grip.y0 < hand[1]  # the hand is above the tcp, inside the box
    obs = np.zeros(24)
    obs[6:9] = (0.1, -0.1, 0.46)  # red block right under the tcp
    obs[12:15] = (-0.3, -0.1, 0.46)
    boxes = cs.object_boxes("D", obs, robot)
    assert boxes["red_block"].gripper_overlap == pytest.approx(1.0)
    assert boxes["blue_block"].gripper_overlap == 0.0
    assert cs.gripper_overlap(boxes["red_block"], robot, "D") == pytest.approx(1.0)
    assert cs.object_boxes("D", obs)["red_block"].gripper_overlap is None


def test_gripper_camera_looks_at_what_is_under_the_tcp():
    robot = np.zeros(15)
    robot[:6] = (0.05, -0.1, 0.6, np.pi, 0.0, 1.5)
    cam = cs.gripper_camera(robot)
    uv = cam.project(np.array([0.05, -0.1, 0.46]))  # 14 cm below the fingertips
    assert 0 < uv[0] < 84 and 0 < uv[1] < 84
    assert cam.depth(np.array([0.05, -0.1, 0.46])) > 0
