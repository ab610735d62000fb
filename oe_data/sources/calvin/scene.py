"""CALVIN scene logic: block-slot order per scene, each object's 3-D extent and 2-D box from scene_obs.

The public face of CALVIN's scene model: it re-exports the names (names.py) and cameras (camera.py) it is built on,
so that users (the scene-state detector, the object bank, oe_bench) import one module.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from oe_data.errors import SourceError
from oe_data.sources.calvin.camera import (  # noqa: F401 (re-exported)
    Camera,
    euler_to_matrix,
    gripper_camera,
    look_at,
    perspective,
    project,
    quaternion_to_matrix,
    static_camera,
)
from oe_data.sources.calvin.names import (  # noqa: F401 (re-exported)
    ALIASES,
    ARTICULATED,
    BLOCK_COLOURS,
    BLOCKS,
    CALVIN_OBJECTS,
    DATA_FILE,
    DRAWER_VISIBLE_Y,
    EXTRAS,
    GRIPPER_HAND,
    GRIPPER_RADIUS,
    IMAGE_SIZE,
    SCENES,
    facts,
    scene_facts,
    canonical_object,
    scene_name,
)


def block_slots(scene: str) -> dict[str, slice]:
    """Colour -> scene_obs slice of that block's pose, in `scene`'s own slot order (A and C differ from B/D)."""
    blocks = scene_facts(scene)["blocks"]
    return {c: slice(*blocks[c]["slot"]) for c in BLOCK_COLOURS}


def remap_scene_obs(scene: str, scene_obs) -> np.ndarray:
    """scene_obs (..., 24) with the block slots reordered to the documented red, blue, pink order."""
    obs = np.asarray(scene_obs, dtype=np.float64)
    out = obs.copy()
    for i, s in enumerate(block_slots(scene).values()):
        out[..., 6 + 6 * i : 12 + 6 * i] = obs[..., s]
    return out


def block_half_extents(scene: str) -> dict[str, np.ndarray]:
    """Colour -> half-extents (m, block frame) of that block in `scene` (sizes differ per scene)."""
    blocks = scene_facts(scene)["blocks"]
    return {c: np.asarray(blocks[c]["half_extents"], dtype=np.float64) for c in BLOCK_COLOURS}


def block_files(scene: str) -> dict[str, str]:
    """Colour -> block URDF (blocks/block_<colour>_<size>.urdf), in `scene`'s scene_obs slot order."""
    s = scene_facts(scene)
    return {c: s["blocks"][c]["urdf"] for c in s["block_order"]}


def camera_settings(name: str) -> dict:
    """calvin_env's settings of the "static" or "gripper" camera (fov, size, clip planes, pose)."""
    return dict(facts()[f"{name}_camera"])


def surfaces(scene: str) -> dict[str, np.ndarray]:
    """Block spawn regions of `scene` (calvin_env scene config): name -> [[x0, y0, z], [x1, y1, z]]."""
    return {k: np.asarray(v, dtype=np.float64) for k, v in scene_facts(scene)["surfaces"].items()}


def scene_colours(scene: str) -> dict[str, tuple[int, int, int]]:
    """Mean RGB of the desk and of the drawer/sliding-door textures of `scene` (FACTS 5.3)."""
    s = scene_facts(scene)
    return {"desk": tuple(s["desk_rgb"]), "door": tuple(s["door_rgb"])}


def joint_limits(scene: str, obj: str) -> tuple[float, float]:
    """(lower, upper) joint value of an articulated object (slider, drawer, button, switch)."""
    lim = scene_facts(scene)["objects"][obj]["joint_limits"]
    return float(lim[0]), float(lim[1])


# -- 3-D extents -------------------------------------------------------------------------------


def _check_obs(scene_obs, n: int, what: str) -> np.ndarray:
    obs = np.asarray(scene_obs, dtype=np.float64)
    if obs.shape != (n,):
        raise SourceError(f"{what} must have shape ({n},), got {obs.shape}")
    return obs


