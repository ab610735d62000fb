"""What the row builders draw from, prepared once per build: demos, object images, the text renderer, the simulator."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from oe_bench import assets, goals
from oe_bench.build_config import LEVEL_SPECS, BuildConfig, Level, subtask_rng
from oe_bench.demos import Demo, DemoIndex, Resolved
from oe_bench.object_renders import render_pool
from oe_bench.replay import Replay, replay_fresh
from oe_bench.sequences import EvalSequence
from oe_bench.sim_render import SimRenderer, open_renderer
from oe_bench.tasks import EVAL_SENTENCES
from oe_data import images
from oe_data.errors import SourceError
from oe_data.objects.pool import ObjectPool
from oe_data.render import TextRenderer, TextStyleConfig
from oe_data.sources.calvin import CalvinSplit
from oe_data.subsets import registry
from oe_data.subsets.phrases import Vocabulary, load_vocabulary

# VOS fallbacks (objects without an image in the level's pool), tried in this order with --allow-fallback.
OBJECT_FALLBACKS = {
    "other-scene": "base only: crops of the object from scenes A/B/C (hard never shows evaluation-frame crops)",
    "text": "no crop of the object anywhere in the source: its phrase stays words",
}


@dataclass
class Kit:
    """Everything the row builders draw from, prepared once per build."""

    level: Level
    config: BuildConfig
    splits: dict[str, CalvinSplit]
    vocabulary: Vocabulary
    demos: dict[str, Resolved] = field(default_factory=dict)
    pool: ObjectPool | None = None
    fallback_pool: ObjectPool | None = None
    object_fallback: dict[str, str] = field(default_factory=dict)  # object -> OBJECT_FALLBACKS key
    renderer: TextRenderer | None = None
    filtered: Counter = field(default_factory=Counter)  # crop candidates dropped, by reason (manifest)
    sim: SimRenderer | None = None  # calvin_env renders goal states; None: dataset-frame goals (--allow-fallback)
    replays: dict[str, Replay] | None = None  # hard VDL: Demo.key -> its replay in calvin_env
    no_sim: str | None = None  # why a build that needs calvin_env goes without it (--allow-fallback; manifest)

    def __post_init__(self) -> None:
        self._frame = lru_cache(maxsize=512)(self._read_frame)
        self._encoded = lru_cache(maxsize=512)(self._encode_frame)
        self.demo_state = lru_cache(maxsize=256)(self._demo_state)

    def __getstate__(self) -> dict:
        # Worker processes get the prepared assets; the frame caches are per process.
        return {k: v for k, v in self.__dict__.items() if k not in ("_frame", "_encoded", "demo_state")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__post_init__()

    def _read_frame(self, split: str, frame: int, key: str) -> np.ndarray:
        return self.splits[split].read(frame, (key,))[key]

    def _encode_frame(self, split: str, frame: int, key: str) -> bytes:
        return self.encode(self._frame(split, frame, key))

    def _demo_state(self, demo: Demo) -> goals.DemoState:
        split = self.splits[demo.split]
        start = split.read(demo.window.start, ("scene_obs",))
        end = split.read(demo.window.end, ("robot_obs", "scene_obs"))
        return goals.demo_state(demo.scene, start["scene_obs"], end["robot_obs"], end["scene_obs"])

    def encode(self, rgb: np.ndarray) -> bytes:
        return images.encode(rgb, self.config.image_codec, self.config.jpeg_quality)

    def frame_images(self, demo: Demo, frames: list[int], view: dict | None) -> list[bytes]:
        key = assets.camera_of(view)
        if view is None or view["kind"] == "wrist":
            return [self._encoded(demo.split, f, key) for f in frames]
        return [self.encode(assets.apply_view(self._frame(demo.split, f, key), view)) for f in frames]


def _objects_of(vocabulary: Vocabulary, task: str) -> list[str]:
    return [m.object for m in vocabulary.find(EVAL_SENTENCES[task])]


def prepare(src: Path, splits: dict[str, CalvinSplit], config: BuildConfig, plan: dict[str, list[EvalSequence]],
            progress=None) -> Kit:
    """Resolve every demo and object image the plan needs; one error listing whatever is missing."""
    level = LEVEL_SPECS[config.level]
    kit = Kit(level, config, splits, load_vocabulary())
    if "vgr" in plan or (level.replay_demos and "vdl" in plan) or (level.render_objects and "vos" in plan):
        kit.sim, kit.no_sim = open_renderer(src, config.allow_fallback)  # fails before any row without fallback
    vgr_tasks = {t for s in plan.get("vgr", []) for t in s.tasks}
    # Composed goals need a demo only for block tasks; an articulated goal takes its robot from one if there is one.
    optional = {t for t in vgr_tasks if goals.placement(t) is None} if kit.sim is not None else set()
    required = {t for s in plan.get("vdl", []) for t in s.tasks} | (vgr_tasks - optional)
    missing_tasks = _prepare_demos(kit, sorted(required), sorted(optional - required))
    # The objects of every chain whose subset draws from the object pool (Subset.needs, as in conversion).
    objects = sorted({o for subset, chains in plan.items() if "objects" in registry.get(subset).needs
                      for s in chains for t in s.tasks for o in _objects_of(kit.vocabulary, t)})
    missing_objects: list[str] = []
    if objects or config.object_images is not None:  # a given folder is checked even when VOS is not built
        if progress is not None:
            progress("frames", "object images", 0, 1)
        missing_objects = _prepare_objects(kit, objects)
        if progress is not None:
            progress("done", "object images", 1, 1)
    if missing_tasks or missing_objects:
        where = ", ".join(level.scenes)
        parts = []
        if missing_tasks:
            parts.append(f"no demo window in {where} for task(s) {', '.join(missing_tasks)} (VGR/VDL)")
        if missing_objects:
            parts.append(f"no usable image of object(s) {', '.join(missing_objects)} in {where} (VOS)")
        raise SourceError(f"cannot build the {level.name} suite: {'; '.join(parts)}; "
                          f"pass --allow-fallback to use the documented fallbacks", src)
    if kit.sim is not None and level.replay_demos and "vdl" in plan:
        kit.replays = _replay_drawn(kit, plan["vdl"], progress)
    if any("text_renderer" in registry.get(subset).needs for subset in plan):
        kit.renderer = TextRenderer(TextStyleConfig(style=level.text_style))
    return kit


def _prepare_demos(kit: Kit, required: list[str], optional: list[str]) -> list[str]:
    """Fill kit.demos; returns the required tasks without any window (only without --allow-fallback).

    Optional tasks can do without: they take windows of the level's own scenes only, with no fallback and no error.
    """
    if not required and not optional:
        return []
    index = DemoIndex(kit.splits)
    missing = []
    for task in required + optional:
        is_required = task in required
        resolved = index.resolve(task, kit.level.scenes, kit.config.allow_fallback and is_required)
        if resolved is not None:
            kit.demos[task] = resolved
        elif is_required:
            missing.append(task)
    return missing


def _replay_drawn(kit: Kit, chains: list[EvalSequence], progress) -> dict[str, Replay]:
    """Replay, in a fixed order in this process, every window the VDL rows will draw (so workers only render)."""
    drawn: dict[str, Demo] = {}
    for seq in chains:
        for position, task in enumerate(seq.tasks):
            resolved = kit.demos[task]
            if resolved.demos:
                demo = resolved.demos[draw_index(resolved, subtask_rng(kit.config.seed, seq.index, "vdl", position))]
                drawn[demo.key] = demo
    order = [drawn[k] for k in sorted(drawn, key=lambda k: (k.split("/")[0], int(k.split("/")[1])))]
    if progress is not None:
        progress("frames", "demo replays", 0, len(order))
    replays = {r.demo: r for r in replay_fresh(kit.sim.dataset, order, kit.config.vdl_frames)}
    if progress is not None:
        progress("done", "demo replays", len(order), len(order))
    return replays


def _prepare_objects(kit: Kit, objects: list[str]) -> list[str]:
    """Fill kit.pool (and the fallback pool); returns the objects without any image (only without --allow-fallback)."""
    config, level, splits = kit.config, kit.level, kit.splits
    crop_splits = [splits[n] for n in level.crop_splits if n in splits]
    def default_pool(wanted: list[str]) -> ObjectPool:
        if kit.sim is not None and level.render_objects:
            return render_pool(kit.sim, level.render_scenes, wanted, config.seed)
        pool, dropped = assets.crop_pool(crop_splits, level.scenes, wanted, config.seed, config.crop_frames)
        kit.filtered.update(dropped)
        return pool

    if config.object_images is not None:
        kit.pool = assets.folder_pool(config.object_images, vos_objects(kit.vocabulary))
        lacking = [o for o in objects if not kit.pool.has(o)]
        if lacking:  # a user folder need not cover every object: the others come from the level's default images
            kit.pool = kit.pool.merged(default_pool(lacking), lacking)
    elif objects:
        kit.pool = default_pool(objects)
    lacking = [o for o in objects if not kit.pool.has(o)]
    if not lacking or not config.allow_fallback:
        return lacking
    other_scenes = []
    if level.object_scene_fallback:
        other_scenes = sorted({s for sp in splits.values() for s in sp.scenes} - set(level.scenes))
    kit.fallback_pool, _ = assets.crop_pool([splits[n] for n in sorted(splits)], other_scenes, lacking,
                                            config.seed, config.crop_frames)
    for obj in lacking:
        kit.object_fallback[obj] = "other-scene" if kit.fallback_pool.has(obj) else "text"
    return []


def vos_objects(vocabulary: Vocabulary) -> list[str]:
    """Every object an evaluation sentence names (what a VOS image can show)."""
    return sorted({o for task in EVAL_SENTENCES for o in _objects_of(vocabulary, task)})


def draw_window(kit: Kit, task: str, rng: np.random.Generator) -> tuple[Demo | None, dict]:
    """A window of `task` drawn from its resolved windows, with its provenance; (None, record) when there is none."""
    resolved = kit.demos[task]
    record: dict = {"fallback": resolved.fallback} if resolved.fallback else {}
    if not resolved.demos:
        return None, record
    demo = resolved.demos[draw_index(resolved, rng)]
    record.update(demo.provenance())
    return demo, record


def draw_demo(kit: Kit, task: str, rng: np.random.Generator) -> tuple[Demo | None, dict | None, dict]:
    """A demo of `task` drawn from its resolved windows, with the level's view change; (None, None, record) when none."""
    demo, record = draw_window(kit, task, rng)
    if demo is None:
        return None, None, record
    view = assets.draw_view(rng) if kit.level.view_change else None
    record["camera"] = assets.camera_of(view)
    if view is not None:
        record["view"] = view
    return demo, view, record


def draw_index(resolved: Resolved, rng: np.random.Generator) -> int:
    """Which of a task's windows a subtask shows: the first draw of its generator."""
    return int(rng.integers(len(resolved.demos)))
