"""The VOS object bank: crops of each object, detected on a seeded sample of frames per scene, with provenance;
read back as an oe_data.objects.pool.ObjectPool.

Source-generic through the Source protocol: the crops come from the scene model's camera, or the first observation
camera of a source without one; the scene model (when there is one) cross-checks and filters the boxes (gripper,
crowding, depth occlusion); without one only the image tests apply. The vocabulary is the source's, extended by
--vocabulary; a source without one uses the --vocabulary file alone, else phrases extracted from its window texts
(oe_data/objects/extract.py)."""

from __future__ import annotations

import zlib
from collections import Counter, defaultdict
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pyarrow as pa

from oe_data import images, layout
from oe_data.config import ConvertConfig
from oe_data.detect.base import Detection, Detector, FrameContext
from oe_data.detect.registry import OPEN_VOCABULARY, make_detector
from oe_data.errors import ShardError
from oe_data.subsets.phrases import Vocabulary, load_vocabulary
from oe_data.objects.extract import extract_vocabulary
from oe_data.objects import filters
from oe_data.objects.filters import PoolConfig
from oe_data.objects.pool import ObjectPool
from oe_data.records import Crop  # noqa: F401 - re-exported: the record lives with the others
from oe_data.shards.files import read_table, write_table
from oe_data.shards.writer import ShardSetWriter
from oe_data.sources.protocol import NO_SCENE

STATUSES = ("ok", "flagged", "rejected")
Progress = Callable[[str, str, int, int], None]


def crop_id(obj: str, frame: int, k: int = 0) -> str:
    """Stable id, e.g. "red_block-000123-0" (object, frame, rank of the box in that frame)."""
    return f"{obj}-{frame:06d}-{k}"


# -- which frames -----------------------------------------------------------------------------------


def scene_frames(split, scene: str) -> np.ndarray:
    """Sorted ids of the split's episode frames that belong to `scene`."""
    parts = []
    for ep in split.episodes:
        if split.scene_of(ep.start) == scene == split.scene_of(ep.end):
            parts.append(np.arange(ep.start, ep.end + 1, dtype=np.int64))
        elif scene in (split.scene_of(ep.start), split.scene_of(ep.end)):  # an episode across a scene boundary
            parts.append(np.array([f for f in range(ep.start, ep.end + 1) if split.scene_of(f) == scene], dtype=np.int64))
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


def sample_frames(split, scene: str, n: int, seed: int) -> list[int]:
    """`n` frames of `scene` drawn at random (seeded by seed and scene name), sorted."""
    frames = scene_frames(split, scene)
    rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(b"objects"), zlib.crc32(scene.encode())]))
    k = min(n, len(frames))
    return sorted(int(f) for f in frames[rng.choice(len(frames), size=k, replace=False)]) if k else []


# -- detection and filtering ------------------------------------------------------------------------


def bank_camera(split) -> str:
    """The camera the crops come from: the scene model's, else the source's first observation camera."""
    model = split.scene_model
    return model.camera if model is not None else split.cameras[0].name


def bank_vocabulary(split, config: ConvertConfig) -> Vocabulary:
    """The objects VOS detects and matches: the source's vocabulary extended by --vocabulary; for a source without
    one, the --vocabulary file alone, else the phrases extracted from the source's window texts."""
    aliases = getattr(split, "vocabulary_aliases", None)  # the source's names for its objects ("sliding door")
    if split.vocabulary is not None:
        return load_vocabulary(config.vocabulary, split.vocabulary, aliases)
    if config.vocabulary is not None:
        return load_vocabulary(config.vocabulary, {}, aliases)
    return Vocabulary(extract_vocabulary(w.text for w in split.windows))