def _joint(o: dict, obs: np.ndarray) -> float:
    """An articulated object's joint value in scene_obs (0 for a fixed one)."""
    return obs[o["scene_obs_index"]] if o["scene_obs_index"] is not None else 0.0


def _interp(o: dict, key: str, q: float) -> np.ndarray:
    values = np.asarray(o[key], dtype=np.float64)
    if o["joint_values"][0] is None:
        return values[0]
    xs = np.asarray(o["joint_values"], dtype=np.float64)
    return np.array([np.interp(q, xs, values[:, k]) for k in range(3)])


def box_corners(lo, hi) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box [lo, hi]; corner i takes hi where bit (2, 1, 0) of i is set (x, y, z)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    idx = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return np.where(idx == 0, lo, hi)


def block_corners(centre, euler, half_extents) -> np.ndarray:
    """(8, 3) world corners of an oriented block; corner i has signs (bit2, bit1, bit0) on x, y, z."""
    signs = box_corners(-np.ones(3), np.ones(3))
    return np.asarray(centre, dtype=np.float64) + (signs * half_extents) @ euler_to_matrix(euler).T


def object_extents(scene: str, scene_obs) -> dict[str, np.ndarray]:
    """Canonical object -> (8, 3) world corners of its visible 3-D extent for this scene_obs."""
    s = scene_facts(scene)
    obs = _check_obs(scene_obs, 24, "scene_obs")
    out: dict[str, np.ndarray] = {}
    half = block_half_extents(scene)
    for colour, sl in block_slots(scene).items():
        pose = obs[sl]
        out[f"{colour}_block"] = block_corners(pose[:3], pose[3:6], half[colour])
    for name in s["objects"]:
        lo, hi = object_aabb(scene, obs, name)
        if name == "drawer":
            # The rest of the link is inside the desk: keep the front panel, handle and what is pulled out.
            hi = hi.copy()
            hi[1] = min(hi[1], DRAWER_VISIBLE_Y)
        out[name] = box_corners(lo, hi)
    return {k: out[k] for k in CALVIN_OBJECTS}


def object_aabb(scene: str, scene_obs, obj: str) -> tuple[np.ndarray, np.ndarray]:
    """World (min, max) of an articulated or fixed object's visual mesh at this scene_obs (a whole link)."""
    o = scene_facts(scene)["objects"][obj]
    q = _joint(o, _check_obs(scene_obs, 24, "scene_obs"))
    return _interp(o, "aabb_min", q), _interp(o, "aabb_max", q)


def anchor(scene: str, scene_obs, obj: str) -> np.ndarray:
    """A world point on the visible surface of `obj` (block centre; handle bar, panel centre, ...)."""
    obs = _check_obs(scene_obs, 24, "scene_obs")
    if obj in BLOCKS:
        return obs[block_slots(scene)[obj.split("_")[0]]][:3].copy()
    o = scene_facts(scene)["objects"][obj]
    return _interp(o, "anchor", _joint(o, obs))


def block_behind_door(scene: str, scene_obs, colour: str) -> bool:
    """Whether a block sits on the cabinet shelf within the sliding door's x range (the camera sees the door).

    On calvin_sim_mini, crops of blocks flagged this way hold under 10 % block colour on average."""
    obs = _check_obs(scene_obs, 24, "scene_obs")
    pose = obs[block_slots(scene)[colour]]
    slider = scene_facts(scene)["objects"]["slider"]
    lo, hi = _interp(slider, "aabb_min", obs[0]), _interp(slider, "aabb_max", obs[0])
    in_cabinet = pose[1] > lo[1] and pose[2] < hi[2]
    return bool(in_cabinet and lo[0] <= pose[0] <= hi[0])


