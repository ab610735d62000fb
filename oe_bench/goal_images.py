"""VGR rows: each subtask's goal state composed from the chain's state before it and rendered in calvin_env."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oe_bench import goals
from oe_bench.demos import Demo
from oe_bench.goal_check import achieved
from oe_bench.kit import Kit, draw_demo
from oe_bench.sequences import EvalSequence
from oe_bench.sim_render import EVAL_SCENE, CameraMove, draw_move
from oe_bench.tasks import EVAL_SENTENCES, apply_task
from oe_data.subsets import lang, vgr
from oe_data.records import Segment

SCENE_STREAM = 7  # rng stream of a chain's render scene, apart from the per-subtask streams
# Why a VGR subtask has no composed goal (with --allow-fallback), recorded in its provenance.
GOAL_FALLBACKS = {
    "dataset-frame": "calvin_env is not installed: the last frame of a window of the task (approximate: it need "
                     "not show the chain's state)",
    "lang": "a block task without any demonstration in the source, or after one in the same chain (the blocks' "
            "state is unknown), or a composed goal CALVIN's oracle rejects in every scene: CALVIN's evaluation "
            "sentence as text",
}


@dataclass
class GoalChain:
    """The chain's state before the next subtask, and where its goals are rendered."""

    state: goals.ChainState
    scene: str
    exact: bool = True  # False once a block task could not be composed: block poses are then unknown


def start_chain(kit: Kit, seq: EvalSequence, robot_obs: np.ndarray, scene_obs: np.ndarray) -> GoalChain:
    """The chain at CALVIN's reset state; hard draws one of its scenes per chain."""
    scenes = kit.level.render_scenes
    pick = np.random.default_rng([kit.config.seed, seq.index, SCENE_STREAM]).integers(len(scenes))
    return GoalChain(goals.ChainState(robot_obs, scene_obs, dict(seq.initial_state)), scenes[int(pick)])


def _pick_demo(kit: Kit, task: str, scene: str, rng: np.random.Generator) -> tuple[Demo | None, dict]:
    """A demo of the task (an articulated task's robot only from the render scene, where its fixtures are)."""
    resolved = kit.demos.get(task)
    record: dict = {}
    demos = list(resolved.demos) if resolved is not None else []
    if goals.placement(task) is None:
        demos = [d for d in demos if d.scene == scene]
    elif resolved is not None and resolved.fallback:
        record["fallback"] = resolved.fallback
    if not demos:
        return None, record
    demo = demos[int(rng.integers(len(demos)))]
    record["demo"] = demo.provenance()
    return demo, record


def vgr_row(kit: Kit, task: str, rng: np.random.Generator,
            chain: GoalChain) -> tuple[tuple[Segment, ...], dict, goals.ChainState | None]:
    """The instruction, provenance and goal state of one VGR subtask; advances `chain` past it."""
    if kit.sim is None:
        return (*_frame_goal(kit, task, rng), None)
    demo, record = _pick_demo(kit, task, chain.scene, rng)
    composed = None
    if chain.exact or goals.placement(task) is None:
        state = kit.demo_state(demo) if demo is not None else None
        composed = goals.compose(task, chain.state, state)
    scene = _accepting_scene(kit, task, chain, composed[0]) if composed is not None else None
    if scene is None:
        chain.state = goals.ChainState(chain.state.robot_obs, chain.state.scene_obs,
                                       apply_task(chain.state.symbolic, task))
        chain.exact = False
        record["fallback"] = "lang"
        return lang.instruction(EVAL_SENTENCES[task]), record, None
    goal, how = composed
    move = draw_move(rng) if kit.level.camera_moves else CameraMove()
    image = kit.sim.render(scene, goal.robot_obs, goals.to_scene(goal, scene), move)
    record.update({"goal": {**how, "state_before": "exact" if chain.exact else "approximate (blocks as before)",
                            "oracle": "accepted"},
                   "render": "calvin_env", "scene": scene, "camera": "static", "camera_move": move.to_dict()})
    if scene != chain.scene:
        record["goal"]["scene_drawn"] = chain.scene  # the oracle rejected the goal there (e.g. a block size)
    chain.state = goal
    return vgr.instruction(Segment(image=kit.encode(image))), record, goal


def _accepting_scene(kit: Kit, task: str, chain: GoalChain, goal: goals.ChainState) -> str | None:
    """The chain's scene, else the next of the level's scenes, where CALVIN's oracle accepts the goal (and in D)."""
    if task not in achieved(kit.sim, chain.state, goal, EVAL_SCENE):
        return None
    scenes = kit.level.render_scenes
    start = scenes.index(chain.scene)
    for scene in scenes[start:] + scenes[:start]:
        if scene == EVAL_SCENE or task in achieved(kit.sim, chain.state, goal, scene):
            return scene
    return None


def _frame_goal(kit: Kit, task: str, rng: np.random.Generator) -> tuple[tuple[Segment, ...], dict]:
    """Without calvin_env (--allow-fallback): the last frame of a window of the task, marked approximate."""
    demo, view, record = draw_demo(kit, task, rng)
    if demo is None:
        return lang.instruction(EVAL_SENTENCES[task]), record
    record["frames"] = [demo.goal_frame]
    record["goal"] = {"method": "dataset-frame", "approximate": True}
    (goal,) = kit.frame_images(demo, [demo.goal_frame], view)
    return vgr.instruction(Segment(image=goal)), record
