"""ShardSetWriter: every part of a shard set written through the one atomic writer, the manifest last."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from oe_data import layout
from oe_data.errors import ShardError
from oe_data.records import Sample
from oe_data.schema import SAMPLES, crops_table, frames_table, samples_table
from oe_data.shards.files import file_entry, json_text, write_json, write_table, write_text
from oe_data.shards.manifest import build_manifest


class ShardSetWriter:
    """Writes one shard set's parts (atomically, each listed with rows, bytes and sha256) and then its manifest.

    Workers each use one for their job's parts (`files` is what the job record lists); the driver calls `finalize`
    once every job is done. Nothing reads as a complete shard set before finalize: the manifest is the commit point.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.files: dict[str, dict] = {}  # relative path -> entry, in the order written

    def _table(self, rel: str, table: pa.Table) -> dict:
        self.files[rel] = write_table(self.root / rel, table)
        return self.files[rel]

    def frames(self, job: int, columns: dict[str, list], schema: pa.Schema) -> dict:
        """One job's frames part, from frame_to_row's values appended per column."""
        return self._table(layout.frame_part(job), frames_table(columns, schema))

    def samples(self, subset: str, job: int, samples: list[Sample] | pa.Table) -> dict:
        """One job's part of a subset (samples, or a samples table already filtered)."""
        table = samples if isinstance(samples, pa.Table) else samples_table(samples)
        if not table.schema.equals(SAMPLES):
            raise ShardError("a samples part must have the samples schema", self.root / layout.sample_part(subset, job))
        return self._table(layout.sample_part(subset, job), table)

    def objects(self, crops) -> dict:
        """The object bank's part (records.Crop rows; one part, written before the jobs)."""
        return self._table(layout.objects_part(0), crops_table(crops))

    def mcap(self, job: int, columns: dict[str, list], samples: list[Sample], source, image_codec: str,
             config_digest: str) -> dict:
        """One job's MCAP recording of its frames and samples (shards/mcap_writer.py)."""
        from oe_data.shards.mcap_writer import write_mcap  # imports mcap and protobuf: only when asked for

        rel = layout.mcap_part(job)
        write_mcap(self.root / rel, columns, samples, source, image_codec, config_digest)
        self.files[rel] = file_entry(self.root / rel, len(columns["frame_index"]))
        return self.files[rel]

    def record(self, job: int, record: dict) -> dict:
        """A job's completion record (after its parts): what resume and finalize read back."""
        write_json(self.root / layout.job_record(job), record)
        return record

    def finalize(self, records: list[dict], **sections) -> dict:
        """Write the manifest last (build_manifest(records=..., **sections)) after checking every listed part.

        Idempotent: when the same manifest is already there it is left as it is; a different one is an error.
        """
        manifest = build_manifest(records=records, **sections)
        self._check_parts(manifest)
        path = self.root / layout.MANIFEST
        text = json_text(manifest)
        if path.exists():
            if path.read_text() == text:
                return manifest
            raise ShardError("is already finalized with a different manifest (another conversion's output); "
                             "convert into a new --out", path)
        write_text(path, text)  # the commit point
        return manifest

    def _check_parts(self, manifest: dict) -> None:
        """Every listed part exists with its recorded size: a manifest never lists a missing or torn file."""
        shards = manifest["shards"]
        entries = [*shards["frames"], *(e for parts in shards["samples"].values() for e in parts),
                   *shards["objects"], *shards["mcap"]]
        for entry in entries:
            path = self.root / entry["path"]
            if not path.exists() or path.stat().st_size != entry["bytes"]:
                raise ShardError("is listed for the manifest but missing or of another size; rerun the conversion "
                                 "with --resume", path)
