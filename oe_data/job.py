"""One conversion job: a contiguous run of needed frames, read and encoded once, plus the samples starting there."""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oe_data import layout, on_error
from oe_data.config import ConvertConfig
from oe_data.errors import OEError
from oe_data.on_error import readable_frames
from oe_data.plan import sample_rng
from oe_data.progress import frames_done
from oe_data.records import Frame, tally_provenance
from oe_data.resources import load_resources
from oe_data.schema import frame_to_row, frames_schema
from oe_data.shards.files import sha256
from oe_data.shards.writer import ShardSetWriter
from oe_data.sources.protocol import Source
from oe_data.sources.registry import SourceRef
from oe_data.subsets import registry
from oe_data.subsets.base import BuildContext, PlanItem
from oe_data.stats import RunningStats


@dataclass(frozen=True)
class JobSpec:
    index: int
    source: SourceRef  # reopened in the worker (cached per process)
    out: str
    config: ConvertConfig
    frames: np.ndarray  # sorted int64 ids of the frames this job reads (compact when pickled to workers)
    items: tuple[PlanItem, ...]  # samples whose window starts inside this job's frames
    on_error: str = "fail"  # fail | skip (on_error.py)


def is_complete(spec: JobSpec) -> bool:
    """A job is complete when its record exists, was made under the same --on-error mode (a skip record carries
    what drop_referencing needs, a fail record does not), and every file it lists has the recorded checksum."""
    record = Path(spec.out) / layout.job_record(spec.index)
    if not record.exists():
        return False
    try:
        recorded = json.loads(record.read_text())
        files = recorded["files"]
    except (ValueError, KeyError):
        return False
    if recorded.get("on_error", "fail") != spec.on_error:
        return False
    for rel, entry in files.items():
        path = Path(spec.out) / rel
        if not path.exists() or path.stat().st_size != entry["bytes"] or sha256(path) != entry["sha256"]:
            return False
    return True


def read_frame_rows(source: Source, frames: np.ndarray, config: ConvertConfig, job: int, on_error: str,
                    skipped: list[dict]) -> dict[str, list]:
    """Stream the frames once (source.iter_frames) and encode each image once (schema.frame_to_row), per column.

    With on_error "skip" a frame the source cannot read is left out and listed in `skipped` (on_error.py)."""
    columns: dict[str, list] = defaultdict(list)
    cameras = [c.name for c in source.cameras]
    vectors = [v.name for v in source.vectors]
    for fid, arrays in readable_frames(source, frames, (*cameras, *vectors), on_error, skipped):
        frames_done(job)
        frame = Frame(fid, source.episode_of(fid).index, source.scene_of(fid),
                      {c: arrays[c] for c in cameras}, {v: arrays[v] for v in vectors})
        for key, value in frame_to_row(frame, config.image_codec, config.jpeg_quality).items():
            columns[key].append(value)
    return columns


def build_samples(spec: JobSpec, ctx: BuildContext, skipped: list[dict]) -> tuple[dict[str, list], Counter]:
    """The job's samples per subset, and per subset how many builders made none (degenerate windows).

    A builder's data error (OEError) fails the conversion, or with on_error "skip" is listed in `skipped`."""
    samples: dict[str, list] = defaultdict(list)
    degenerate: Counter = Counter()
    for item in spec.items:
        try:
            sample = registry.get(item.subset).build(item, sample_rng(spec.config.seed, item), ctx)
        except OEError as exc:
            if spec.on_error != "skip":
                raise
            skipped.append(on_error.item("sample", item.sample_id, exc))
            continue
        if sample is None:
            degenerate[item.subset] += 1
        else:
            samples[item.subset].append(sample)
    return samples, degenerate


def run_job(spec: JobSpec) -> dict:
    """Run one job and write its record; returns the record (files, counts, stats partials)."""
    config = spec.config
    source = spec.source.open()
    skipped: list[dict] = []
    columns = read_frame_rows(source, spec.frames, config, spec.index, spec.on_error, skipped)
    stats = {v.name: RunningStats(v.dim) for v in source.vectors}
    for name, running in stats.items():
        if columns[name]:
            running.add(np.stack(columns[name]).astype(np.float64, copy=False))
    ctx = BuildContext(options=config, resources=load_resources(Path(spec.out), config, source))
    samples, degenerate = build_samples(spec, ctx, skipped)

    writer = ShardSetWriter(spec.out)
    if "arrow" in config.formats:
        writer.frames(spec.index, columns, frames_schema(source.cameras, source.vectors))
        for subset in config.subsets:
            writer.samples(subset, spec.index, samples[subset])
    if "mcap" in config.formats:
        writer.mcap(spec.index, columns, [s for subset in config.subsets for s in samples[subset]], source,
                    config.image_codec, config.digest())
    ids = columns["frame_index"] or [int(spec.frames[0]), int(spec.frames[-1])]  # a job whose every frame was skipped
    record = {
        "job": spec.index,
        "frames": {"count": len(columns["frame_index"]), "first": int(ids[0]), "last": int(ids[-1])},
        "files": writer.files,
        "counts": {s: dict(sorted(Counter(x.task or "" for x in samples[s]).items())) for s in config.subsets},
        "skipped": {s: degenerate[s] for s in config.subsets},
        "drawn": {s: drawn for s in config.subsets if (drawn := tally_provenance(samples[s]))},
        "stats": {key: value.to_partial() for key, value in stats.items()},
        "on_error": spec.on_error,
    }
    if spec.on_error == "skip":  # what on_error.drop_referencing needs to drop samples after every job has run
        record["skipped_items"] = skipped
        record["provenance"] = {s: {x.sample_id: [list(p) for p in x.provenance] for x in samples[s]}
                                for s in config.subsets}
    return writer.record(spec.index, record)
