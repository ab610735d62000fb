"""CALVIN's scenes and objects: names, aliases and the geometry facts file (scene_data.json) they index."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from oe_data.errors import SourceError

DATA_FILE = Path(__file__).with_name("scene_data.json")
SCENES = ("calvin_scene_A", "calvin_scene_B", "calvin_scene_C", "calvin_scene_D")
IMAGE_SIZE = 200  # the static camera renders 200 x 200
BLOCK_COLOURS = ("red", "blue", "pink")  # the documented scene_obs order, right for scenes B and D only
BLOCKS = tuple(f"{c}_block" for c in BLOCK_COLOURS)
ARTICULATED = ("drawer", "slider", "lightbulb", "led", "switch", "button")
EXTRAS = ("drawer_handle", "slider_handle", "table")
CALVIN_OBJECTS = BLOCKS + ARTICULATED + EXTRAS
# Names other code (the geometry facts, task names, annotations) may use for the same objects.
ALIASES = {
    "block_red": "red_block",
    "block_blue": "blue_block",
    "block_pink": "pink_block",
    "sliding_door": "slider",
    "door": "slider",
    "light_bulb": "lightbulb",
    "bulb": "lightbulb",
    "green_led": "led",
    "table_top": "table",
}
# The desk front is at y -0.18 (table_top y min); the camera sees the drawer only in front of it, plus a
# little of its side: y -0.15 makes the box hold the whole visible mask in the simulator's renders.
DRAWER_VISIBLE_Y = -0.15
GRIPPER_RADIUS = 0.06  # m around the tcp..wrist segment that the fingers, hand and wrist cover
# m from the tcp up the approach axis to the wrist. With these two values, of the calvin_sim_mini block crops
# the gripper box does not touch, under 1 % are badly occluded (the arm); a shorter segment misses the wrist.
GRIPPER_HAND = 0.18


@lru_cache(maxsize=1)
def facts() -> dict:
    return json.loads(DATA_FILE.read_text())


def scene_name(scene: str) -> str:
    """Canonical scene name ("calvin_scene_A") from "calvin_scene_A" or "A"."""
    name = scene if scene.startswith("calvin_scene_") else f"calvin_scene_{scene}"
    if name not in SCENES:
        raise SourceError(f"unknown CALVIN scene {scene!r} (expected one of {', '.join(SCENES)})")
    return name


def canonical_object(name: str) -> str | None:
    """Canonical object name for `name` (aliases and spaces allowed), or None when it is not a CALVIN object."""
    key = name.strip().lower().replace(" ", "_")
    key = ALIASES.get(key, key)
    return key if key in CALVIN_OBJECTS else None


def scene_facts(scene: str) -> dict:
    return facts()["scenes"][scene_name(scene)]
