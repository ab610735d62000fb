"""The OE-CALVIN suite format: layout, Arrow schema, records, the writer's two calls and the reader the evaluator uses."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa

from oe_bench.sequences import SEQUENCE_LENGTH
from oe_data.errors import OEError
from oe_data.records import Segment
from oe_data.schema import SEGMENT, segment_from_row, segment_to_row
from oe_data.shards.files import atomic, file_entry, sha256, write_json
from oe_data.subsets import registry

FORMAT_VERSION = 2  # 2: goal_robot_obs / goal_scene_obs on every subtask
READABLE_VERSIONS = (1, 2)  # a version-1 suite reads with null goal states
KIND = "oe-calvin-suite"
MANIFEST = "manifest.json"
SEQUENCES_DIR = "sequences"
# The subsets a suite renders, in the canonical order (oe_data.subsets.registry; also the sheet's row order);
# lang is the control. On disk a table's subset is still its "type" (format version 2).
SUBSETS = registry.with_suite_rows()
LEVELS = ("base", "hard")
BATCH_ROWS = 16  # rows per Arrow record batch: fixed, so that the same rows always give the same bytes

SUBTASK = pa.struct(
    [
        pa.field("task", pa.string(), nullable=False),
        pa.field("source_text", pa.string(), nullable=False),  # CALVIN's evaluation sentence for the task
        pa.field("instruction", pa.list_(SEGMENT), nullable=False),  # text or inline image; `frame` is always null
        pa.field("provenance", pa.string(), nullable=False),  # JSON: where every image came from, every draw
        # VGR: the state the goal image shows (scene D terms, as the evaluator resets); null elsewhere.
        pa.field("goal_robot_obs", pa.list_(pa.float64(), 15)),
        pa.field("goal_scene_obs", pa.list_(pa.float64(), 24)),
    ]
)

SEQUENCES = pa.schema(
    [
        pa.field("sequence_id", pa.int64(), nullable=False),  # index in CALVIN's get_sequences(1000)
        pa.field("type", pa.string(), nullable=False),
        pa.field("initial_state", pa.string(), nullable=False),  # the symbolic state as JSON (CALVIN key order)
        pa.field("robot_obs", pa.list_(pa.float64(), 15), nullable=False),
        pa.field("scene_obs", pa.list_(pa.float64(), 24), nullable=False),
        pa.field("subtasks", pa.list_(SUBTASK, SEQUENCE_LENGTH), nullable=False),
    ]
)


_SUBTASK_V1 = pa.struct([SUBTASK.field(i) for i in range(4)])
SEQUENCES_V1 = pa.schema([*[SEQUENCES.field(i) for i in range(5)],
                          pa.field("subtasks", pa.list_(_SUBTASK_V1, SEQUENCE_LENGTH), nullable=False)])


def sequences_part(subset: str) -> str:
    return f"{SEQUENCES_DIR}/{subset}.arrow"


class SuiteError(OEError):
    """A suite folder is missing files, corrupt or of an unknown format version."""


@dataclass(frozen=True)
class Subtask:
    """One subtask of a chain: the CALVIN task, its evaluation sentence and the instruction given instead."""

    task: str
    source_text: str
    instruction: tuple[Segment, ...]
    provenance: dict = field(default_factory=dict, compare=False)
    goal_robot_obs: np.ndarray | None = field(default=None, compare=False)  # (15,) VGR only
    goal_scene_obs: np.ndarray | None = field(default=None, compare=False)  # (24,) VGR only

    def to_arrow(self) -> dict:
        return {
            "task": self.task,
            "source_text": self.source_text,
            "instruction": [segment_to_row(s) for s in self.instruction],
            "provenance": json.dumps(self.provenance, sort_keys=True),
            "goal_robot_obs": None if self.goal_robot_obs is None else [float(v) for v in self.goal_robot_obs],
            "goal_scene_obs": None if self.goal_scene_obs is None else [float(v) for v in self.goal_scene_obs],
        }

    @classmethod
    def from_arrow(cls, row: dict) -> Subtask:
        segments = tuple(segment_from_row(s) for s in row["instruction"])
        goal = [None if row.get(k) is None else np.asarray(row[k], dtype=np.float64)
                for k in ("goal_robot_obs", "goal_scene_obs")]
        return cls(row["task"], row["source_text"], segments, json.loads(row["provenance"]), *goal)

    @property
    def text(self) -> str:
        """The instruction as one string, each image shown as <img>."""
        return "".join(s.text if s.text is not None else "<img>" for s in self.instruction)

    @property
    def images(self) -> list[bytes]:
        return [s.image for s in self.instruction if s.image is not None]


@dataclass(frozen=True)
class SuiteSequence:
    """One evaluation chain rendered in one subset, with the exact simulator state to reset to."""

    sequence_id: int
    subset: str
    initial_state: dict
    robot_obs: np.ndarray  # (15,) float64
    scene_obs: np.ndarray  # (24,) float64, scene-D slot order (red, blue, pink)
    subtasks: list[Subtask]

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(s.task for s in self.subtasks)

    def to_arrow(self) -> dict:
        return {
            "sequence_id": self.sequence_id,
            "type": self.subset,  # the on-disk name of the subset column (format version 2)
            "initial_state": json.dumps(self.initial_state),
            "robot_obs": [float(v) for v in self.robot_obs],
            "scene_obs": [float(v) for v in self.scene_obs],
            "subtasks": [s.to_arrow() for s in self.subtasks],
        }

    @classmethod
    def from_arrow(cls, row: dict) -> SuiteSequence:
        return cls(
            int(row["sequence_id"]), row["type"], json.loads(row["initial_state"]),
            np.asarray(row["robot_obs"], dtype=np.float64), np.asarray(row["scene_obs"], dtype=np.float64),
            [Subtask.from_arrow(s) for s in row["subtasks"]],
        )  # fmt: skip


# -- writing -------------------------------------------------------------------------------------


def write_sequences(out: Path, subset: str, sequences: Iterable[SuiteSequence]) -> dict:
    """Stream one subset's chains into its table (temporary name, fsync, rename); returns the manifest file entry."""
    rel = sequences_part(subset)
    path = Path(out) / rel
    rows = 0
    with atomic(path) as tmp, pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, SEQUENCES) as writer:
        batch: list[dict] = []
        for seq in sequences:
            if seq.subset != subset:
                raise ValueError(f"a '{seq.subset}' sequence in the '{subset}' table")
            batch.append(seq.to_arrow())
            rows += 1
            if len(batch) == BATCH_ROWS:
                writer.write_batch(pa.RecordBatch.from_pylist(batch, schema=SEQUENCES))
                batch = []
        if batch:
            writer.write_batch(pa.RecordBatch.from_pylist(batch, schema=SEQUENCES))
    return {"path": rel, **file_entry(path, rows)}


