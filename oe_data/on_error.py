"""--on-error fail|skip (webdataset's handler idea): with skip, an unreadable frame or a sample whose builder
raises a data error (the OEError family; never a bug such as TypeError) is left out and listed, not fatal.

A skipped frame has no frames row, and every sample whose frame range or instruction references it is dropped
too (after all jobs, since a sample may reference frames of another job); the manifest lists each item.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import pyarrow as pa

from oe_data import layout
from oe_data.errors import ConfigError, OEError
from oe_data.records import tally_pairs
from oe_data.schema import sample_from_row
from oe_data.shards.files import read_table
from oe_data.shards.writer import ShardSetWriter

MODES = ("fail", "skip")
MAX_LISTED = 1000  # skipped items listed in the manifest; the counts stay exact beyond it


def check_mode(mode: str, formats: Sequence[str]) -> None:
    """ConfigError for an unknown mode, or skip with MCAP output."""
    if mode not in MODES:
        raise ConfigError(f"unknown --on-error '{mode}'; choose from {', '.join(MODES)}")
    if mode == "skip" and "mcap" in formats:
        raise ConfigError("--on-error skip needs --format arrow: an MCAP recording is written per job and cannot "
                          "drop the samples found to reference a frame skipped by another job")


def item(what: str, id_: int | str, exc: OEError) -> dict:
    """One skipped item: what it is, its id, the file at fault and why."""
    return {"what": what, "id": id_, "file": exc.path, "reason": exc.problem}


def readable_frames(source, frames: np.ndarray, keys: tuple[str, ...], mode: str,
                    skipped: list[dict]) -> Iterator[tuple[int, dict]]:
    """source.iter_frames, restarted past each frame that fails to read (mode skip), listing it in `skipped`.

    The failed frame is the error's index when it names one of the frames still to come (a source may read
    ahead), else the next one; the restart resumes at the first frame not yet yielded."""
    todo = np.asarray(frames, dtype=np.int64)
    while len(todo):
        done = 0
        try:
            for fid, arrays in source.iter_frames(todo, keys):
                done += 1
                yield fid, arrays
            return
        except OEError as exc:
            if mode != "skip":
                raise
            rest = todo[done:]
            named = isinstance(exc.index, (int, np.integer)) and int(exc.index) in rest
            bad = int(exc.index) if named else int(rest[0])
            skipped.append(item("frame", bad, exc))
            todo = rest[rest != bad]


def sample_frames(row: dict) -> list[int]:
    """Every frame a samples row references: its inclusive range and its instruction's frames."""
    sample = sample_from_row(row)
    return [*range(sample.start_frame, sample.end_frame + 1), *sample.frames()]


def drop_referencing(root: Path, records: list[dict]) -> None:
    """Drop, from every job's sample parts, the samples referencing a frame any job skipped (records updated)."""
    bad = {e["id"]: e for r in records for e in r.get("skipped_items", []) if e["what"] == "frame"}
    if not bad:
        return
    writer = ShardSetWriter(root)
    for record in records:
        changed = False
        for rel in [rel for rel in record["files"] if rel.startswith(layout.SAMPLES_DIR + "/")]:
            table = read_table(root / rel)
            kept = []
            for row in table.to_pylist():
                hit = next((f for f in sample_frames(row) if f in bad), None)
                if hit is None:
                    kept.append(row)
                    continue
                why = f"references skipped frame {hit} ({bad[hit]['reason']})"
                record["skipped_items"].append({"what": "sample", "id": row["sample_id"], "file": bad[hit]["file"],
                                                "reason": why})
            if len(kept) < table.num_rows:
                subset, changed = rel.split("/")[1], True
                record["files"][rel] = writer.samples(subset, record["job"], pa.Table.from_pylist(kept, table.schema))
                record["counts"][subset] = dict(sorted(Counter(r["task"] or "" for r in kept).items()))
                provenance = record.get("provenance", {}).get(subset, {})
                drawn = tally_pairs(provenance[r["sample_id"]] for r in kept if r["sample_id"] in provenance)
                record.setdefault("drawn", {}).pop(subset, None)
                if drawn:
                    record["drawn"][subset] = drawn
        if changed:
            writer.record(record["job"], record)


def section(mode: str, records: list[dict]) -> dict:
    """The manifest's on_error section: nothing with fail (the manifest stays as it was), the list with skip."""
    if mode != "skip":
        return {}
    items = [entry for r in records for entry in r.get("skipped_items", [])]
    items.sort(key=lambda e: (e["what"] != "frame", e["id"] if e["what"] == "frame" else 0, str(e["id"])))
    counts = Counter(e["what"] for e in items)
    return {"on_error": mode,
            "skipped_items": items[:MAX_LISTED],
            "skipped_items_count": {"frame": counts["frame"], "sample": counts["sample"], "total": len(items)}}
