"""Read a shard set: samples by subset, frames by index (decoded), random access over memory-mapped Arrow.

The frames table's columns follow the source's cameras and vectors as the manifest records them (schema.py)."""

from __future__ import annotations

import contextlib
import functools
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa

from oe_data import images
from oe_data.errors import ShardError
from oe_data.records import Frame, Sample
from oe_data.schema import OBJECTS, SAMPLES, CorruptImage, check_image, crc_column, frame_from_row, frames_schema, \
    sample_from_row
from oe_data.shards.files import read_table
from oe_data.shards.manifest import load_manifest
from oe_data.sources.protocol import CameraSpec, VectorSpec, camera_specs, vector_specs


def open_part(root: Path, entry: dict, schema: pa.Schema) -> pa.Table:
    """One listed shard file, checked cheaply on open: its size against the manifest, its schema and its contents'
    structure (offsets, UTF-8 of strings); ShardError naming the file otherwise. verify also checks the sha256."""
    path = root / entry["path"]
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise ShardError("listed in the manifest but missing; reconvert or restore it", path) from None
    if size != entry["bytes"]:
        raise ShardError(f"is {size} bytes, the manifest says {entry['bytes']} (truncated or modified); "
                         "run `oe-data verify` and reconvert", path)
    table = read_table(path)  # validates the structure in full
    if not table.schema.equals(schema):
        raise ShardError("schema differs from this oe-vla's (modified, or written by another version)", path)
    return table


