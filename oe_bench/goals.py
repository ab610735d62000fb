"""Goal states of a chain: the state after each subtask, composed from the state before it (no simulator needed).

Articulated objects take their post-task values. Blocks and the robot come from the end of a real
demonstration of the task, placed relative to what the block ends on or in: lifted in the gripper (world pose,
the robot base never moves), in the drawer (relative to the drawer), in the sliding cabinet (its shelf slot),
on another block (relative to it), or pushed / rotated / unstacked (the demo's displacement applied to the block).
States are in the evaluation's terms: scene D, block slots red, blue, pink. `to_scene` maps one onto another scene.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from oe_bench.build_config import EVAL_SCENE
from oe_bench.initial_state import BLOCK_SLOTS, DRAWER_OPEN, SLIDER_LEFT_OPEN, SLIDER_POSITIONS, SWITCH_UP, TABLE_POSITIONS
from oe_bench.tasks import BLOCKS, apply_task
from oe_data.sources.calvin import scene as calvin_scene

TABLE_Z = TABLE_POSITIONS[0][2]  # block centre height CALVIN's reset uses for blocks on the table
# Articulated tasks: scene_obs index -> value after the task (scene D joint values; to_scene rescales the slider).
ARTICULATED = {
    "move_slider_left": {0: SLIDER_LEFT_OPEN},
    "move_slider_right": {0: 0.0},
    "open_drawer": {1: DRAWER_OPEN},
    "close_drawer": {1: 0.0},
    "turn_on_lightbulb": {3: SWITCH_UP, 4: 1.0},
    "turn_off_lightbulb": {3: 0.0, 4: 0.0},
    "turn_on_led": {5: 1.0},
    "turn_off_led": {5: 0.0},
}
# Block tasks: what the moved block ends relative to (PLACEMENTS documents each rule).
PLACEMENTS = {
    "gripper": "lifted: block and robot at the demo's end pose (world frame; the robot base is the same in every scene)",
    "shift": "pushed / rotated / unstacked: the demo's horizontal displacement and rotation applied to the block's "
             "pose before (an unstacked block goes down to the table's height)",
    "slider": "in the sliding cabinet: the shelf slot the door side names, with the demo's end orientation",
    "drawer": "in the drawer: the demo's end pose relative to the drawer front, moved with the chain's drawer",
    "block": "stacked: the demo's end pose relative to the block below it, put on the chain's bottom block",
}


def placement(task: str) -> str | None:
    """The PLACEMENTS rule of a block task; None for an articulated one."""
    if task in ARTICULATED:
        return None
    if task.startswith("lift_"):
        return "gripper"
    if task in ("place_in_drawer", "push_into_drawer"):
        return "drawer"
    return {"place_in_slider": "slider", "stack_block": "block"}.get(task, "shift")


@dataclass(frozen=True)
class ChainState:
    """The simulator state (scene D terms) and the symbolic state of a chain at one point."""

    robot_obs: np.ndarray  # (15,)
    scene_obs: np.ndarray  # (24,) red, blue, pink
    symbolic: Mapping[str, object]


@dataclass(frozen=True)
class DemoState:
    """Start and end of a real demonstration, block slots already in red, blue, pink order."""

    scene: str
    start_scene_obs: np.ndarray
    end_robot_obs: np.ndarray
    end_scene_obs: np.ndarray

    def moved_block(self) -> str:
        """The block the demo moved most."""
        moves = [np.linalg.norm(self.end_scene_obs[s:s + 3] - self.start_scene_obs[s:s + 3]) for s in _slots()]
        return BLOCKS[int(np.argmax(moves))]


def demo_state(scene: str, start_scene_obs, end_robot_obs, end_scene_obs) -> DemoState:
    """A DemoState from recorded vectors in `scene`'s own slot order."""
    return DemoState(scene, calvin_scene.remap_scene_obs(scene, start_scene_obs), np.asarray(end_robot_obs, float),
                     calvin_scene.remap_scene_obs(scene, end_scene_obs))


def _slots() -> list[int]:
    return [BLOCK_SLOTS[b] for b in BLOCKS]


def moved_block(task: str, before: Mapping[str, object], after: Mapping[str, object]) -> str | None:
    """The block a block task moves: named by the task, else the grasped / stacked-top / changed one."""
    for block in BLOCKS:
        if f"_{block}_" in f"_{task}_":
            return block
    if task in ("push_into_drawer", "unstack_block"):
        changed = [b for b in BLOCKS if before[b] != after[b] and after[b] in ("drawer", "table")]
        tops = [b for b in changed if before[b] in ("table", "stacked_top")]
        return tops[0] if tops else None
    grasped = [b for b in BLOCKS if before[b] == "grasped"]
    return grasped[0] if grasped else None