def frame_reader(split, model, camera: str) -> Callable[[list[int]], list[dict[str, np.ndarray]]]:
    """Reads a batch of sorted unique frames: the bank's `camera`, and with the split's scene `model` the vectors
    it reads and its depth image where the source has one. Without a model the batch is streamed (iter_frames:
    a LeRobot video is decoded once through the batch, not from a keyframe per frame)."""
    if model is None:
        def stream(frames: list[int]) -> list[dict[str, np.ndarray]]:
            read = dict(split.iter_frames(frames, (camera,)))
            return [read[f] for f in frames]

        return stream
    keys, optional = (model.camera, *model.vectors), ((model.depth,) if model.depth else ())
    return lambda frames: [split.read(f, keys, optional=optional) for f in frames]


def judge(det: Detection, image: np.ndarray, arrays: dict, context: FrameContext, model, refs: dict | None,
          open_vocabulary: bool, cfg: PoolConfig) -> tuple[str, str | None]:
    """(status, rejection reason) of one detection before the duplicate test; `refs` (the model's boxes) is None
    for a source without a scene model or a scene it does not know."""
    h, w = image.shape[:2]
    ref = None if refs is None else refs.get(det.object)
    if filters.too_small(det.box, cfg):
        return "rejected", "too_small"
    if filters.cut_by_border(det.box, w, h, ref, cfg):
        return "rejected", "cut_by_border"
    if refs is None:
        return "ok", None
    if model.gripper_overlap(context.scene, det.box, arrays) > cfg.max_gripper_overlap:
        return "rejected", "gripper"
    if filters.crowded(det.box, det.object, refs, cfg):
        return "rejected", "crowded"
    depth = arrays.get(model.depth) if model.depth else None
    near = model.near_depth(context.scene, det.object, arrays) if depth is not None else None
    if near is not None and filters.occluded_fraction(depth, det.box, near, cfg.occlusion_margin) > cfg.max_occlusion:
        return "rejected", "occluded"
    if open_vocabulary and (ref is None or not ref.visible or filters.iou(det.box, ref) < cfg.min_iou):
        return "flagged", None
    return "ok", None


def detect_crops(split, frames: Sequence[int], objects: Sequence[str], detector: Detector, cfg: PoolConfig,
                 kept: dict[str, list[np.ndarray]], filtered: Counter, progress=None) -> list[Crop]:
    """Crops of `objects` in `frames` (sorted, unique); `kept` (thumbnails per object) and `filtered` carry over
    between calls."""
    open_vocabulary = detector.name in OPEN_VOCABULARY
    model, camera = split.scene_model, bank_camera(split)  # once: a CALVIN split builds its model per access
    read = frame_reader(split, model, camera)
    crops = []
    for i in range(0, len(frames), cfg.batch_size):
        batch = list(frames[i : i + cfg.batch_size])
        arrays = read(batch)
        contexts = [FrameContext(f, split.scene_of(f), a.get("scene_obs"), a.get("robot_obs")) for f, a in zip(batch, arrays)]
        rgb = [a[camera] for a in arrays]
        found = detector.detect(rgb, objects, contexts)
        for frame, image, arr, context, dets in zip(batch, rgb, arrays, contexts, found):
            # A scene the model has no facts for gets the image tests only, as a source without a model does.
            refs = model.object_boxes(context.scene, arr) if model is not None and model.knows(context.scene) else None
            rank: Counter = Counter()
            for det in sorted(dets, key=lambda d: objects.index(d.object) if d.object in objects else len(objects)):
                status, reason = judge(det, image, arr, context, model, refs, open_vocabulary, cfg)
                k = rank[det.object]
                rank[det.object] += 1
                if status == "rejected":
                    filtered[reason] += 1
                    continue
                x0, y0, x1, y1 = filters.crop_bounds(det.box, image.shape[1], image.shape[0], cfg)
                pixels = image[y0:y1, x0:x1]
                thumb = filters.thumbnail(pixels, cfg)
                if filters.is_duplicate(thumb, kept[det.object], cfg):
                    filtered["duplicate"] += 1
                    continue
                kept[det.object].append(thumb)
                box = tuple(float(np.float32(v)) for v in det.box)
                crops.append(Crop(crop_id(det.object, frame, k), det.object, frame, context.scene, box,
                                  images.encode(pixels, "png"), detector.name, float(np.float32(det.score)), status))
        if progress is not None:
            progress(len(batch))
    return crops