class ShardSet:
    """A complete shard set (its manifest exists and has a known format version)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.manifest = load_manifest(self.root)
        # Per-instance caches (a class-level lru_cache would keep every ShardSet alive): a trainer
        # visits each sample once per time step of its window, and reads vector columns constantly.
        self._sample = functools.lru_cache(maxsize=4096)(self._read_sample)
        self._vector_column = functools.lru_cache(maxsize=64)(self._read_vector_column)
        self._crc_column = functools.lru_cache(maxsize=64)(self._read_crc_column)

    @cached_property
    def cameras(self) -> tuple[CameraSpec, ...]:
        """The source's cameras, in observation order (manifest["source"]["cameras"])."""
        return camera_specs(self.manifest["source"]["cameras"])

    @cached_property
    def vector_specs(self) -> tuple[VectorSpec, ...]:
        """The source's vectors (manifest["source"]["vectors"])."""
        return vector_specs(self.manifest["source"]["vectors"])

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def action_key(self) -> str:
        """The vector a policy outputs (CALVIN rel_actions, LeRobot action)."""
        return self.manifest["source"]["action"]

    @property
    def fingerprint(self) -> str:
        ident = self.manifest["identity"]
        return f"{ident['source_fingerprint'][:16]}-{ident['config_digest']}"

    @property
    def subsets(self) -> list[str]:
        return [s for s, parts in self.manifest["shards"]["samples"].items() if parts]

    @property
    def image_codec(self) -> str:
        return self.manifest["config"]["image_codec"]

    # -- samples ----------------------------------------------------------------------------------

    @cached_property
    def _samples(self) -> dict[str, pa.Table]:
        tables = {}
        for subset, parts in self.manifest["shards"]["samples"].items():
            parts = [open_part(self.root, p, SAMPLES) for p in parts]
            tables[subset] = pa.concat_tables(parts) if parts else SAMPLES.empty_table()
        return tables

    def samples(self, subset: str) -> pa.Table:
        if subset not in self._samples:
            raise ShardError(f"has no subset '{subset}' (it has {', '.join(self.subsets) or 'none'})", self.root)
        return self._samples[subset]

    def num_samples(self, subset: str) -> int:
        return self.samples(subset).num_rows

    def sample(self, subset: str, i: int) -> Sample:
        table = self.samples(subset)
        if not 0 <= i < table.num_rows:
            raise ShardError(f"sample {i} out of range (0..{table.num_rows - 1})", self.root, f"{subset}:{i}")
        return self._sample(subset, i)

    def _read_sample(self, subset: str, i: int) -> Sample:
        return sample_from_row(self.samples(subset).slice(i, 1).to_pylist()[0])

    def iter_samples(self, subset: str):
        for batch in self.samples(subset).to_batches():
            for row in batch.to_pylist():
                yield sample_from_row(row)

    # -- frames -----------------------------------------------------------------------------------

    @cached_property
    def _frame_parts(self) -> list[pa.Table]:
        schema = frames_schema(self.cameras, self.vector_specs)
        return [open_part(self.root, p, schema) for p in self.manifest["shards"]["frames"]]

    @cached_property
    def _frame_lookup(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ids, parts, rows = [], [], []
        for n, table in enumerate(self._frame_parts):
            col = table.column("frame_index").to_numpy()
            ids.append(col)
            parts.append(np.full(len(col), n, dtype=np.int32))
            rows.append(np.arange(len(col), dtype=np.int64))
        if not ids:
            return (np.zeros(0, np.int64),) * 3
        return np.concatenate(ids), np.concatenate(parts), np.concatenate(rows)

    @property
    def frame_indices(self) -> np.ndarray:
        return self._frame_lookup[0]

    def has_frame(self, frame_index: int) -> bool:
        ids = self._frame_lookup[0]
        pos = np.searchsorted(ids, frame_index)
        return bool(pos < len(ids) and ids[pos] == frame_index)

    def _position(self, frame_index: int) -> tuple[int, int]:
        """(part, row) of a frame."""
        ids, parts, rows = self._frame_lookup
        pos = int(np.searchsorted(ids, frame_index))
        if pos >= len(ids) or ids[pos] != frame_index:
            raise ShardError(f"frame {frame_index} is not in this shard set", self.root, frame_index)
        return int(parts[pos]), int(rows[pos])

    def _locate(self, frame_index: int) -> tuple[pa.Table, int]:
        part, row = self._position(frame_index)
        return self._frame_parts[part], row

    def frame_row(self, frame_index: int, columns: tuple[str, ...] | None = None) -> dict:
        """One frame's row as stored (images still encoded, each checked against its crc32)."""
        part, row = self._position(frame_index)
        table = self._frame_parts[part]
        names = columns or table.column_names
        out = {name: table.column(name)[row].as_py() for name in names}
        for key in self.camera_names:
            if key in out:
                with self._corrupt(frame_index):
                    check_image(out[key], int(self._crc_column(part, key)[row]), key, frame_index)
        return out

    @contextlib.contextmanager
    def _corrupt(self, frame_index: int):
        """A CorruptImage of a frame as a ShardError naming its part."""
        try:
            yield
        except CorruptImage as exc:
            raise ShardError(f"{exc}; run `oe-data verify` and reconvert", self._part_path(frame_index),
                             frame_index) from None

    def _read_crc_column(self, part: int, key: str) -> np.ndarray:
        return self._frame_parts[part].column(crc_column(key)).to_numpy()

    def _part_path(self, frame_index: int) -> Path:
        return self.root / self.manifest["shards"]["frames"][self._position(frame_index)[0]]["path"]

    def frame(self, frame_index: int) -> Frame:
        """One frame decoded (schema.frame_from_row: each image checked against its crc32, then decoded)."""
        table, row = self._locate(frame_index)
        stored = {name: table.column(name)[row].as_py() for name in table.column_names}
        with self._corrupt(frame_index):
            return frame_from_row(stored, self.camera_names, [v.name for v in self.vector_specs])

    def frames(self, frame_indices) -> list[Frame]:
        return [self.frame(int(i)) for i in frame_indices]

    def _read_vector_column(self, part: int, key: str) -> np.ndarray:
        """One part's vector column as an (rows, dim) array, zero-copy over the memory map."""
        col = self._frame_parts[part].column(key).combine_chunks()
        return col.flatten().to_numpy().reshape(len(col), -1)

    def vectors(self, key: str, start: int, end: int) -> np.ndarray:
        """(end - start + 1, dim) float64 of one vector key over an inclusive frame range (no image decoding)."""
        ids, parts, rows = self._frame_lookup
        lo, hi = np.searchsorted(ids, [start, end])
        n = end - start + 1
        if hi >= len(ids) or ids[lo] != start or ids[hi] != end or hi - lo + 1 != n:
            raise ShardError(f"frames {start}..{end} are not all in this shard set", self.root, start)
        # Parts hold ascending frame runs: the range is the tail of its first part, whole middle parts, the head of its last.
        pieces = [self._vector_column(p, key) for p in range(int(parts[lo]), int(parts[hi]) + 1)]
        pieces[-1] = pieces[-1][: rows[hi] + 1]
        pieces[0] = pieces[0][rows[lo] :]
        return np.concatenate(pieces)  # a copy, never a view of the memory map

    def decode_image(self, data: bytes) -> np.ndarray:
        try:
            return images.decode(data)
        except ValueError as exc:
            raise ShardError(f"holds an image that does not decode ({exc})", self.root) from None

    @cached_property
    def objects(self) -> pa.Table | None:
        parts = self.manifest["shards"].get("objects", [])
        if not parts:
            return None
        return pa.concat_tables([open_part(self.root, p, OBJECTS) for p in parts])


def open(path: str | Path) -> ShardSet:  # noqa: A001 - the public name the trainer uses: oe_data.shards.open
    """Open a complete shard set with Arrow samples; ShardError for no manifest, an unknown version or MCAP only."""
    shards = ShardSet(path)
    if shards.manifest.get("config", {}).get("format") == "mcap":
        raise ShardError("is an MCAP-only shard set (converted with --format mcap), which holds recordings, not "
                         "samples; convert again with --format arrow (or both) to train on it or preview it", shards.root)
    return shards
