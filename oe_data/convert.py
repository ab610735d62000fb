"""The convert pipeline: plan -> resources -> independent frame-range jobs -> manifest (written last)."""

from __future__ import annotations

import json
import threading
import warnings
from collections import Counter
from contextlib import nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from oe_data import layout, on_error, outdir
from oe_data.environment import environment
from oe_data.outdir import remove_own_temporaries
from oe_data.config import ConvertConfig
from oe_data.errors import ConfigError, OEWarning
from oe_data.executors import make_executor
from oe_data.job import JobSpec, is_complete, run_job
from oe_data.plan import Plan, make_plan
from oe_data.progress import listening
from oe_data.resources import check_resources, prepare_resources, why_unavailable
from oe_data.shards.manifest import load_manifest
from oe_data.shards.writer import ShardSetWriter
from oe_data.sources.protocol import Source
from oe_data.sources.registry import SourceRef, open_source
from oe_data.subsets import registry

# progress(event, split, advance, total): "plan" | "frames" | "done"
Progress = Callable[[str, str, int, int], None]


@dataclass(frozen=True)
class RunOptions:
    """How to run a conversion; none of these change the output bytes."""

    workers: int = 1  # parallel worker processes (the output does not depend on it)
    executor: str = "local"  # where the jobs run: local (a process pool when workers > 1) or ray
    ray_address: str | None = None  # address of a running Ray cluster (with executor ray)
    resume: bool = False  # continue an interrupted conversion in the output folder (finished jobs are kept)
    # GPUs reserved for the object-bank detector task on Ray (open-vocabulary detectors); 0 runs it on a CPU.
    detector_gpus: float = 0.0
    # What a frame that cannot be read, or a sample whose builder finds bad data, does: fail (stop with its one-line
    # error) or skip (leave it and every sample referencing it out, listed in the manifest's skipped_items).
    on_error: str = "fail"


def make_jobs(split: Source, plan: Plan, out: Path, config: ConvertConfig, mode: str = "fail") -> list[JobSpec]:
    """Cut the needed frames into shard_size runs; each sample goes to the job holding its start frame."""
    frames = plan.frames
    chunks = [frames[i : i + config.shard_size] for i in range(0, len(frames), config.shard_size)]
    firsts = np.array([c[0] for c in chunks], dtype=np.int64)
    per_job: list[list] = [[] for _ in chunks]
    for item in plan.items:
        per_job[int(np.searchsorted(firsts, item.start, side="right")) - 1].append(item)
    ref = SourceRef.of(split)
    return [
        JobSpec(i, ref, str(out), config, chunk, tuple(items), mode)
        for i, (chunk, items) in enumerate(zip(chunks, per_job))
    ]


def unavailable(split: Source, config: ConvertConfig) -> dict[str, str]:
    """Selected subsets this source cannot make with this config, and why (recorded in the manifest's not_built):
    the first resource a subset needs that cannot be prepared from this source (resources.why_unavailable)."""
    why = {}
    for subset in config.subsets:
        reason = next((r for name in registry.get(subset).needs if (r := why_unavailable(name, split, config))), None)
        if reason is not None:
            why[subset] = reason
    return why


def convert_split(
    split: Source,
    out: Path,
    config: ConvertConfig,
    run: RunOptions = RunOptions(),
    progress: Progress | None = None,
    executor=None,
) -> dict:
    """Convert one split into a complete shard set at `out`; returns the manifest.

    `executor` lets several splits share one pool or Ray session; by default one is opened from `run`.
    """
    progress = progress or (lambda *a: None)
    not_built = unavailable(split, config)
    if not_built:
        for subset, why in not_built.items():
            warnings.warn(f"{split.path}: {subset} is not built: {why}", OEWarning, stacklevel=2)
        kept = tuple(s for s in config.subsets if s not in not_built)
        if not kept:
            raise ConfigError(f"none of the selected subsets can be built from {split.path} ({'; '.join(not_built.values())})")
        config = replace(config, subsets=kept)
    config.check_source(split)
    plan = make_plan(split, config)  # before touching the output folder: a bad plan leaves nothing behind
    if not len(plan.frames):
        raise ConfigError(f"the plan selects no samples from {split.path} (fractions {config.fractions})")
    check_resources(config)
    identity = {"source_fingerprint": split.fingerprint, "config_digest": config.digest(),
                "format_version": layout.FORMAT_VERSION, "environment": environment(config)}
    with outdir.claim(out, layout.MANIFEST_KIND, "shard set") as claim:
        if claim.resume(identity, run.resume, "conversion", [layout.JOBS_DIR]):
            return load_manifest(out)
        if claim.state == "fresh":
            claim.start(identity)
        else:
            remove_own_temporaries(out)
        manifest = _run_jobs(split, plan, out, config, run, identity, progress, executor, not_built)
        claim.commit([layout.JOBS_DIR])
    progress("done", split.name, 0, len(plan.frames))
    return manifest


