"""Hard VOS images: each object rendered alone in calvin_env from new viewpoints and light, on a new background.

Scenes A/B/C, cut out by pybullet's segmentation mask: no training or evaluation frame holds them.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from oe_bench import goals
from oe_bench.assets import ObjectImage, draw_hard_background
from oe_data.objects.pool import ObjectPool
from oe_bench.initial_state import ROBOT_OBS
from oe_bench.sim_render import SimRenderer
from oe_data.render import backgrounds
from oe_data.sources.calvin import scene as calvin_scene

VIEWS_PER_SCENE = 2
ATTEMPTS = 3  # views drawn per kept view at most
SIZE = 256  # render size; the cut-out is then scaled to OUT_SIDE
OUT_SIDE = (112, 161)
AZIMUTH_DEG = (-100.0, 20.0)  # world azimuth of the eye around the object (the static camera sits at about -37)
ELEVATION_DEG = (20.0, 60.0)
DISTANCE_M = (0.45, 0.8)
FOV_DEG = (25.0, 40.0)
MIN_PIXELS = 80  # fewer visible object pixels than this (occluded or out of view): the view is skipped
LINKS = {"slider": "slide_link", "drawer": "drawer_link", "button": "button_link", "switch": "switch_link",
         "lightbulb": "light_link", "led": "led_link"}
# Blocks spread over the table (scene D terms: red, blue, pink) so that none hides another.
_BLOCKS_AT = ((0.05, -0.12), (0.23, -0.12), (-0.12, -0.1))


def _stage(rng: np.random.Generator) -> goals.ChainState:
    scene = np.zeros(24)
    scene[1] = rng.uniform(0.0, 0.22)  # drawer partly open
    scene[0] = rng.uniform(0.0, 0.28)
    scene[4], scene[5] = rng.integers(2), rng.integers(2)
    scene[3] = 0.088 * scene[4]
    for k, (x, y) in enumerate(_BLOCKS_AT):
        scene[6 + 6 * k:9 + 6 * k] = (x, y, 0.46)
        scene[11 + 6 * k] = rng.uniform(-np.pi, np.pi)
    places = {"red_block": "table", "blue_block": "table", "pink_block": "table"}
    return goals.ChainState(ROBOT_OBS.copy(), scene, places)


def _segment_id(env, obj: str) -> int:
    import pybullet as p

    if obj in calvin_scene.BLOCKS:
        name = "block_" + obj.split("_")[0]
        return next(o.uid for o in env.scene.movable_objects if o.name == name)
    table = env.scene.fixed_objects[0].uid
    names = [p.getJointInfo(table, j, physicsClientId=env.cid)[12].decode()
             for j in range(p.getNumJoints(table, physicsClientId=env.cid))]
    return table + ((names.index(LINKS[obj]) + 1) << 24)


def render_object(sim: SimRenderer, scene: str, obj: str, rng: np.random.Generator) -> ObjectImage | None:
    """One image of `obj` alone, or None when the drawn view hardly shows it."""
    import pybullet as p

    stage = _stage(rng)
    scene_obs = goals.to_scene(stage, scene)
    env = sim.env(scene)
    env.scene.reset(scene_obs)
    env.robot.reset(stage.robot_obs)
    az, el = np.radians(rng.uniform(*AZIMUTH_DEG)), np.radians(rng.uniform(*ELEVATION_DEG))
    dist, fov = float(rng.uniform(*DISTANCE_M)), float(rng.uniform(*FOV_DEG))
    target = calvin_scene.anchor(scene, scene_obs, obj)
    eye = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    light = rng.normal(size=3)
    light[2] = abs(light[2]) + 0.5  # from above
    colour = rng.uniform(0.75, 1.0, 3)
    view = p.computeViewMatrix(eye.tolist(), target.tolist(), [0, 0, 1])
    proj = p.computeProjectionMatrixFOV(fov=fov, aspect=1.0, nearVal=0.01, farVal=5.0)
    _, _, rgba, _, seg = p.getCameraImage(SIZE, SIZE, view, proj, lightDirection=light.tolist(),
                                          lightColor=colour.tolist(), shadow=1,
                                          flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=env.cid)
    rgb = np.reshape(np.asarray(rgba, np.uint8), (SIZE, SIZE, 4))[:, :, :3]
    mask = np.reshape(np.asarray(seg), (SIZE, SIZE)) == _segment_id(env, obj)
    if mask.sum() < MIN_PIXELS:
        return None
    kind = draw_hard_background(rng)
    side = int(rng.integers(*OUT_SIDE))
    image = _cut_out(rgb, mask, backgrounds.background(kind, rng, SIZE), side)
    record = {"source": "render", "object": obj, "scene": scene, "renderer": "calvin_env TinyRenderer",
              "camera": {"azimuth_deg": round(float(np.degrees(az)), 2), "elevation_deg": round(float(np.degrees(el)), 2),
                         "distance_m": round(dist, 3), "fov_deg": round(fov, 2)},
              "light": {"direction": [round(float(v), 3) for v in light], "colour": [round(float(v), 3) for v in colour]},
              "background": kind, "pixels": int(mask.sum())}
    return ObjectImage(obj, image, None, record)


def _cut_out(rgb: np.ndarray, mask: np.ndarray, bg: np.ndarray, side: int) -> np.ndarray:
    """The object's pixels over `bg`, cropped square around the mask with a margin, scaled to `side`."""
    ys, xs = np.nonzero(mask)
    half = int(max(ys.max() - ys.min(), xs.max() - xs.min()) * 0.65) + 4
    cy, cx = (ys.max() + ys.min()) // 2, (xs.max() + xs.min()) // 2
    alpha = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 0.7)[..., None]
    comp = rgb.astype(np.float32) * alpha + bg.astype(np.float32) * (1 - alpha)
    pad = np.pad(comp, ((half, half), (half, half), (0, 0)), mode="edge")
    crop = pad[cy:cy + 2 * half, cx:cx + 2 * half]
    return np.clip(cv2.resize(crop, (side, side), interpolation=cv2.INTER_AREA), 0, 255).astype(np.uint8)


def render_pool(sim: SimRenderer, scenes: Sequence[str], objects: Sequence[str], seed: int) -> ObjectPool:
    """VIEWS_PER_SCENE renders of every object in every scene (views that hide the object are skipped)."""
    items = []
    for obj in objects:
        for s, scene in enumerate(scenes):
            found = 0
            for k in range(ATTEMPTS * VIEWS_PER_SCENE):
                rng = np.random.default_rng([seed, calvin_scene.CALVIN_OBJECTS.index(obj), s, k])
                item = render_object(sim, scene, obj, rng)
                if item is not None:
                    items.append(item)
                    found += 1
                if found == VIEWS_PER_SCENE:
                    break
    return ObjectPool(items)