def build_crops(split, config: ConvertConfig, detector: Detector | None = None, cfg: PoolConfig = PoolConfig(),
                progress: Progress | None = None) -> tuple[list[Crop], Counter]:
    """Every crop of the bank (sorted by object, scene, frame) and the count of filtered boxes per reason."""
    objects = bank_vocabulary(split, config).objects
    detector = detector or make_detector(config.detector, config.detector_model, scene_model=split.scene_model)
    scenes = split.scenes or [NO_SCENE]  # a source without scenes samples all its frames as one
    per_scene = {scene: sample_frames(split, scene, config.objects_per_scene, config.seed) for scene in scenes}
    total = sum(len(f) for f in per_scene.values())

    def tick(n: int) -> None:
        if progress is not None:
            progress("frames", "objects", n, total)

    kept: dict[str, list[np.ndarray]] = defaultdict(list)
    filtered: Counter = Counter()
    crops: list[Crop] = []
    for scene, frames in per_scene.items():
        crops.extend(detect_crops(split, frames, objects, detector, cfg, kept, filtered, tick))
    order = {o: n for n, o in enumerate(objects)}
    crops.sort(key=lambda c: (order.get(c.object, len(order)), c.object, c.scene, c.frame_index, c.crop_id))
    return crops, filtered


def build_bank(split, out: Path, config: ConvertConfig, progress: Progress | None = None,
               detector: Detector | None = None, cfg: PoolConfig = PoolConfig()) -> dict[str, dict]:
    """Driver side: detect, crop and filter, write objects/part-00000.arrow; returns {rel_path: shard entry}."""
    crops, filtered = build_crops(split, config, detector, cfg, progress)
    rel = layout.objects_part(0)
    entry = ShardSetWriter(out).objects(crops)
    entry["objects"] = dict(sorted(Counter(c.object for c in crops).items()))
    entry["filtered"] = dict(sorted(filtered.items()))
    entry["settings"] = {"detector": config.detector, **asdict(cfg)}  # how the bank was made
    return {rel: entry}


def read_bank_crops(root: Path) -> pa.Table:
    """Every crop (any status) of a finished shard set's object bank; a one-line error when it has none."""
    from oe_data.shards.manifest import load_manifest

    entries = load_manifest(root)["shards"].get("objects", [])
    if not entries:
        raise ShardError("has no object bank to reuse (--objects needs a shard set converted with vos)", root)
    return pa.concat_tables([read_objects(Path(root) / e["path"]) for e in entries])


def copy_bank(source: Path, out: Path) -> dict[str, dict]:
    """Driver side, --objects: the bank of `source` (statuses as reviewed) becomes this conversion's bank."""
    table = read_bank_crops(source)
    rel = layout.objects_part(0)
    entry = write_table(Path(out) / rel, table)
    statuses = table.column("status").to_pylist()
    entry["objects"] = dict(sorted(Counter(o for o, s in zip(table.column("object").to_pylist(), statuses)
                                           if s != "rejected").items()))
    entry["settings"] = {"from": str(source), "statuses": dict(sorted(Counter(statuses).items()))}
    return {rel: entry}


# -- reading ----------------------------------------------------------------------------------------


def read_objects(path: Path) -> pa.Table:
    if not Path(path).exists():
        raise ShardError("object bank is missing (build it with a conversion that includes vos)", path)
    return read_table(path)


def load_bank(out: Path, config: ConvertConfig, split=None) -> ObjectPool:
    """Worker side: the pool of the bank that build_bank wrote into `out` (read once per process), matching
    `split`'s bank vocabulary (without a split: the built-in one extended by --vocabulary)."""
    table = read_objects(Path(out) / layout.objects_part(0))
    vocabulary = load_vocabulary(config.vocabulary) if split is None else bank_vocabulary(split, config)
    return ObjectPool.from_table(table, vocabulary)
