"""The detector protocol: images + object names (+ frame context) -> boxes with scores."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np


@dataclass(frozen=True)
class FrameContext:
    """What a detector may know about a frame besides its pixels (scene-state uses it; others ignore it)."""

    frame_index: int
    scene: str  # e.g. "calvin_scene_D"; "" for a source without scenes
    scene_obs: np.ndarray | None = None  # CALVIN: (24,) float64, slots in the scene's own config order
    robot_obs: np.ndarray | None = None  # CALVIN: (15,) float64


@dataclass(frozen=True)
class Detection:
    object: str  # canonical object name, e.g. "red_block", "drawer"
    box: tuple[float, float, float, float]  # x0, y0, x1, y1 in pixels of the static image
    score: float


class Detector(Protocol):
    name: str

    def detect(
        self,
        images: Sequence[np.ndarray],
        objects: Sequence[str],
        contexts: Sequence[FrameContext],
    ) -> list[list[Detection]]:
        """Detect each of `objects` in each image (a batch); at most one best box per object per image."""
        ...


def clip_box(box, width: int, height: int) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) floats clamped to a width x height image."""
    x0, y0, x1, y1 = (float(v) for v in box)
    return (min(max(x0, 0.0), width), min(max(y0, 0.0), height), min(max(x1, 0.0), width), min(max(y1, 0.0), height))


def in_batches(detect_batch: Callable[[list, list], list[list[Detection]]], images: Sequence[np.ndarray],
               objects: Sequence[str], batch_size: int) -> list[list[Detection]]:
    """`detect_batch(images, objects)` over `images` in batches of `batch_size`, results in image order."""
    out: list[list[Detection]] = []
    for i in range(0, len(images), batch_size):
        out.extend(detect_batch(list(images[i : i + batch_size]), list(objects)))
    return out
