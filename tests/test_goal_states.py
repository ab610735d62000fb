"""VGR goal states: composed from the chain, rendered in calvin_env, accepted by CALVIN's own oracle."""

from __future__ import annotations

import numpy as np
import pytest

from oe_bench import goals, sim_render
from oe_bench.build import BuildConfig, build_suite
from oe_bench.goal_check import check_goals
from oe_bench.initial_state import SLIDER_LEFT_OPEN, initial_env_state
from oe_bench.sim_render import CameraMove, SimRenderer, draw_move, moved_pose
from oe_bench.suite import open_suite, suite_info
from oe_data import images
from oe_data.errors import ConfigError
from oe_data.sources.calvin import scene as calvin_scene

# calvin_env and ../shared: skipped without them, failed instead in CI (tests/conftest.py `missing`).
pytestmark = [pytest.mark.sim, pytest.mark.usefixtures("calvin_env_installed")]
# The first 30 chains hold every composable goal calvin_sim_mini allows more than once: articulated tasks,
# lift_red_block_table (lifted in the gripper) and push_blue_block_left (shifted), demos from scenes A and D.
N = 30
D = "calvin_scene_D"
OTHER = {"calvin_scene_A", "calvin_scene_B", "calvin_scene_C"}


@pytest.fixture
def sim(sim_mini):
    renderer = SimRenderer(sim_mini)
    yield renderer
    renderer.close()  # later tests in this process build their envs as in a fresh one


@pytest.fixture(scope="module")
def vgr_suites(sim_mini, tmp_path_factory):
    root = tmp_path_factory.mktemp("vgr")
    for level in ("base", "hard"):
        build_suite(sim_mini, root / level, BuildConfig(level=level, num_sequences=N, subsets=("vgr",),
                                                        allow_fallback=True))
    return root


def test_every_goal_is_accepted_by_calvins_oracle(vgr_suites, sim_mini):
    for level in ("base", "hard"):
        s = open_suite(vgr_suites / level)
        checks = check_goals(s, sim_mini)
        rejected = [c for c in checks if not c.accepted]
        assert not rejected, rejected
        tasks = {c.task for c in checks}
        assert {"lift_red_block_table", "push_blue_block_left", "open_drawer", "turn_on_led"} <= tasks
        assert {c.scene for c in checks} == ({D} if level == "base" else {D} | OTHER)
        composed = sum(sub.goal_scene_obs is not None for r in s.sequences("vgr") for sub in r.subtasks)
        assert len({(c.sequence_id, c.position) for c in checks}) == composed >= 60


def test_goals_show_the_chains_state_after_the_subtask(vgr_suites):
    s = open_suite(vgr_suites / "base")
    for r in s.sequences("vgr"):
        before = r.scene_obs
        for sub in r.subtasks:
            if sub.goal_scene_obs is None:
                assert sub.goal_robot_obs is None and sub.provenance["fallback"] == "lang"
                break  # the blocks' state is unknown from here: later goals are only articulated
            goal = sub.goal_scene_obs
            assert sub.goal_robot_obs.shape == (15,) and goal.shape == (24,)
            if sub.task == "move_slider_left":
                assert goal[0] == SLIDER_LEFT_OPEN and before[0] == 0.0
            if sub.task in goals.ARTICULATED:  # only the articulated object changes
                changed = set(np.flatnonzero(goal != before))
                assert changed <= set(goals.ARTICULATED[sub.task]), (sub.task, changed)
            if sub.task == "lift_red_block_table":
                assert goal[8] > before[8] + 0.05 and sub.provenance["goal"]["placement"] == "gripper"
            before = goal
    # Sequence 5 starts with push_blue_block_left: the blue block moves left by the demo's displacement.
    row = s.sequence(5, "vgr")
    first, scene = row.subtasks[0], row.scene_obs
    assert first.task == "push_blue_block_left" and first.goal_scene_obs[12] < scene[12] - 0.1
    np.testing.assert_array_equal(first.goal_scene_obs[[6, 7, 8, 14, 18, 19, 20]], scene[[6, 7, 8, 14, 18, 19, 20]])


