"""manifest.json: the commit point of a conversion, and the description a reader trusts."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from oe_data import __version__, layout
from oe_data.errors import ShardError
from oe_data.stats import merge

CONVENTIONS = {
    "window_end": "inclusive: a window (start, end) covers frames start..end, as CALVIN's reference loaders read info.indx",
    "frame_index": "the CALVIN frame id, local to the split folder",
    "actions": "rel_actions are CALVIN's relative actions in [-1, 1] (gripper -1 close / +1 open); actions are absolute",
}


def build_manifest(source: dict, config: dict, plan: dict, identity: dict, records: list[dict], resource_files: dict,
                   not_built: dict[str, str] | None = None, oif: dict | None = None, skipped: dict | None = None) -> dict:
    """The manifest of a finished conversion, from plain data only.

    `source` is the source's `metadata()`, `config` the config's `to_dict()`, `plan` the plan summary (windows,
    vgr_candidates, frames_needed), `records` the jobs' completion records, `resource_files` the objects/ entries,
    `oif` the OIF styles drawn from (when OIF was built), `skipped` the --on-error skip section (see on_error.py).
    """
    subsets = list(config["subsets"])
    shards: dict = {"frames": [], "samples": {s: [] for s in subsets}, "objects": [], "mcap": []}
    tasks: dict[str, Counter] = {s: Counter() for s in subsets}
    degenerate: Counter = Counter()
    drawn: dict[str, dict[str, Counter]] = {}
    for record in records:
        for rel, entry in record["files"].items():
            entry = {"path": rel, **entry}
            top = rel.split("/")[0]
            if top == layout.FRAMES_DIR:
                shards["frames"].append({**entry, "first_frame": record["frames"]["first"], "last_frame": record["frames"]["last"]})
            elif top == layout.SAMPLES_DIR:
                shards["samples"][rel.split("/")[1]].append(entry)
            elif top == layout.MCAP_DIR:
                shards["mcap"].append(entry)
        for subset, counts in record["counts"].items():
            tasks[subset].update(counts)
        degenerate.update(record["skipped"])
        for subset, keys in record.get("drawn", {}).items():
            for key, values in keys.items():
                drawn.setdefault(subset, {}).setdefault(key, Counter()).update(values)
    for rel, entry in sorted(resource_files.items()):
        shards["objects"].append({"path": rel, **entry})
    return {
        "kind": layout.MANIFEST_KIND,
        "format_version": layout.FORMAT_VERSION,
        "tool": {"name": "oe-vla", "version": __version__},
        "identity": identity,
        "source": source,
        "config": config,
        "conventions": CONVENTIONS,
        "plan": plan,
        "shards": shards,
        "counts": {
            "frames": int(sum(r["frames"]["count"] for r in records)),
            "samples": {s: int(sum(tasks[s].values())) for s in subsets},
            "tasks": {s: dict(sorted(tasks[s].items())) for s in subsets},
            "skipped": {s: int(degenerate[s]) for s in subsets},
            # What the samples drew, from each sample's provenance (e.g. OIF style, font, background).
            "drawn": {s: {k: dict(sorted(v.items())) for k, v in sorted(keys.items())} for s, keys in sorted(drawn.items())},
        },
        # Subsets asked for that this source cannot make (e.g. VOS without a scene model or detector), and why.
        **({"not_built": dict(not_built)} if not_built else {}),
        **({"oif": oif} if oif is not None else {}),
        **(skipped or {}),
        "stats": _finite_stats(records),
    }


def _finite_stats(records: list[dict]) -> dict:
    """The merged statistics; a non-finite value (the source is checked when read) is a bug, never written."""
    keys = records[0]["stats"] if records else {}  # one entry per vector of the source, in its order
    stats = {key: merge([r["stats"][key] for r in records]) for key in keys}
    for key, entry in stats.items():
        for name, values in entry.items():
            if isinstance(values, list) and not np.isfinite(np.asarray(values, dtype=np.float64)).all():
                raise ShardError(f"statistics '{key}.{name}' are not finite", layout.MANIFEST)
    return stats


def load_manifest(root: str | Path) -> dict:
    """Read and check a shard set's manifest; a folder without one is never a valid shard set."""
    root = Path(root)
    path = root / layout.MANIFEST
    if not root.is_dir():
        raise ShardError("is not a directory", root)
    if not path.exists():
        if (root / layout.JOBS_DIR).exists():
            hint = " (an interrupted conversion: rerun the same convert with --resume)"
        elif any((root / d).is_dir() for d in (layout.FRAMES_DIR, layout.SAMPLES_DIR)):
            hint = " (its manifest was deleted or never written: convert the source again into an empty --out)"
        else:
            hint = ""
        raise ShardError(f"has no {layout.MANIFEST}; not a complete shard set{hint}", root)
    try:
        manifest = json.loads(path.read_text())
    except ValueError as exc:
        raise ShardError(f"is not valid JSON ({exc})", path) from None
    if not isinstance(manifest, dict) or manifest.get("kind") != layout.MANIFEST_KIND:
        raise ShardError(f"is not an oe-data shard-set manifest (no \"kind\": \"{layout.MANIFEST_KIND}\")", path)
    version = manifest.get("format_version")
    if version != layout.FORMAT_VERSION:
        raise ShardError(
            f"format version {version!r} is not supported (this oe-vla reads version {layout.FORMAT_VERSION}); "
            "reconvert with this version of oe-data",
            path,
        )
    return manifest


def looks_like_shard_set(path: str | Path) -> bool:
    """A shard set's files are here (complete or not): its manifest, or its frames/, samples/ or .jobs/ folder."""
    path = Path(path)
    return (path / layout.MANIFEST).exists() or any(
        (path / d).is_dir() for d in (layout.FRAMES_DIR, layout.SAMPLES_DIR, layout.JOBS_DIR)
    )


def shard_roots(path: str | Path) -> list[Path]:
    """The shard sets at `path`: itself, or each split folder of a converted dataset root (training/, validation/)."""
    path = Path(path)
    if looks_like_shard_set(path) or not path.is_dir():
        load_manifest(path)  # raises the precise error unless it is complete
        return [path]
    roots = sorted(p for p in path.iterdir() if p.is_dir() and looks_like_shard_set(p))
    if not roots:
        load_manifest(path)  # raises the precise error
    for root in roots:
        load_manifest(root)  # an incomplete split is an error, never silently left out
    return roots