def write_manifest(out: Path, manifest: dict) -> None:
    """Write manifest.json last: until it exists the folder is not a suite."""
    write_json(Path(out) / MANIFEST, manifest)


# -- reading -------------------------------------------------------------------------------------


class Suite:
    """A suite folder opened for reading: the manifest is checked on open, tables are memory-mapped on use."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.manifest = _read_manifest(self.path)
        self.subsets: tuple[str, ...] = tuple(self.manifest["types"])  # on disk: "types"
        self._files = {f["type"]: f for f in self.manifest["files"]}
        for subset in self.subsets:
            entry = self._files.get(subset)
            if entry is None:
                raise SuiteError(f"manifest lists subset '{subset}' but no file for it", self.path / MANIFEST)
            file = self.path / entry["path"]
            if not file.is_file():
                raise SuiteError("file listed in the manifest is missing", file)
            if file.stat().st_size != entry["bytes"]:
                raise SuiteError(f"has {file.stat().st_size} bytes, the manifest says {entry['bytes']} (truncated or replaced)", file)

    @property
    def level(self) -> str:
        return self.manifest["level"]

    def __repr__(self) -> str:
        return f"Suite({str(self.path)!r}, level={self.level!r}, subsets={self.subsets})"

    @cached_property
    def _tables(self) -> dict[str, pa.Table]:
        tables = {}
        for subset in self.subsets:
            file = self.path / self._files[subset]["path"]
            try:
                table = pa.ipc.open_file(pa.memory_map(str(file))).read_all()
            except (pa.ArrowInvalid, OSError) as exc:
                raise SuiteError(f"is not a readable Arrow file ({exc})", file) from None
            if not (table.schema.equals(SEQUENCES) or table.schema.equals(SEQUENCES_V1)):
                raise SuiteError("has an unexpected schema (written by another format version?)", file)
            tables[subset] = table
        return tables

    def _table(self, subset: str) -> pa.Table:
        if subset not in self.subsets:
            raise SuiteError(f"has no subset '{subset}' (it has {', '.join(self.subsets)})", self.path)
        return self._tables[subset]

    def num_sequences(self, subset: str | None = None) -> int:
        return sum(self._table(t).num_rows for t in ([subset] if subset else self.subsets))

    def sequence_ids(self, subset: str | None = None) -> list[int]:
        """Sequence ids in file order (ascending); over all subsets when `subset` is None (sorted, unique)."""
        ids = {i for t in ([subset] if subset else self.subsets) for i in self._table(t).column("sequence_id").to_pylist()}
        return sorted(ids)

    def sequences(self, subset: str | None = None) -> Iterator[SuiteSequence]:
        """Every chain of `subset` (all subsets, in manifest order, when None), ascending sequence_id."""
        for subset in [subset] if subset else self.subsets:
            table = self._table(subset)
            for batch in table.to_batches(max_chunksize=64):
                for row in batch.to_pylist():
                    yield SuiteSequence.from_arrow(row)

    def sequence(self, sequence_id: int, subset: str) -> SuiteSequence:
        """One chain; SuiteError when the suite does not hold it."""
        table = self._table(subset)
        hits = np.flatnonzero(table.column("sequence_id").to_numpy() == sequence_id)
        if not len(hits):
            raise SuiteError(f"subset '{subset}' has no sequence {sequence_id}", self.path)
        return SuiteSequence.from_arrow(table.slice(int(hits[0]), 1).to_pylist()[0])

    def verify(self) -> int:
        """Check every table's sha256 against the manifest; returns the number of files checked."""
        for subset in self.subsets:
            entry = self._files[subset]
            file = self.path / entry["path"]
            if sha256(file) != entry["sha256"]:
                raise SuiteError("checksum differs from the manifest (corrupt or modified)", file)
        return len(self.subsets)


