"""Which detected boxes make usable object crops: padding, size, border cut, gripper and depth occlusion, near-duplicates."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np


class Box(Protocol):
    """A scene model's box (oe_data/sources/calvin/scene.py Box): clipped corners, the unclipped `raw`, flags."""

    x0: float
    y0: float
    x1: float
    y1: float
    raw: tuple[float, float, float, float]
    area: float
    visible: bool


@dataclass(frozen=True)
class PoolConfig:
    """Crop and filter settings of object pools: a shard set's bank and a suite's crops (static-image pixels,
    200 x 200 in CALVIN). A suite passes its own values where it differs, with the reason (oe_bench.assets)."""

    # Padding added on every side: a fraction of the box's longer side plus a constant, so a crop shows some context.
    pad_fraction: float = 0.12
    pad_pixels: float = 2.0
    # Boxes smaller than this (either side, in px) are too small to recognise after resizing.
    min_side: float = 8.0
    # An object whose projected box lies less than this fraction inside the image is cut by the border. 0.7 keeps
    # CALVIN's lightbulb in scenes A and D (75% inside, its top cut off but recognisable), else D has no bulb crop.
    min_inside: float = 0.7
    # Without a scene-state box (non-CALVIN sources) a box within this many px of the border counts as cut.
    border_margin: float = 1.0
    # Reject when the gripper's 2-D box covers more than this fraction of the object's box.
    max_gripper_overlap: float = 0.2
    # Reject when more than this fraction of the box is nearer the camera than the object (the arm, another
    # object), from the depth image where the source has one; margin in metres absorbs depth quantisation.
    max_occlusion: float = 0.15
    occlusion_margin: float = 0.02
    # Reject when another object of comparable size (scene-state box at most crowd_area x this box's area, not
    # lying inside this box) covers more than this fraction of the box: two blocks side by side make a crop of both.
    max_crowding: float = 0.3
    crowd_area: float = 3.0
    # Near-duplicate test: mean absolute difference (0-255) of crops resized to dup_size x dup_size, per object.
    dup_size: int = 16
    dup_threshold: float = 6.0
    # Open-vocabulary boxes whose IoU with the scene-state box is below this are flagged for review.
    min_iou: float = 0.5
    # Frames per detector call.
    batch_size: int = 16


def crop_bounds(box: tuple[float, float, float, float], width: int, height: int, cfg: PoolConfig) -> tuple[int, int, int, int]:
    """Integer (x0, y0, x1, y1) of the padded box, inside the image."""
    x0, y0, x1, y1 = box
    pad = cfg.pad_fraction * max(x1 - x0, y1 - y0) + cfg.pad_pixels
    return (int(np.floor(max(x0 - pad, 0))), int(np.floor(max(y0 - pad, 0))),
            int(np.ceil(min(x1 + pad, width))), int(np.ceil(min(y1 + pad, height))))


def too_small(box: tuple[float, float, float, float], cfg: PoolConfig) -> bool:
    return min(box[2] - box[0], box[3] - box[1]) < cfg.min_side


def inside_fraction(ref: Box) -> float:
    """Share of a scene-state box's unclipped area that lies inside the image."""
    rx0, ry0, rx1, ry1 = ref.raw
    raw = max(rx1 - rx0, 0.0) * max(ry1 - ry0, 0.0)
    return ref.area / raw if raw > 0 else 0.0


def cut_by_border(box: tuple[float, float, float, float], width: int, height: int, ref: Box | None, cfg: PoolConfig) -> bool:
    """Whether the object is cut by the image border (from the scene-state box when there is one)."""
    if ref is not None:
        return inside_fraction(ref) < cfg.min_inside
    x0, y0, x1, y1 = box
    m = cfg.border_margin
    return x0 <= m or y0 <= m or x1 >= width - m or y1 >= height - m


def occluded_fraction(depth: np.ndarray, box: tuple[float, float, float, float], near: float, margin: float) -> float:
    """Fraction of the box's pixels whose depth lies in front of the object's nearest point (0 without depth)."""
    h, w = depth.shape[:2]
    x0, y0 = max(int(np.floor(box[0])), 0), max(int(np.floor(box[1])), 0)
    x1, y1 = min(int(np.ceil(box[2])), w), min(int(np.ceil(box[3])), h)
    region = depth[y0:y1, x0:x1]
    valid = region > 0  # sources without depth store zeros
    if not valid.any():
        return 0.0
    return float(((region < near - margin) & valid).sum() / valid.sum())


def crowded(box: tuple[float, float, float, float], obj: str, refs: dict[str, Box], cfg: PoolConfig) -> bool:
    """Whether another object of comparable size covers too much of `box` (from the scene-state boxes)."""
    x0, y0, x1, y1 = box
    area = max(x1 - x0, 0.0) * max(y1 - y0, 0.0)
    if area <= 0:
        return False
    for name, ref in refs.items():
        if name == obj or not ref.visible or ref.area > cfg.crowd_area * area:
            continue
        inter = _intersection(box, ref)
        # A box lying (almost) wholly inside this one is a part of the object (a handle) or sits on it.
        if inter > 0 and inter < 0.8 * ref.area and inter / area > cfg.max_crowding:
            return True
    return False


def _intersection(box: tuple[float, float, float, float], ref: Box) -> float:
    """Area of the overlap of a detected box and a scene model's box (0 when they do not meet)."""
    x0, y0, x1, y1 = box
    return max(min(x1, ref.x1) - max(x0, ref.x0), 0.0) * max(min(y1, ref.y1) - max(y0, ref.y0), 0.0)


def iou(box: tuple[float, float, float, float], ref: Box) -> float:
    """Intersection over union of a detected box and a scene model's box."""
    x0, y0, x1, y1 = box
    inter = _intersection(box, ref)
    union = max(x1 - x0, 0.0) * max(y1 - y0, 0.0) + ref.area - inter
    return inter / union if union > 0 else 0.0


def thumbnail(crop: np.ndarray, cfg: PoolConfig) -> np.ndarray:
    """A small float copy of a crop, the unit of the near-duplicate test."""
    return cv2.resize(crop, (cfg.dup_size, cfg.dup_size), interpolation=cv2.INTER_AREA).astype(np.float32)


def is_duplicate(thumb: np.ndarray, kept: list[np.ndarray], cfg: PoolConfig) -> bool:
    return any(float(np.abs(thumb - other).mean()) < cfg.dup_threshold for other in kept)