def test_goal_images_are_renders_of_the_goal_states(vgr_suites, sim):
    base, hard = open_suite(vgr_suites / "base"), open_suite(vgr_suites / "hard")
    checked = 0
    for seq_id in (0, 4, 5):
        b_row, h_row = base.sequence(seq_id, "vgr"), hard.sequence(seq_id, "vgr")
        symbolic = dict(b_row.initial_state)
        for b, h in zip(b_row.subtasks, h_row.subtasks):
            symbolic = goals.apply_task(symbolic, b.task)
            if b.goal_scene_obs is None or h.goal_scene_obs is None:
                continue
            p = h.provenance
            assert b.provenance["scene"] == D and b.provenance["camera_move"] == CameraMove().to_dict()
            assert p["scene"] in OTHER and not CameraMove(**p["camera_move"]).is_identity
            state = goals.ChainState(b.goal_robot_obs, b.goal_scene_obs, symbolic)
            truth = sim.render(D, state.robot_obs, state.scene_obs)
            assert b.images[0] == images.encode(truth, "jpeg", 95)  # that very render, re-rendered identically
            hstate = goals.ChainState(h.goal_robot_obs, h.goal_scene_obs, symbolic)
            htruth = sim.render(p["scene"], hstate.robot_obs, goals.to_scene(hstate, p["scene"]),
                                CameraMove(**p["camera_move"]))
            assert h.images[0] == images.encode(htruth, "jpeg", 95)
            got_base, got_hard = truth.astype(int), htruth.astype(int)
            assert np.abs(got_hard - got_base).mean() > 15  # another scene and viewpoint
            checked += 1
    assert checked >= 3


def test_a_recorded_frame_re_renders_from_its_state(sim_mini, sim):
    # The renderer is the dataset's own camera: a recorded validation frame comes back nearly pixel-identical.
    frame = np.load(sim_mini / "validation" / "episode_0000000.npz")
    got = sim.render(D, frame["robot_obs"], frame["scene_obs"]).astype(int)
    assert np.abs(got - frame["rgb_static"]).mean() < 0.5


def test_camera_moves_orbit_the_look_at_point():
    eye, at, up = np.array([2.87, -2.17, 2.56]), np.array([-0.03, -0.03, 0.39]), np.array([0.40, 0.23, 0.89])
    rng = np.random.default_rng(1)
    for _ in range(20):
        move = draw_move(rng)
        e, t, u = moved_pose(eye, at, up, move)
        np.testing.assert_allclose(np.linalg.norm(e - t), np.linalg.norm(eye - at) * move.distance_scale)
        # The up vector turns with the eye: its angle to the view axis is kept.
        np.testing.assert_allclose(np.dot(u, e - t) / np.linalg.norm(e - t), np.dot(up, eye - at) / np.linalg.norm(eye - at))
        azimuth = np.degrees(np.arctan2((e - t)[1], (e - t)[0]) - np.arctan2((eye - at)[1], (eye - at)[0]))
        assert abs(abs(azimuth) - abs(move.azimuth_deg)) < 1e-6 and 8 <= abs(move.azimuth_deg) <= 20


def test_states_map_onto_each_scenes_fixtures_and_slot_order():
    robot, scene = initial_env_state({"led": 0, "lightbulb": 1, "slider": "left", "drawer": "open",
                                      "red_block": "slider_right", "blue_block": "table", "pink_block": "table"})
    state = goals.ChainState(robot, scene, {"slider": "left", "drawer": "open", "red_block": "slider_right",
                                            "blue_block": "table", "pink_block": "table"})
    for name in ("calvin_scene_A", "calvin_scene_B", "calvin_scene_C"):
        mapped = calvin_scene.remap_scene_obs(name, goals.to_scene(state, name))  # back to red, blue, pink
        upper = calvin_scene.joint_limits(name, "slider")[1]
        assert mapped[0] == pytest.approx(upper) and mapped[1] == scene[1] and mapped[3:6].tolist() == scene[3:6].tolist()
        np.testing.assert_array_equal(mapped[12:24], scene[12:24])  # table blocks keep their world pose
        zero = np.zeros(24)
        shelf = calvin_scene.object_aabb(name, zero, "slider")[0][0] - calvin_scene.object_aabb(D, zero, "slider")[0][0]
        assert mapped[6] == pytest.approx(scene[6] + shelf)  # the cabinet block moves with that scene's cabinet


def test_without_calvin_env_build_says_so_and_fallback_marks_goals_approximate(sim_mini, tmp_path, monkeypatch):
    monkeypatch.setattr(sim_render, "sim_available", lambda: False)
    with pytest.raises(ConfigError) as err:
        build_suite(sim_mini, tmp_path / "x", BuildConfig(num_sequences=3, subsets=("vgr",)))
    line = err.value.line()
    assert "\n" not in line and "goal rendering needs calvin_env" in line and "--allow-fallback" in line
    build_suite(sim_mini, tmp_path / "y", BuildConfig(num_sequences=3, subsets=("lang", "vgr"), allow_fallback=True))
    s = open_suite(tmp_path / "y")
    approximate = 0
    for r in s.sequences("vgr"):
        for sub in r.subtasks:
            assert sub.goal_scene_obs is None
            if sub.images:
                assert sub.provenance["goal"] == {"method": "dataset-frame", "approximate": True}
                approximate += 1
    assert approximate and suite_info(s)["approximate_goals"] == {"vgr": approximate}
    # lang needs no simulator at all.
    build_suite(sim_mini, tmp_path / "z", BuildConfig(num_sequences=2, subsets=("lang",)))