def _run_jobs(split, plan: Plan, out: Path, config: ConvertConfig, run: RunOptions, identity: dict,
              progress: Progress, executor, not_built: dict[str, str]) -> dict:
    """Run the jobs not yet complete, then write the manifest (the commit point); returns it."""
    jobs = make_jobs(split, plan, out, config, run.on_error)
    progress("plan", split.name, 0, len(plan.frames))
    pending = [job for job in jobs if not (run.resume and is_complete(job))]
    opened = make_executor(run.executor, run.workers, run.ray_address) if executor is None else nullcontext(executor)
    told: Counter = Counter()  # frames of each job counted while it ran (here, or relayed from a pool worker)
    finished: set[int] = set()  # jobs whose remaining frames were counted on completion: late messages are dropped
    lock = threading.Lock()  # pool workers' messages arrive on the relay thread

    def frames_done(job: int, n: int) -> None:
        with lock:
            if job in finished:
                return
            told[job] += n
        progress("frames", split.name, n, len(plan.frames))

    with opened as executor, listening(frames_done):
        # Detection for the object bank runs once, before the jobs (on Ray: as one task that may hold a GPU).
        resource_files = executor.call(prepare_resources, split, out, config, gpus=run.detector_gpus)
        progress("frames", split.name, len(plan.frames) - sum(len(j.frames) for j in pending), len(plan.frames))
        for job, _record in executor.map_unordered(run_job, pending):
            with lock:
                finished.add(job.index)
                rest = len(job.frames) - told[job.index]
            progress("frames", split.name, rest, len(plan.frames))

    records = [json.loads((out / layout.job_record(j.index)).read_text()) for j in jobs]
    on_error.drop_referencing(out, records)
    return ShardSetWriter(out).finalize(
        records, source=split.metadata(), config=config.to_dict(), identity=identity, resource_files=resource_files,
        plan={"windows": len(split.windows), "vgr_candidates": plan.vgr_candidates, "frames_needed": int(len(plan.frames))},
        not_built=not_built, oif=_oif_styles(config), skipped=on_error.section(run.on_error, records))


def _oif_styles(config: ConvertConfig) -> dict | None:
    """The fonts and backgrounds OIF draws from, as installed on the driver (imported late: Matplotlib)."""
    if "oif" not in config.subsets:
        return None
    from oe_data.subsets.oif import describe_styles

    return describe_styles(config)


def convert(
    src: str | Path,
    out: str | Path,
    config: ConvertConfig,
    run: RunOptions = RunOptions(),
    progress: Progress | None = None,
) -> dict[str, dict]:
    """Convert a source (found through the registry): a split (shard set at `out`) or a root (one per split under `out`)."""
    src, out = Path(src), Path(out)
    config.validate()  # every option is checked before anything is read or created
    on_error.check_mode(run.on_error, config.formats)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out exists and is a file; give a folder (new or empty) for the shard set", out)
    opened = open_source(src, cameras=config.cameras)
    with make_executor(run.executor, run.workers, run.ray_address) as executor:
        return {
            name: convert_split(split, out / name if opened.is_root else out, config, run, progress, executor)
            for name, split in opened.splits.items()
        }
