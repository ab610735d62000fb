"""The suite build's configuration: levels (where assets come from, how they look) and BuildConfig."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from oe_bench.sequences import NUM_SEQUENCES
from oe_bench.suite import LEVELS, SUBSETS
from oe_data.config import check_seed
from oe_data.errors import ConfigError
from oe_data.subsets import registry
from oe_data.sources.calvin import VALIDATION_SCENE

EVAL_SCENE = VALIDATION_SCENE  # CALVIN evaluates in scene D; the suites' scene_obs are scene-D states
OTHER_SCENES = ("calvin_scene_A", "calvin_scene_B", "calvin_scene_C")
IMAGE_CODECS = ("jpeg", "png")


@dataclass(frozen=True)
class Level:
    """Where a level's assets come from and how they look."""

    name: str
    scenes: tuple[str, ...]  # scenes VOS crops and VGR/VDL windows may come from
    crop_splits: tuple[str, ...]  # split folders VOS crops are cut from
    text_style: str  # TextStyleConfig style of OIF images
    appearance_change: bool  # VOS images strongly changed (background, scale, rotation, colour, blur)
    view_change: bool  # VDL frames seen from a changed viewpoint (warp, zoom, rotation or the wrist camera)
    object_scene_fallback: bool  # --allow-fallback may take VOS crops from the other scenes
    replay_demos: bool  # VDL windows replayed in calvin_env and rendered from moved cameras (replay.py)
    render_objects: bool  # VOS images rendered alone in calvin_env (object_renders.py) instead of frame crops
    render_scenes: tuple[str, ...]  # scenes goal states are rendered in by calvin_env (one per chain)
    camera_moves: bool  # goal images from a moved static camera (sim_render.draw_move), else the evaluation camera


LEVEL_SPECS = {
    "base": Level("base", (EVAL_SCENE,), ("validation",), "plain", False, False, True, False, False, (EVAL_SCENE,), False),
    "hard": Level("hard", OTHER_SCENES, ("training",), "heldout", True, True, False, True, True, OTHER_SCENES, True),
}


@dataclass(frozen=True)
class BuildConfig:
    # Assets: base (the evaluation environment, scene D) or hard (other environments, web/handwritten looks, changed
    # viewpoints).
    level: str = "base"
    # The first N of CALVIN's 1000 evaluation sequences (the paper's per-type size is about 300).
    num_sequences: int = 300
    # Subsets to render (lang is the control).
    subsets: tuple[str, ...] = SUBSETS
    # Deal the N chains round-robin to the subsets instead of rendering every chain in every subset (paired, the
    # default).
    disjoint: bool = False
    # Seed of every random choice; the same source, config and seed give a byte-identical suite.
    seed: int = 0
    # For hard VOS: a folder of object images, DIR/<object>/*.png|jpg, e.g. web photos (default: crops of scenes A/B/C,
    # strongly changed).
    object_images: str | None = None
    # Use the documented fallbacks (demos.FALLBACKS / OBJECT_FALLBACKS, recorded per subtask) for tasks/objects without
    # assets in the level's scenes, instead of an error listing them.
    allow_fallback: bool = False
    # VDL demo frames, uniform over the window, first and last included.
    vdl_frames: int = 4
    # Codec of goal/demo frames (OIF and VOS images are always PNG, as training stores them: thin strokes, sharp edges).
    image_codec: str = "jpeg"
    jpeg_quality: int = 95  # JPEG quality 1-100
    # VOS crop pool: frames sampled per scene.
    crop_frames: int = 64

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ConfigError(f"unknown level '{self.level}'; choose from {', '.join(LEVELS)}")
        known = registry.with_suite_rows()
        unknown = [t for t in self.subsets if t not in known]
        if unknown:
            raise ConfigError(f"unknown subset(s) {', '.join(unknown)}; choose from {', '.join(known)}")
        if not self.subsets:
            raise ConfigError("no subsets selected")
        if not 1 <= self.num_sequences <= NUM_SEQUENCES:
            raise ConfigError(f"number of sequences must lie in 1..{NUM_SEQUENCES}, got {self.num_sequences}")
        if self.disjoint and self.num_sequences < len(self.subsets):
            raise ConfigError(f"--disjoint deals {self.num_sequences} sequences to {len(self.subsets)} subsets: too few")
        if self.image_codec not in IMAGE_CODECS:
            raise ConfigError(f"unknown image codec '{self.image_codec}'; choose from {', '.join(IMAGE_CODECS)}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"JPEG quality must lie in 1..100, got {self.jpeg_quality}")
        if self.vdl_frames < 2:
            raise ConfigError(f"VDL needs at least 2 frames, got {self.vdl_frames}")
        if self.crop_frames < 1:
            raise ConfigError(f"crop frames per scene must be at least 1, got {self.crop_frames}")
        if self.object_images is not None and self.level != "hard":
            raise ConfigError("--object-images is a hard-level option (base crops come from the evaluation frames)")
        check_seed(self.seed)
        object.__setattr__(self, "subsets", registry.ordered(self.subsets))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["subsets"] = list(self.subsets)
        if self.object_images is not None:
            d["object_images"] = Path(self.object_images).name  # the folder's contents are fingerprinted per image
        return d


def subtask_rng(seed: int, sequence_id: int, subset: str, position: int) -> np.random.Generator:
    """One generator per subtask, so that a subset's rows do not depend on which other subsets are built."""
    return np.random.default_rng([seed, sequence_id, registry.get(subset).stream, position])
