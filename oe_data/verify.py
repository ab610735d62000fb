"""Check a shard set: manifest, checksums, schemas, every frame reference, a sample of decoded images."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oe_data import images
from oe_data.errors import ShardError
from oe_data.schema import CorruptImage, check_image, crc_column
from oe_data.shards.files import sha256
from oe_data.shards.reader import ShardSet


@dataclass
class VerifyReport:
    root: str
    files: int = 0
    frames: int = 0
    samples: dict[str, int] = field(default_factory=dict)
    references: int = 0
    images_decoded: int = 0


def _entries(manifest: dict):
    shards = manifest["shards"]
    for kind in ("frames", "objects", "mcap"):
        for entry in shards.get(kind, []):
            yield kind, entry
    for parts in shards["samples"].values():
        for entry in parts:
            yield "samples", entry


def _arrow_contents(ds: ShardSet):
    """Frame ids, samples per subset and a frame-image getter, from the Arrow shards.

    Opening a part checks its size, schema and structure (shards/reader.py open_part), objects parts included.
    """
    for entry, table in zip(ds.manifest["shards"]["frames"], ds._frame_parts):
        _check_image_crcs(table, ds.root / entry["path"], ds.camera_names)
    # Streamed one at a time: verify's memory does not grow with the number of samples.
    samples = {subset: ds.iter_samples(subset) for subset in ds.manifest["shards"]["samples"]}
    ds.objects  # noqa: B018 (opened for its checks only)

    def frame_images(frame: int) -> dict[str, bytes]:
        return ds.frame_row(frame, tuple(ds.camera_names))

    return ds.frame_indices, samples, frame_images, ds.root / "frames"


def _check_image_crcs(table, path: Path, cameras: list[str]) -> None:
    """Every image of a frames part against its stored crc32 (hashing only, no decoding: see README figures)."""
    frames = table.column("frame_index").to_numpy()
    for key in cameras:
        stored = table.column(crc_column(key)).to_numpy()
        for row, data in enumerate(table.column(key).combine_chunks().to_pylist()):
            try:
                check_image(data, int(stored[row]), key, int(frames[row]))
            except CorruptImage as exc:
                raise ShardError(str(exc), path, int(frames[row])) from None


def _check_skipped(manifest: dict, ids: np.ndarray, where: Path) -> None:
    """With --on-error skip: no listed frame has a row, and the exact counts cover the (bounded) list."""
    items = manifest.get("skipped_items", [])
    frames = np.array([i["id"] for i in items if i["what"] == "frame"], dtype=np.int64)
    present = frames[np.isin(frames, ids)]
    if len(present):
        raise ShardError(f"frame {present[0]} is listed as skipped but has a frames row", where)
    count = manifest.get("skipped_items_count", {"total": len(items)})
    if count["total"] < len(items):
        raise ShardError(f"lists {len(items)} skipped items, its count says {count['total']}", where)


def _mcap_contents(ds: ShardSet):
    """The same, read back from the MCAP recordings of a set converted with --format mcap."""
    from oe_data.shards.mcap_reader import read_mcap

    recordings = [read_mcap(ds.root / e["path"], ds.manifest["source"]) for e in ds.manifest["shards"]["mcap"]]
    ids = np.concatenate([r.frame_index for r in recordings]) if recordings else np.zeros(0, np.int64)
    samples: dict[str, list] = {s: [] for s in ds.manifest["counts"]["samples"]}
    where = {}
    for r in recordings:
        for sample in r.samples:
            samples.setdefault(sample.subset, []).append(sample)
        for pos, frame in enumerate(r.frame_index.tolist()):
            where[frame] = (r, pos)

    def frame_images(frame: int) -> dict[str, bytes]:
        r, pos = where[frame]
        return {key: r.images[key][pos] for key in ds.camera_names}

    return ids, samples, frame_images, ds.root / "mcap"


def verify(root: str | Path, images_to_decode: int = 32, seed: int = 0) -> VerifyReport:
    """Raise ShardError naming the first problem found; return a report when the set is sound."""
    ds = ShardSet(root)
    report = VerifyReport(str(root))
    for kind, entry in _entries(ds.manifest):
        path = ds.root / entry["path"]
        if not path.exists():
            raise ShardError("listed in the manifest but missing", path)
        if path.stat().st_size != entry["bytes"] or sha256(path) != entry["sha256"]:
            raise ShardError("checksum does not match the manifest (corrupt or modified)", path)
        report.files += 1
    arrow = bool(ds.manifest["shards"]["frames"])
    ids, samples, frame_images, frames_where = (_arrow_contents if arrow else _mcap_contents)(ds)
    if len(ids) and np.any(np.diff(ids) <= 0):
        raise ShardError("frame indices are not strictly increasing across parts", frames_where)
    report.frames = len(ids)
    _check_skipped(ds.manifest, ids, ds.root / "manifest.json")
    for subset, subset_samples in samples.items():
        where = ds.root / "samples" / subset if arrow else frames_where
        expected = ds.manifest["counts"]["samples"].get(subset, 0)
        count = 0
        for n, sample in enumerate(subset_samples):
            count += 1
            needed = [sample.start_frame, sample.end_frame, *sample.frames()]
            pos = np.searchsorted(ids, needed)
            bad = [f for f, p in zip(needed, pos) if p >= len(ids) or ids[p] != f]
            if bad:
                raise ShardError(f"sample {sample.sample_id} references missing frame {bad[0]}", where, n)
            lo, hi = np.searchsorted(ids, [sample.start_frame, sample.end_frame])
            if hi - lo != sample.end_frame - sample.start_frame:
                raise ShardError(f"sample {sample.sample_id}: frames {sample.start_frame}..{sample.end_frame} are not all present",
                                 where, n)
            report.references += len(needed)
            for seg in sample.instruction:
                if seg.image is not None and report.images_decoded < images_to_decode:
                    _decode(seg.image, where, n)
                    report.images_decoded += 1
        if count != expected:
            raise ShardError(f"{count} {subset} samples, the manifest counts {expected}", where)
        report.samples[subset] = count
    rng = np.random.default_rng(seed)
    for frame in rng.choice(ids, size=min(images_to_decode, len(ids)), replace=False) if len(ids) else []:
        encoded = frame_images(int(frame))
        for key, shape in ((c.name, tuple(c.shape)) for c in ds.cameras):  # the source's shapes, from the manifest
            img = _decode(encoded[key], frames_where, int(frame))
            if img.shape != shape:
                raise ShardError(f"{key} decodes to {img.shape}, expected {shape}", frames_where, int(frame))
            report.images_decoded += 1
    return report


def _decode(data: bytes, where: Path, index) -> np.ndarray:
    try:
        return images.decode(data)
    except ValueError:
        raise ShardError("holds an image that does not decode", where, index) from None