# -- 2-D boxes ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Box:
    """A 2-D box in pixels of the static image, clipped to it; `raw` keeps the unclipped box."""

    x0: float
    y0: float
    x1: float
    y1: float
    raw: tuple[float, float, float, float]
    clipped: bool = False  # the unclipped box crosses the image border (the object is cut)
    hidden: bool = False  # known to be out of sight (a block behind the sliding door)
    gripper_overlap: float | None = None  # fraction of the box the gripper covers (None: robot_obs not given)

    @classmethod
    def from_points(cls, uv: np.ndarray, width: int = IMAGE_SIZE, height: int = IMAGE_SIZE, **kw) -> Box:
        raw = (float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()))
        x0, y0 = min(max(raw[0], 0.0), width), min(max(raw[1], 0.0), height)
        x1, y1 = min(max(raw[2], 0.0), width), min(max(raw[3], 0.0), height)
        clipped = raw[0] < 0 or raw[1] < 0 or raw[2] > width or raw[3] > height
        return cls(x0, y0, x1, y1, raw, clipped, **kw)

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return max(self.width, 0.0) * max(self.height, 0.0)

    @property
    def visible(self) -> bool:
        """Some of the box lies inside the image and nothing known hides it."""
        return self.area > 0 and not self.hidden

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x0, self.y0, self.x1, self.y1)

    def pixels(self, pad: float = 0.0) -> tuple[int, int, int, int]:
        """Integer slice bounds (x0, y0, x1, y1) covering the box plus `pad`, inside the image."""
        x0, y0 = int(np.floor(max(self.x0 - pad, 0))), int(np.floor(max(self.y0 - pad, 0)))
        x1, y1 = int(np.ceil(min(self.x1 + pad, IMAGE_SIZE))), int(np.ceil(min(self.y1 + pad, IMAGE_SIZE)))
        return x0, y0, x1, y1

    def intersection(self, other: Box) -> float:
        w = min(self.x1, other.x1) - max(self.x0, other.x0)
        h = min(self.y1, other.y1) - max(self.y0, other.y0)
        return max(w, 0.0) * max(h, 0.0)

    def iou(self, other: Box) -> float:
        inter = self.intersection(other)
        union = self.area + other.area - inter
        return inter / union if union > 0 else 0.0


def gripper_segment(robot_obs) -> np.ndarray:
    """(2, 3) world points: the tcp (between the fingertips) and the wrist above the hand."""
    robot = _check_obs(robot_obs, 15, "robot_obs")
    tcp = robot[:3]
    return np.stack([tcp, tcp - GRIPPER_HAND * euler_to_matrix(robot[3:6])[:, 2]])  # tcp z points out of the fingers


def gripper_box(robot_obs, scene: str, radius: float = GRIPPER_RADIUS) -> Box:
    """2-D box of the gripper (fingers, hand, wrist) in `scene`'s static image: a capsule of `radius` round its segment."""
    cam = static_camera(scene)
    seg = gripper_segment(robot_obs)
    uv = cam.project(seg)
    r_px = radius * cam.projection[0, 0] * cam.width / 2 / cam.depth(seg)
    pts = np.concatenate([uv - r_px[:, None], uv + r_px[:, None]])
    return Box.from_points(pts, cam.width, cam.height)


def gripper_overlap(box: Box, robot_obs, scene: str, radius: float = GRIPPER_RADIUS) -> float:
    """Fraction of `box` covered by the gripper's 2-D box (an upper bound on occlusion by the gripper)."""
    return _covered(box, gripper_box(robot_obs, scene, radius))


def _covered(box: Box, grip: Box) -> float:
    return box.intersection(grip) / box.area if box.area > 0 else 0.0


def cut_by_border(box: Box) -> bool:
    """Whether the object's projected box crosses the image border."""
    return box.clipped


def object_boxes(scene: str, scene_obs, robot_obs=None) -> dict[str, Box]:
    """Canonical object -> 2-D box in the 200x200 static image, for every name in CALVIN_OBJECTS."""
    cam = static_camera(scene)
    grip = None if robot_obs is None else gripper_box(robot_obs, scene)
    obs = _check_obs(scene_obs, 24, "scene_obs")
    boxes = {}
    for name, corners in object_extents(scene, obs).items():
        hidden = name in BLOCKS and block_behind_door(scene, obs, name.split("_")[0])
        box = Box.from_points(cam.project(corners), cam.width, cam.height, hidden=hidden)
        if grip is not None:
            box = replace(box, gripper_overlap=_covered(box, grip))
        boxes[name] = box
    return boxes