def _read_manifest(path: Path) -> dict:
    file = path / MANIFEST
    if not path.is_dir():
        raise SuiteError("is not a directory", path)
    if not file.is_file():
        raise SuiteError("is not a suite (manifest.json is missing; an interrupted build leaves none)", path)
    try:
        manifest = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SuiteError(f"cannot be read as JSON ({exc})", file) from None
    if not isinstance(manifest, dict) or manifest.get("kind") != KIND:
        raise SuiteError(f"is not an OE-CALVIN suite manifest (kind is not '{KIND}')", file)
    version = manifest.get("format_version")
    if version not in READABLE_VERSIONS:
        raise SuiteError(
            f"has format version {version!r}; this oe-bench reads version {FORMAT_VERSION} "
            f"(rebuild the suite with this version: oe-bench build ...)",
            file,
        )
    for key in ("types", "files", "level"):
        if key not in manifest:
            raise SuiteError(f"lacks key '{key}'", file)
    return manifest


# How often each task occurs in CALVIN's 1000 sequences (5000 subtasks; FACTS §4.3, checked by the tests).
CALVIN_TASK_TOTALS = {
    "rotate_red_block_right": 75, "rotate_red_block_left": 66, "rotate_blue_block_right": 78,
    "rotate_blue_block_left": 68, "rotate_pink_block_right": 72, "rotate_pink_block_left": 57,
    "push_red_block_right": 72, "push_red_block_left": 79, "push_blue_block_right": 72,
    "push_blue_block_left": 70, "push_pink_block_right": 68, "push_pink_block_left": 77,
    "move_slider_left": 284, "move_slider_right": 317, "open_drawer": 379, "close_drawer": 250,
    "lift_red_block_table": 199, "lift_red_block_slider": 157, "lift_red_block_drawer": 23,
    "lift_blue_block_table": 205, "lift_blue_block_slider": 151, "lift_blue_block_drawer": 23,
    "lift_pink_block_table": 187, "lift_pink_block_slider": 156, "lift_pink_block_drawer": 17,
    "place_in_slider": 398, "place_in_drawer": 208, "stack_block": 220, "unstack_block": 81,
    "turn_on_lightbulb": 202, "turn_off_lightbulb": 171, "turn_on_led": 195, "turn_off_led": 185,
    "push_into_drawer": 138,
}


def suite_info(suite: Suite) -> dict:
    """Counts per subset and task, set against CALVIN's task frequencies, and the fallbacks taken."""
    m = suite.manifest
    calvin_total = sum(CALVIN_TASK_TOTALS.values())
    tasks = sorted(CALVIN_TASK_TOTALS, key=lambda t: -CALVIN_TASK_TOTALS[t])
    per_subset = {t: m["counts"][t]["tasks"] for t in suite.subsets}
    fallbacks: dict[str, Counter] = {}
    approximate = dict(m.get("assets", {}).get("approximate_goals", {}))
    for f in m.get("fallbacks", []):
        key = f["fallback"] + (f" ({f['object']})" if f.get("object") else "")
        fallbacks.setdefault(f["type"], Counter())[key] += 1
    return {
        "path": str(suite.path),
        "level": m["level"],
        "seed": m["seed"],
        "subsets": list(suite.subsets),
        "sequences": {t: m["counts"][t]["sequences"] for t in suite.subsets},
        "subtasks": {t: sum(per_subset[t].values()) for t in suite.subsets},
        "tasks": {task: {t: per_subset[t].get(task, 0) for t in suite.subsets} for task in tasks},
        "calvin_share": {task: CALVIN_TASK_TOTALS[task] / calvin_total for task in tasks},
        "fallbacks": {t: dict(c) for t, c in fallbacks.items()},
        "approximate_goals": approximate,
        "bytes": sum(f["bytes"] for f in m["files"]),
        "source": m["source"]["path"],
        "fingerprint": m["source"]["fingerprint"],
    }


def open_suite(path: str | Path) -> Suite:
    """Open a suite folder for reading (SuiteError when it is not one, or of an unknown format version)."""
    return Suite(path)
