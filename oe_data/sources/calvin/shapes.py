"""CALVIN's per-frame arrays: the cameras and vectors of a frame file, their shapes and component names."""

from __future__ import annotations

from oe_data.sources.protocol import CameraSpec, VectorSpec

FPS = 30.0  # CALVIN records (and controls) at 30 Hz (FACTS §1)

POSE = ("x", "y", "z", "euler_x", "euler_y", "euler_z")
_ACTION = (*POSE, "gripper")
ARTICULATED_FIELDS = ("sliding_door", "drawer", "button", "switch", "lightbulb", "green_led")  # scene_obs[0:6]
# scene_obs[6:24] by slot; the scene model names the slots by colour per scene (scene_model.field_names).
BLOCK_SLOT_FIELDS = tuple(f"block{k}_{p}" for k in range(3) for p in POSE)

CAMERAS = (
    CameraSpec("rgb_static", (200, 200, 3), "array", label="static"),
    CameraSpec("rgb_gripper", (84, 84, 3), "array", label="gripper"),
)
VECTORS = (
    VectorSpec("actions", 7, _ACTION),
    VectorSpec("rel_actions", 7, _ACTION),
    VectorSpec("robot_obs", 15, (*(f"tcp_{p}" for p in POSE), "gripper_width", *(f"joint_{i}" for i in range(1, 8)),
                                 "gripper_action")),
    VectorSpec("scene_obs", 24, ARTICULATED_FIELDS + BLOCK_SLOT_FIELDS),
)
ACTION = "rel_actions"  # what a policy outputs: relative actions, already in [-1, 1]
ACTION_BOUNDS = (-1.0, 1.0)
STATE = "robot_obs"

# key -> (shape, dtype kind) of every per-frame array the toolkit reads (depth images are read where asked for).
FRAME_KEYS: dict[str, tuple[tuple[int, ...], str]] = {
    **{v.name: ((v.dim,), "f") for v in VECTORS},
    **{c.name: (c.shape, "u") for c in CAMERAS},
}
