"""VDL demos replayed in calvin_env: a real window's recorded absolute actions from its first frame's state."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oe_bench.demos import Demo
from oe_bench.sim_render import SimRenderer
from oe_data.executors import in_fresh_process
from oe_data.sources.calvin import CalvinSplit


@dataclass(frozen=True)
class Replay:
    """The simulator state at each kept frame of a replayed window, and whether it solved its task.

    Solved as CALVIN's evaluation counts it: the oracle reports the task at some step (from the first frame's info)."""

    demo: str  # Demo.key
    frames: tuple[int, ...]
    robot_obs: tuple[np.ndarray, ...]
    scene_obs: tuple[np.ndarray, ...]  # in the demo scene's own slot order
    solved: bool
    solved_at: int | None  # the frame at which the oracle first reported the task


def replay(sim: SimRenderer, split: CalvinSplit, demo: Demo, keep: list[int]) -> Replay:
    """Reset to the window's first frame and step its recorded `actions` (absolute tcp pose, gripper) to its end."""
    w = demo.window
    first = split.read(w.start, ("robot_obs", "scene_obs"))
    env = sim.reset(demo.scene, first["robot_obs"], first["scene_obs"])
    start_info = env.get_info()
    robots, scenes = [], []
    solved_at = None
    for frame in range(w.start, w.end + 1):
        if frame > w.start and solved_at is None and sim.oracle.get_task_info_for_set(start_info, env.get_info(), {w.task}):
            solved_at = frame
        if frame in keep:
            state = env.get_state_obs()
            robots.append(np.asarray(state["robot_obs"], float))
            scenes.append(np.asarray(state["scene_obs"], float))
        if frame < w.end:  # actions[t] is the target of frame t+1
            a = split.read(frame, ("actions",))["actions"]
            env.step((a[:3].copy(), a[3:6].copy(), 1 if a[6] > 0 else -1))
    if solved_at is None and sim.oracle.get_task_info_for_set(start_info, env.get_info(), {w.task}):
        solved_at = w.end
    return Replay(demo.key, tuple(keep), tuple(robots), tuple(scenes), solved_at is not None, solved_at)


def _replay_many(dataset: str, demos: list[Demo], vdl_frames: int) -> list[Replay]:
    from oe_data.sources.calvin import open_calvin

    sim, splits = SimRenderer(dataset), open_calvin(dataset)
    return [replay(sim, splits[d.split], d, d.frames(vdl_frames)) for d in demos]


def replay_fresh(dataset: str | Path, demos: list[Demo], vdl_frames: int) -> list[Replay]:
    """Replays in a newly spawned process, in the given order: physics then depends on nothing run before."""
    # A replay's last digits depend on what the same pybullet world simulated earlier (~1e-5 m), enough to move
    # a few rendered pixels; a fresh process per build keeps two builds byte-identical.
    return in_fresh_process(_replay_many, str(dataset), demos, vdl_frames)
