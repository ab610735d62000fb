"""Summaries for `oe-data info`: of a source (any registered kind), or of a shard set."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from oe_data.shards.manifest import load_manifest, looks_like_shard_set, shard_roots
from oe_data.sources.registry import open_source


def source_info(path: str | Path, cameras: tuple[str, ...] | None = None) -> dict:
    """Per split: its kind, counts, frames per scene, tasks, cameras, vectors, fps and VOS object vocabulary."""
    from oe_data.config import ConvertConfig
    from oe_data.objects.bank import bank_vocabulary

    out = {}
    for name, split in open_source(path, cameras=cameras).splits.items():
        scenes = Counter()
        for e in split.episodes:
            scenes[split.scene_of(e.start)] += len(e)
        out[name] = {
            "path": str(split.path),
            "frames": split.num_frames,
            "episodes": len(split.episodes),
            "windows": len(split.windows),
            "frames_per_scene": dict(sorted(scenes.items())),
            "tasks": dict(sorted(Counter(w.task for w in split.windows).items())),
            "kind": split.metadata()["kind"],
            "fps": split.fps,
            "cameras": {c.name: list(c.shape) for c in split.cameras},
            "vectors": {v.name: v.dim for v in split.vectors},
            # What VOS detects without --vocabulary: the source's own vocabulary, else one extracted from its tasks.
            "vocabulary": dict(bank_vocabulary(split, ConvertConfig()).phrases),
            "vocabulary_from": "source" if split.vocabulary is not None else "task texts",
        }
    return out


def shard_info(path: str | Path) -> dict:
    out = {}
    for root in shard_roots(path):
        m = load_manifest(root)
        out[root.name] = {
            "path": str(root),
            "source": m["source"]["path"],
            "frames": m["counts"]["frames"],
            "samples": m["counts"]["samples"],
            "skipped": m["counts"]["skipped"],
            "tasks": m["counts"]["tasks"],
            "scenes": m["source"]["scenes"],
            "kind": m["source"]["kind"],
            "not_built": m.get("not_built", {}),
            "bytes": sum(e["bytes"] for kind in ("frames", "objects", "mcap") for e in m["shards"].get(kind, []))
            + sum(e["bytes"] for parts in m["shards"]["samples"].values() for e in parts),
            "objects": bank_size(root, m),
        }
    return out


def bank_size(root: Path, manifest: dict) -> dict | None:
    """Crops per status and per object of a shard set's VOS bank (as reviewed), or None when it has none."""
    entries = manifest["shards"].get("objects", [])
    if not entries:
        return None
    from oe_data.shards.files import read_table

    statuses: Counter = Counter()
    objects: Counter = Counter()
    for e in entries:
        table = read_table(Path(root) / e["path"]).select(["object", "status"])
        for obj, status in zip(table.column("object").to_pylist(), table.column("status").to_pylist()):
            statuses[status] += 1
            objects[obj] += status != "rejected"
    return {"crops": sum(statuses.values()), "statuses": dict(sorted(statuses.items())),
            "usable_per_object": dict(sorted(objects.items())),
            "frames_per_scene": manifest.get("config", {}).get("objects_per_scene"),
            "from": entries[0].get("settings", {}).get("from")}


def is_shard_path(path: str | Path) -> bool:
    """A shard set, or a folder of them (a converted dataset root), even one whose manifest is missing."""
    path = Path(path)
    return looks_like_shard_set(path) or (path.is_dir() and any(looks_like_shard_set(p) for p in path.iterdir() if p.is_dir()))
