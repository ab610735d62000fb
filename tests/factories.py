"""Tiny CALVIN-format splits written on the fly, for tests that corrupt or tweak a source; the overfit run's config."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from oe_train.config import TrainConfig  # imported when called: oe_train brings torch

TASKS = ("open_drawer", "move_slider_left", "turn_on_led", "lift_red_block_table")
TEXTS = ("pull the handle to open the drawer", "push the sliding door to the left side",
         "toggle the button to turn on the green light", "pick up the red block from the table")


def write_frame(path: Path, rng: np.random.Generator, frame: int) -> None:
    static = np.zeros((200, 200, 3), np.uint8)
    static[:] = (frame * 3) % 256, 80, 160  # a frame-specific colour, checkable after JPEG
    gripper = np.full((84, 84, 3), (frame * 5) % 256, np.uint8)
    np.savez_compressed(
        path,
        actions=rng.uniform(-1, 1, 7), rel_actions=np.clip(rng.normal(0, 0.3, 7), -1, 1),
        robot_obs=rng.normal(size=15), scene_obs=rng.normal(size=24),
        rgb_static=static, rgb_gripper=gripper,
        rgb_tactile=np.zeros((160, 120, 6), np.uint8), depth_static=np.zeros((200, 200), np.float32),
        depth_gripper=np.zeros((84, 84), np.float32), depth_tactile=np.zeros((160, 120, 2), np.float32),
    )


def make_split(root: Path, episodes=((0, 99), (100, 219)), window: int = 40, step: int = 20,
               scenes: dict | None = None, seed: int = 0) -> Path:
    """A split folder with per-frame npz files, overlapping windows inside each episode, and metadata."""
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for start, end in episodes:
        for f in range(start, end + 1):
            write_frame(root / f"episode_{f:07d}.npz", rng, f)
    ids = np.array(episodes, dtype=np.int64)
    np.save(root / "ep_start_end_ids.npy", ids)
    np.save(root / "ep_lens.npy", ids[:, 1] - ids[:, 0] + 1)
    if scenes is None and root.name != "validation":  # a training split needs scene_info.npy (all scene D here)
        scenes = {"calvin_scene_D": [episodes[0][0], episodes[-1][1]]}
    if scenes is not None:
        np.save(root / "scene_info.npy", scenes, allow_pickle=True)
    indx, anns, tasks = [], [], []
    for start, end in episodes:
        for s in range(start, end - window + 1, step):
            k = len(indx) % len(TASKS)
            indx.append((s, s + window))
            anns.append(TEXTS[k])
            tasks.append(TASKS[k])
    (root / "lang_annotations").mkdir(exist_ok=True)
    ann = {"info": {"indx": indx, "episodes": []},
           "language": {"ann": anns, "task": tasks, "emb": np.zeros((len(indx), 1, 384), np.float32)}}
    np.save(root / "lang_annotations" / "auto_lang_ann.npy", ann, allow_pickle=True)
    return root


def overfit_config(shards, out, **kw) -> TrainConfig:
    """A TrainConfig that overfits the tiny model on `overfit` items (one) of `shards`, writing the run to `out`;
    the subsets, max_steps and any other field come in `kw` (which may override these)."""
    from oe_train.config import TrainConfig

    base = dict(overfit=1, batch_size=2, lr=3e-3, warmup_steps=5, num_workers=0, log_every=50, save_every=1000)
    return TrainConfig(shards=str(shards), out=str(out), **{**base, **kw})