def compose(task: str, before: ChainState, demo: DemoState | None) -> tuple[ChainState, dict] | None:
    """The state after `task` from the state before it; None when a block task has no demonstration."""
    after_sym = apply_task(before.symbolic, task)
    robot = demo.end_robot_obs.copy() if demo is not None else before.robot_obs.copy()
    scene = before.scene_obs.copy()
    record: dict = {"method": "composed", "robot": "demo-end" if demo is not None else "state-before"}
    if task in ARTICULATED:
        for index, value in ARTICULATED[task].items():
            scene[index] = value
        record["objects"] = "articulated post-task values"
        return ChainState(robot, scene, after_sym), record
    if demo is None:
        return None
    block = moved_block(task, before.symbolic, after_sym)
    rule = placement(task)
    slot = BLOCK_SLOTS[block]
    scene[slot:slot + 6] = _place(rule, block, before, demo, after_sym)
    record.update({"block": block, "placement": rule})
    return ChainState(robot, scene, after_sym), record


def _place(rule: str, block: str, before: ChainState, demo: DemoState, after_sym: Mapping[str, object]) -> np.ndarray:
    own = BLOCK_SLOTS[demo.moved_block()]
    start, end = demo.start_scene_obs[own:own + 6], demo.end_scene_obs[own:own + 6]
    pose = before.scene_obs[BLOCK_SLOTS[block]:BLOCK_SLOTS[block] + 6]
    if rule == "gripper":
        return end.copy()
    if rule == "shift":
        turn = Rotation.from_euler("xyz", end[3:]) * Rotation.from_euler("xyz", start[3:]).inv()
        # Only the horizontal move: the block stays on what it stood on (block sizes differ between scenes).
        moved = pose[:3] + np.array([end[0] - start[0], end[1] - start[1], 0.0])
        if after_sym[block] == "table" and before.symbolic[block] == "stacked_top":
            moved[2] = TABLE_Z
        return np.concatenate([moved, (turn * Rotation.from_euler("xyz", pose[3:])).as_euler("xyz")])
    if rule == "slider":
        return np.concatenate([SLIDER_POSITIONS[str(after_sym[block])], end[3:]])
    if rule == "drawer":
        front = _drawer_front(demo.scene, demo.end_scene_obs)
        return np.concatenate([_drawer_front(EVAL_SCENE, before.scene_obs) + end[:3] - front, end[3:]])
    bottom = next(b for b in BLOCKS if after_sym[b] == "stacked_bottom")
    below = min((b for b in BLOCKS if BLOCK_SLOTS[b] != own),
                key=lambda b: np.linalg.norm(demo.end_scene_obs[BLOCK_SLOTS[b]:BLOCK_SLOTS[b] + 2] - end[:2]))
    base = BLOCK_SLOTS[below]
    target = before.scene_obs[BLOCK_SLOTS[bottom]:BLOCK_SLOTS[bottom] + 3]
    return np.concatenate([target + end[:3] - demo.end_scene_obs[base:base + 3], end[3:]])


def _drawer_front(scene: str, scene_obs_rbp: np.ndarray) -> np.ndarray:
    """Minimum corner of the drawer link (its joint value is scene_obs[1] whatever the slot order)."""
    return calvin_scene.object_aabb(scene, scene_obs_rbp, "drawer")[0]


def to_scene(state: ChainState, scene: str) -> np.ndarray:
    """The state's scene_obs mapped onto `scene`: its slider range, its cabinet and drawer, its block slot order."""
    obs = state.scene_obs.copy()
    if scene != EVAL_SCENE:
        upper_d = calvin_scene.joint_limits(EVAL_SCENE, "slider")[1]
        obs[0] = state.scene_obs[0] / upper_d * calvin_scene.joint_limits(scene, "slider")[1]
        zero = np.zeros(24)
        shelf = calvin_scene.object_aabb(scene, zero, "slider")[0] - calvin_scene.object_aabb(EVAL_SCENE, zero, "slider")[0]
        drawer = _drawer_front(scene, state.scene_obs) - _drawer_front(EVAL_SCENE, state.scene_obs)
        for block in BLOCKS:
            place = str(state.symbolic[block])
            shift = shelf if place.startswith("slider") else drawer if place == "drawer" else None
            if shift is not None:
                obs[BLOCK_SLOTS[block]:BLOCK_SLOTS[block] + 3] += shift
    out = obs.copy()
    for colour, sl in calvin_scene.block_slots(scene).items():
        src = BLOCK_SLOTS[f"{colour}_block"]
        out[sl] = obs[src:src + 6]
    return out
