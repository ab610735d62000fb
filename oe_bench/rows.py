"""One chain in one subset: the suite row builders of lang, vos, oif and vdl, each calling its subset's instruction.

VGR's goal chain is oe_bench.goal_images.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from functools import lru_cache

import numpy as np

from oe_bench import assets, goal_images
from oe_bench.build_config import subtask_rng
from oe_bench.initial_state import initial_env_state
from oe_bench.demos import Demo
from oe_bench.kit import Kit, draw_demo, draw_window
from oe_bench.sim_render import draw_move
from oe_bench.sequences import EvalSequence
from oe_bench.suite import Subtask, SuiteSequence
from oe_bench.tasks import EVAL_SENTENCES
from oe_data import images
from oe_data.errors import ConfigError
from oe_data.records import Segment
from oe_data.render.fonts import HANDWRITING_FAMILIES
from oe_data.subsets import lang, oif, registry, vdl, vos
from oe_data.subsets.phrases import Match


def lang_row(kit: Kit, task: str, rng: np.random.Generator) -> tuple[tuple[Segment, ...], dict]:
    return lang.instruction(EVAL_SENTENCES[task]), {}


def vos_row(kit: Kit, task: str, rng: np.random.Generator) -> tuple[tuple[Segment, ...], dict]:
    used: list[dict] = []

    def draw(match: Match) -> bytes | None:
        image, record = _object_image(kit, match, rng)
        used.append(record)
        return image

    return tuple(vos.instruction(EVAL_SENTENCES[task], kit.vocabulary, draw)), {"objects": used}


def _object_image(kit: Kit, match: Match, rng: np.random.Generator) -> tuple[bytes | None, dict]:
    obj = match.object
    record: dict = {"object": obj, "phrase": match.text}
    pool = kit.pool
    fallback = kit.object_fallback.get(obj)
    if fallback == "text":
        record["fallback"] = "text"
        return None, record
    if fallback == "other-scene":
        pool = kit.fallback_pool
        record["fallback"] = "other-scene"
    item = pool.draw(obj, rng)
    record.update(item.provenance)
    rgb = item.image
    if kit.level.appearance_change and item.provenance["source"] == "frame":
        rgb, record["appearance"] = assets.appearance_change(item, rng)
    return images.encode(rgb, "png"), record


def oif_row(kit: Kit, task: str, rng: np.random.Generator) -> tuple[tuple[Segment, ...], dict]:
    rendered = kit.renderer.render(EVAL_SENTENCES[task], rng)
    handwriting_font = rendered.font in HANDWRITING_FAMILIES
    record = {"style": rendered.style, "font": rendered.font, "handwriting_font": handwriting_font,
              "handwriting_effect": rendered.handwriting_effect, "background": rendered.background_kind,
              "font_size": round(rendered.font_size, 2), "rotation": round(rendered.rotation, 2),
              "contrast": round(rendered.contrast, 2), "drawn_text": rendered.text}
    return oif.instruction(rendered.image), record


def vdl_row(kit: Kit, task: str, rng: np.random.Generator) -> tuple[tuple[Segment, ...], dict]:
    if kit.replays is not None:
        demo, frame_images, record = _replayed(kit, task, rng)
    else:
        demo, view, record = draw_demo(kit, task, rng)
        frame_images = None if demo is None else kit.frame_images(demo, demo.frames(kit.config.vdl_frames), view)
    if demo is None:
        return lang.instruction(EVAL_SENTENCES[task]), record
    record["frames"] = demo.frames(kit.config.vdl_frames)
    return vdl.instruction([Segment(image=image) for image in frame_images]), record


def _replayed(kit: Kit, task: str, rng: np.random.Generator) -> tuple[Demo | None, list[bytes], dict]:
    """Hard VDL: the drawn window replayed in calvin_env (at prepare time), rendered from a moved static camera."""
    demo, record = draw_window(kit, task, rng)
    if demo is None:
        return None, [], record
    move = draw_move(rng)
    played = kit.replays[demo.key]
    record.update({"render": "calvin_env replay of the recorded actions", "camera": "static",
                   "camera_move": move.to_dict(), "replay_solved": played.solved,
                   "replay_solved_at": played.solved_at})
    frames = [kit.encode(kit.sim.render(demo.scene, r, s, move)) for r, s in zip(played.robot_obs, played.scene_obs)]
    return demo, frames, record


@lru_cache(maxsize=None)
def row_builder(subset: str) -> Callable:
    """The suite row builder a subset names (Subset.suite_row, "module:function")."""
    spec = registry.get(subset)
    if spec.suite_row is None:
        raise ConfigError(f"subset '{subset}' has no suite rows; choose from {', '.join(registry.with_suite_rows())}")
    module, name = spec.suite_row.split(":")
    return getattr(importlib.import_module(module), name)


def build_sequence(kit: Kit, seq: EvalSequence, subset: str) -> SuiteSequence:
    """One chain in one subset: the exact simulator reset state and the five instructions."""
    robot_obs, scene_obs = initial_env_state(seq.initial_state)
    build = row_builder(subset)
    chain = goal_images.start_chain(kit, seq, robot_obs, scene_obs) if registry.get(subset).suite_chain else None
    subtasks = []
    for position, task in enumerate(seq.tasks):
        rng = subtask_rng(kit.config.seed, seq.index, subset, position)
        goal = None
        if chain is not None:  # goal chains: each goal composed from the state the chain left
            instruction, record, goal = build(kit, task, rng, chain)
        else:
            instruction, record = build(kit, task, rng)
        subtasks.append(Subtask(task, EVAL_SENTENCES[task], instruction, record,
                                *((goal.robot_obs, goal.scene_obs) if goal is not None else ())))
    return SuiteSequence(seq.index, subset, dict(seq.initial_state), robot_obs, scene_obs, subtasks)
