"""CALVIN's scene model (the Source protocol's `scene_model`): boxes from scene_obs, colour names of block slots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oe_data.errors import SourceError
from oe_data.sources.calvin import scene
from oe_data.sources.calvin.shapes import ARTICULATED_FIELDS, BLOCK_SLOT_FIELDS, POSE


def block_fields(name: str) -> tuple[str, ...]:
    """Names of scene_obs[6:24] in scene `name`'s slot order: colour names when its block order is known."""
    try:
        slots = scene.block_slots(name)
    except (SourceError, KeyError):
        return BLOCK_SLOT_FIELDS
    by_start = sorted(slots.items(), key=lambda kv: kv[1].start)
    return tuple(f"{colour}_block_{p}" for colour, _ in by_start for p in POSE)


@dataclass(frozen=True)
class CalvinSceneModel:
    """Object boxes in the static camera from a frame's scene_obs and robot_obs (oe_data/sources/calvin/scene.py)."""

    camera: str = "rgb_static"
    image_size: int = scene.IMAGE_SIZE
    vectors: tuple[str, ...] = ("scene_obs", "robot_obs")  # what object_boxes reads of a frame
    depth: str | None = "depth_static"  # the depth image of `camera`, where a split has one

    def knows(self, name: str) -> bool:
        return name in scene.SCENES

    def object_boxes(self, name: str, arrays: dict[str, np.ndarray]) -> dict[str, scene.Box]:
        return scene.object_boxes(name, arrays["scene_obs"], arrays.get("robot_obs"))

    def canonical_object(self, name: str) -> str | None:
        return scene.canonical_object(name)

    def gripper_overlap(self, name: str, box: tuple[float, float, float, float], arrays: dict[str, np.ndarray]) -> float:
        """Fraction of `box` (camera pixels) that the gripper's 2-D box covers."""
        return scene.gripper_overlap(scene.Box(*box, raw=box), arrays["robot_obs"], name)

    def near_depth(self, name: str, obj: str, arrays: dict[str, np.ndarray]) -> float | None:
        """Camera depth (m) of the nearest corner of the object's 3-D extent; None for an unknown object."""
        extents = scene.object_extents(name, arrays["scene_obs"])
        if obj not in extents:
            return None
        return float(scene.static_camera(name).depth(extents[obj]).min())

    def field_names(self, vector: str, name: str) -> tuple[str, ...] | None:
        """scene_obs components named by colour in `name`'s slot order; None for the other vectors."""
        return ARTICULATED_FIELDS + block_fields(name) if vector == "scene_obs" else None

    def field_variants(self, vector: str) -> tuple[set[str], str]:
        if vector != "scene_obs":
            return set(), ""
        names = {n for s in scene.SCENES for n in self.field_names(vector, s)} | set(BLOCK_SLOT_FIELDS)
        return names, "block poses named by colour (slots remapped per scene); block{k}_* where the scene is unknown"
