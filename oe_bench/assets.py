"""Images a suite shows: VOS object images for the one ObjectPool and the hard level's image transforms.

The object images are frame crops or a user folder.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from oe_data import images
from oe_data.config import ConvertConfig
from oe_data.errors import ConfigError
from oe_data.objects import filters
from oe_data.objects.bank import build_crops
from oe_data.objects.filters import PoolConfig
from oe_data.objects.pool import ObjectPool
from oe_data.render import backgrounds
from oe_data.sources.calvin import scene as calvin_scene
from oe_data.sources.calvin import CalvinSplit

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".webp", ".bmp")
MAX_USER_SIDE = 224  # user images are shrunk to at most this many pixels per side (web photos can be huge)


# The suite's pool settings, where they differ from the bank's (oe_data.objects.filters.PoolConfig):
# the light bulb of scenes A and D is always 75% inside the image, so base needs min_inside at most 0.75 (0.7, as
# the bank) or it has no light bulb at all.
SUITE_POOL = PoolConfig(min_inside=0.7)
# A suite image is the whole picture of its object: a kept crop is dropped when more than 10% of its box is
# covered by something nearer the camera (the arm, the sliding door), stricter than the bank's 15% (training
# draws another crop per example); sim depth is stored to ~2 mm, hence the smaller margin.
SUITE_OCCLUSION = replace(SUITE_POOL, max_occlusion=0.1, occlusion_margin=0.015)


@dataclass(frozen=True)
class ObjectImage:
    """One image of an object, with where the object lies inside it (frame crops) and where it came from."""

    object: str
    image: np.ndarray  # (H, W, 3) uint8 RGB
    rect: tuple[int, int, int, int] | None  # x, y, w, h of the object's box inside `image`; None for user images
    provenance: dict
    status: str = "ok"  # suite images are drawn from as they are (ObjectPool's review status)

    @property
    def scene(self) -> str | None:
        return self.provenance.get("scene")


# -- frame crops ------------------------------------------------------------------------------------


def _occluded(split: CalvinSplit, crop, cfg: PoolConfig) -> float:
    """Share of the crop's box nearer the camera than the object's nearest corner (something covers it)."""
    model = split.scene_model
    frame = split.read(crop.frame_index, (model.depth, *model.vectors))
    nearest = model.near_depth(crop.scene, crop.object, frame)
    return filters.occluded_fraction(frame[model.depth], crop.box, nearest, cfg.occlusion_margin)


def crop_pool(splits: Sequence[CalvinSplit], scenes: Iterable[str], objects: Sequence[str], seed: int,
              frames_per_scene: int = 64) -> tuple[ObjectPool, Counter]:
    """Static-camera crops of `objects` from the frames of `scenes` (scene-state boxes, bank filters, depth check)."""
    scenes = set(scenes)
    convert_cfg = ConvertConfig(objects_per_scene=frames_per_scene, seed=seed)
    items: list[ObjectImage] = []
    dropped: Counter = Counter()
    for split in splits:
        if not scenes & set(split.scenes):
            continue
        crops, filtered = build_crops(split, convert_cfg, cfg=SUITE_POOL)
        dropped.update(filtered)
        for crop in crops:
            if crop.scene not in scenes or crop.object not in objects or crop.status != "ok":
                continue
            covered = _occluded(split, crop, SUITE_OCCLUSION)
            if covered > SUITE_OCCLUSION.max_occlusion:
                dropped["occluded"] += 1
                continue
            x0, y0, _, _ = filters.crop_bounds(crop.box, calvin_scene.IMAGE_SIZE, calvin_scene.IMAGE_SIZE, SUITE_POOL)
            bx = crop.box
            rect = (int(round(bx[0] - x0)), int(round(bx[1] - y0)),
                    max(int(round(bx[2] - bx[0])), 1), max(int(round(bx[3] - bx[1])), 1))
            provenance = {"source": "frame", "split": split.name, "scene": crop.scene, "frame": crop.frame_index,
                          "box": [round(v, 2) for v in crop.box], "crop_id": crop.crop_id,
                          "occluded": round(covered, 3)}
            items.append(ObjectImage(crop.object, images.decode(crop.image), rect, provenance))
    return ObjectPool(items), dropped


# -- a user folder ----------------------------------------------------------------------------------


def folder_pool(path: str | Path, objects: Sequence[str]) -> ObjectPool:
    """Images from DIR/<object>/*.png|jpg (object names or aliases: red_block, "sliding door", ...)."""
    root = Path(path)
    if not root.is_dir():
        raise ConfigError("object image folder does not exist or is not a directory", root)
    items: list[ObjectImage] = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        obj = calvin_scene.canonical_object(sub.name)
        if obj is None or obj not in objects:
            raise ConfigError(f"folder '{sub.name}' names no object a suite shows; use one of {', '.join(objects)}", sub)
        for file in sorted(f for f in sub.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES):
            data = file.read_bytes()
            try:
                rgb = images.decode(data)
            except ValueError:
                raise ConfigError("is not a decodable image", file) from None
            scale = MAX_USER_SIDE / max(rgb.shape[:2])
            if scale < 1:
                size = (max(int(round(rgb.shape[1] * scale)), 1), max(int(round(rgb.shape[0] * scale)), 1))
                rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
            provenance = {"source": "folder", "file": f"{sub.name}/{file.name}",
                          "sha256": hashlib.sha256(data).hexdigest()}
            items.append(ObjectImage(obj, rgb, None, provenance))
    if not items:
        raise ConfigError(
            f"object image folder holds no images (expected DIR/<object>/*{'|*'.join(IMAGE_SUFFIXES)}, "
            f"objects: {', '.join(objects)})",
            root,
        )
    return ObjectPool(items)


# -- hard: appearance change of an object image -----------------------------------------------------


def foreground_mask(image: np.ndarray, rect: tuple[int, int, int, int]) -> np.ndarray | None:
    """GrabCut foreground (uint8 0/255) initialised with the object's box; None when it finds no plausible object."""
    x, y, w, h = rect
    H, W = image.shape[:2]
    if w < 3 or h < 3 or x <= 0 and y <= 0 and x + w >= W and y + h >= H:
        return None  # GrabCut needs some background outside the rectangle
    mask = np.zeros((H, W), np.uint8)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(0)  # GrabCut's k-means initialisation draws from OpenCV's global RNG
    try:
        cv2.grabCut(cv2.cvtColor(image, cv2.COLOR_RGB2BGR), mask, (x, y, w, h), bgd, fgd, 4, cv2.GC_INIT_WITH_RECT)
    except cv2.error:
        return None
    fg = np.where((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD), 255, 0).astype(np.uint8)
    share = (fg[y:y + h, x:x + w] > 0).mean()
    return fg if 0.2 <= share <= 0.97 else None


def _soft_rect(h: int, w: int, feather: float) -> np.ndarray:
    mask = np.zeros((h, w), np.uint8)
    inset = max(int(round(feather)), 1)
    mask[inset:h - inset, inset:w - inset] = 255
    return mask


def draw_hard_background(rng: np.random.Generator) -> str:
    """One of the held-out background kinds, uniformly (hard VOS images are set on one)."""
    kinds = sorted(backgrounds.HARD)
    return kinds[int(rng.integers(len(kinds)))]


def appearance_change(item: ObjectImage, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """A strongly changed view of the object: new background, scale, rotation, lighting/colour shift, blur, noise.

    Never a flip: a mirrored object could swap what "left" and "right" mean to the policy.
    Blocks (compact, movable) are cut out with GrabCut; fixtures keep their context as a feathered patch.
    """
    image = item.image
    h, w = image.shape[:2]
    rect = item.rect or (0, 0, w, h)
    size = int(rng.integers(112, 161))
    fill = float(rng.uniform(0.45, 0.8))
    angle = float(rng.uniform(-30.0, 30.0))
    shift = rng.uniform(-0.08, 0.08, 2)
    kind = draw_hard_background(rng)
    bg = backgrounds.background(kind, rng, size)
    gain, contrast, gamma = (float(v) for v in (rng.uniform(0.7, 1.3), rng.uniform(0.7, 1.3), rng.uniform(0.75, 1.35)))
    tint = rng.uniform(0.92, 1.08, 3)  # small enough that red and pink blocks keep their colour
    blur = float(rng.uniform(0.4, 1.6))
    noise_sigma = float(rng.uniform(0.0, 6.0))

    cutout = item.object in calvin_scene.BLOCKS
    mask = foreground_mask(image, rect) if cutout and item.rect is not None else None
    if mask is None:
        # The whole image as a patch: scale it by its own size, not the object's box.
        rect, mask = (0, 0, w, h), _soft_rect(h, w, 0.04 * max(h, w))
    x, y, rw, rh = rect
    scale = fill * size / max(rw, rh)
    centre = (x + rw / 2.0, y + rh / 2.0)
    m = cv2.getRotationMatrix2D(centre, angle, scale)
    m[:, 2] += np.array([size / 2.0, size / 2.0]) - np.array(centre) + shift * size
    obj = cv2.warpAffine(image, m, (size, size), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    alpha = cv2.warpAffine(mask, m, (size, size), flags=cv2.INTER_LINEAR, borderValue=0)
    alpha = cv2.GaussianBlur(alpha, (0, 0), 1.0).astype(np.float32)[..., None] / 255.0
    out = obj.astype(np.float32) * alpha + bg.astype(np.float32) * (1.0 - alpha)
    out = 255.0 * (out / 255.0) ** gamma
    out = ((out - 128.0) * contrast + 128.0) * gain * tint
    out = cv2.GaussianBlur(np.clip(out, 0, 255).astype(np.float32), (0, 0), blur)
    out = out + rng.normal(0.0, noise_sigma, out.shape)
    params = {"mask": "grabcut" if cutout and rect != (0, 0, w, h) else "patch", "background": kind, "size": size,
              "fill": round(fill, 3), "rotation": round(angle, 2), "gain": round(gain, 3),
              "contrast": round(contrast, 3), "gamma": round(gamma, 3), "tint": [round(float(t), 3) for t in tint],
              "blur_sigma": round(blur, 2), "noise_sigma": round(noise_sigma, 2)}
    return np.clip(np.rint(out), 0, 255).astype(np.uint8), params


# -- hard: viewpoint change of goal / demo frames -----------------------------------------------------

VIEW_KINDS = ("perspective", "zoom", "rotate", "wrist")


def draw_view(rng: np.random.Generator, size: int = calvin_scene.IMAGE_SIZE) -> dict:
    """Parameters of one viewpoint change, drawn once and applied to every frame of a sample (like torchvision v2)."""
    kind = VIEW_KINDS[int(rng.integers(len(VIEW_KINDS)))]
    if kind == "perspective":
        # A random convex quadrilateral inside the image is stretched to the full frame: a tilted, closer view.
        inset = rng.uniform(0.0, 0.16, (4, 2)) * size
        return {"kind": kind, "inset": np.round(inset, 2).tolist()}
    if kind == "zoom":
        side = float(rng.uniform(0.6, 0.85))
        corner = rng.uniform(0.0, 1.0 - side, 2)
        return {"kind": kind, "side": round(side, 4), "corner": np.round(corner, 4).tolist()}
    if kind == "rotate":
        angle = float(rng.uniform(4.0, 12.0) * (1 if rng.uniform() < 0.5 else -1))
        return {"kind": kind, "angle": round(angle, 2)}
    return {"kind": "wrist"}


def apply_view(rgb: np.ndarray, view: dict) -> np.ndarray:
    """One static-camera frame under `view` (the wrist view is chosen by the caller: it is another camera)."""
    h, w = rgb.shape[:2]
    kind = view["kind"]
    if kind == "perspective":
        inset = np.asarray(view["inset"], np.float32)
        src = np.float32([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]])
        signs = np.float32([[1, 1], [-1, 1], [-1, -1], [1, -1]])
        m = cv2.getPerspectiveTransform(src + signs * inset, src)
        return cv2.warpPerspective(rgb, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if kind == "zoom":
        side = view["side"]
        x0, y0 = int(round(view["corner"][0] * w)), int(round(view["corner"][1] * h))
        cw, ch = max(int(round(side * w)), 1), max(int(round(side * h)), 1)
        return cv2.resize(rgb[y0:y0 + ch, x0:x0 + cw], (w, h), interpolation=cv2.INTER_CUBIC)
    if kind == "rotate":
        theta = np.radians(abs(view["angle"]))
        cover = float(np.cos(theta) + np.sin(theta))  # the zoom that keeps the rotated corners outside the frame
        m = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), view["angle"], cover)
        return cv2.warpAffine(rgb, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if kind == "wrist":
        return rgb
    raise ValueError(f"unknown view kind {kind!r}")


def camera_of(view: Mapping | None) -> str:
    """Which camera key a view reads: the wrist view is the gripper camera, every other the static one."""
    return "rgb_gripper" if view is not None and view["kind"] == "wrist" else "rgb_static"
