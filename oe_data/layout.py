"""The on-disk layout of a shard set: every path template and format constant in one place."""

from __future__ import annotations

FORMAT_VERSION = 3  # 2: frames carry a crc32 per image; 3: manifest["source"] describes the source's cameras and vectors
# The MCAP recordings' own layout (channels, messages), written in their metadata: format 3 changed the manifest only,
# so a CALVIN recording stays byte-identical to one of format 2.
MCAP_FORMAT_VERSION = 2
MANIFEST = "manifest.json"
MANIFEST_KIND = "oe-vla shard set"  # tells a shard set's manifest from a suite's or another tool's
JOBS_DIR = ".jobs"  # per-job completion records; removed once the manifest is written
FRAMES_DIR = "frames"
SAMPLES_DIR = "samples"
OBJECTS_DIR = "objects"
MCAP_DIR = "mcap"


def frame_part(job: int) -> str:
    return f"{FRAMES_DIR}/part-{job:05d}.arrow"


def sample_part(subset: str, job: int) -> str:
    return f"{SAMPLES_DIR}/{subset}/part-{job:05d}.arrow"


def objects_part(job: int = 0) -> str:
    return f"{OBJECTS_DIR}/part-{job:05d}.arrow"


def mcap_part(job: int) -> str:
    return f"{MCAP_DIR}/part-{job:05d}.mcap"


def job_record(job: int) -> str:
    return f"{JOBS_DIR}/job-{job:05d}.json"
