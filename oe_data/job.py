"""One conversion job: a contiguous run of needed frames, read and encoded once, plus the samples starting there."""

from __future__ import annotations

import json
import zlib
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from oe_data import images, layout
from oe_data.config import ConvertConfig
from oe_data.subsets import registry
from oe_data.subsets.base import BuildContext, PlanItem
from oe_data.plan import sample_rng
from oe_data.progress import frames_done
from oe_data.records import tally_provenance
from oe_data.resources import load_resources
from oe_data.schema import SAMPLES, crc_column, frames_schema
from oe_data.shards.files import file_entry, sha256, write_json, write_table
from oe_data.sources.protocol import Source
from oe_data.sources.registry import SourceRef
from oe_data.stats import RunningStats


@dataclass(frozen=True)
class JobSpec:
    index: int
    source: SourceRef  # reopened in the worker (cached per process)
    out: str
    config: ConvertConfig
    frames: np.ndarray  # sorted int64 ids of the frames this job reads (compact when pickled to workers)
    items: tuple[PlanItem, ...]  # samples whose window starts inside this job's frames


def is_complete(spec: JobSpec) -> bool:
    """A job is complete when its record exists and every file it lists has the recorded checksum."""
    record = Path(spec.out) / layout.job_record(spec.index)
    if not record.exists():
        return False
    try:
        files = json.loads(record.read_text())["files"]
    except (ValueError, KeyError):
        return False
    for rel, entry in files.items():
        path = Path(spec.out) / rel
        if not path.exists() or path.stat().st_size != entry["bytes"] or sha256(path) != entry["sha256"]:
            return False
    return True


def read_frame_rows(source: Source, frames: np.ndarray, config: ConvertConfig, job: int = -1) -> dict[str, list]:
    """Stream the frames once (source.iter_frames) and encode each image once; vectors stay numpy arrays."""
    columns: dict[str, list] = defaultdict(list)
    cameras = [c.name for c in source.cameras]
    vectors = [v.name for v in source.vectors]
    for fid, arrays in source.iter_frames(frames, (*cameras, *vectors)):
        frames_done(job)
        columns["frame_index"].append(fid)
        columns["episode"].append(source.episode_of(fid).index)
        columns["scene"].append(source.scene_of(fid))
        for key in cameras:
            encoded = images.encode(arrays[key], config.image_codec, config.jpeg_quality)
            columns[key].append(encoded)
            columns[crc_column(key)].append(zlib.crc32(encoded))
        for key in vectors:
            columns[key].append(arrays[key])
    return columns


def frames_table(columns: dict[str, list], schema: pa.Schema) -> pa.Table:
    arrays = []
    for field in schema:
        values = columns[field.name]
        if pa.types.is_fixed_size_list(field.type):
            stacked = np.stack(values).astype(np.float64, copy=False)
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(stacked.ravel()), stacked.shape[1]))
        else:
            arrays.append(pa.array(values, type=field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def run_job(spec: JobSpec) -> dict:
    """Run one job and write its record; returns the record (files, counts, stats partials)."""
    out = Path(spec.out)
    config = spec.config
    source = spec.source.open()
    columns = read_frame_rows(source, spec.frames, config, spec.index)
    stats = {}
    for vector in source.vectors:
        stats[vector.name] = RunningStats(vector.dim)
        stats[vector.name].add(np.stack(columns[vector.name]).astype(np.float64, copy=False))

    ctx = BuildContext(options=config, resources=load_resources(out, config, source))
    samples = defaultdict(list)
    skipped: Counter = Counter()
    for item in spec.items:
        sample = registry.get(item.subset).build(item, sample_rng(config.seed, item), ctx)
        if sample is None:
            skipped[item.subset] += 1
        else:
            samples[item.subset].append(sample)

    files = {}
    if "arrow" in config.formats:
        rel = layout.frame_part(spec.index)
        files[rel] = write_table(out / rel, frames_table(columns, frames_schema(source.cameras, source.vectors)))
        for subset in config.subsets:
            rel = layout.sample_part(subset, spec.index)
            rows = [s.to_arrow() for s in samples[subset]]
            files[rel] = write_table(out / rel, pa.Table.from_pylist(rows, schema=SAMPLES))
    if "mcap" in config.formats:
        from oe_data.shards.mcap_writer import write_mcap

        rel = layout.mcap_part(spec.index)
        path = out / rel
        write_mcap(path, columns, [s for subset in config.subsets for s in samples[subset]], config, source)
        files[rel] = file_entry(path, len(spec.frames))

    counts = {subset: dict(sorted(Counter(s.task or "" for s in samples[subset]).items())) for subset in config.subsets}
    record = {
        "job": spec.index,
        "frames": {"count": len(spec.frames), "first": int(spec.frames[0]), "last": int(spec.frames[-1])},
        "files": files,
        "counts": counts,
        "skipped": {s: skipped[s] for s in config.subsets},
        "drawn": {s: drawn for s in config.subsets if (drawn := tally_provenance(samples[s]))},
        "stats": {key: value.to_partial() for key, value in stats.items()},
    }
    write_json(out / layout.job_record(spec.index), record)
    return record
