"""The Arrow shards open with Hugging Face `datasets` (skipped when it is not installed)."""

from __future__ import annotations

import os

import numpy as np
import pyarrow as pa
import pytest

os.environ.setdefault("HF_DATASETS_OFFLINE", "1")  # a local file never needs the hub
os.environ.setdefault("HF_HUB_OFFLINE", "1")
datasets = pytest.importorskip("datasets")

from oe_data import images  # noqa: E402
from oe_data.config import ConvertConfig  # noqa: E402
from oe_data.convert import convert  # noqa: E402
from oe_data.shards.reader import ShardSet  # noqa: E402

SUBSETS = ("lang", "vdl", "vgr", "oif")
# Dataset.from_file reads only the Arrow IPC *stream* format (datasets' cache files). The shards are IPC *file*
# format, for random access; they open through the "arrow" loader, or wrapped without a copy (tested below).


@pytest.fixture(scope="module")
def shards(calvin_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("hf") / "shards"
    convert(calvin_root / "validation", out, ConvertConfig(subsets=SUBSETS))
    return ShardSet(out)


def _parts(shards, kind, subset=None):
    entries = shards.manifest["shards"][kind] if subset is None else shards.manifest["shards"][kind][subset]
    return [str(shards.root / e["path"]) for e in entries]


def _check_samples(ds, shards, subset):
    assert ds.num_rows == shards.num_samples(subset)
    segment = ds.features["instruction"].feature  # List (datasets >= 4) or Sequence of the segment struct
    assert set(segment) == {"text", "image", "frame"} and segment["image"].dtype == "binary"
    for i in range(ds.num_rows):
        expected = shards.sample(subset, i)
        row = ds[i]
        assert (row["sample_id"], row["task"], row["start_frame"], row["end_frame"]) == \
            (expected.sample_id, expected.task, expected.start_frame, expected.end_frame)
        assert [tuple(seg[k] for k in ("text", "image", "frame")) for seg in row["instruction"]] == \
            [(s.text, s.image, s.frame) for s in expected.instruction]


def _check_frames(ds, shards):
    assert ds.num_rows == len(shards.frame_indices)
    assert ds.features["actions"].length == 7 and ds.features["scene_obs"].length == 24
    for i in (0, ds.num_rows // 2, ds.num_rows - 1):
        row = ds[i]
        frame = shards.frame(row["frame_index"])
        np.testing.assert_array_equal(images.decode(row["rgb_static"]), frame.rgb_static)
        np.testing.assert_array_equal(images.decode(row["rgb_gripper"]), frame.rgb_gripper)
        np.testing.assert_array_equal(np.asarray(row["rel_actions"]), frame.rel_actions)


def test_load_dataset_arrow_reads_samples_and_frames(shards, tmp_path):
    for subset in shards.subsets:
        ds = datasets.load_dataset("arrow", data_files={"train": _parts(shards, "samples", subset)}, split="train",
                                   cache_dir=str(tmp_path / "cache"))
        _check_samples(ds, shards, subset)
    frames = datasets.load_dataset("arrow", data_files={"train": _parts(shards, "frames")}, split="train",
                                   cache_dir=str(tmp_path / "cache"))
    _check_frames(frames, shards)


def test_dataset_on_the_memory_mapped_table(shards):
    # Zero-copy today: the reader's memory-mapped table wrapped as a Dataset.
    from datasets.table import InMemoryTable

    for subset in shards.subsets:
        _check_samples(datasets.Dataset(InMemoryTable(shards.samples(subset))), shards, subset)


def test_from_file_reads_the_same_table_as_a_stream(shards, tmp_path):
    def as_stream(src: str, name: str) -> str:
        table = pa.ipc.open_file(pa.memory_map(src)).read_all()
        dst = tmp_path / name
        with pa.OSFile(str(dst), "wb") as sink, pa.ipc.new_stream(sink, table.schema) as writer:
            writer.write_table(table)
        return str(dst)

    for subset in shards.subsets:
        (part,) = _parts(shards, "samples", subset)
        _check_samples(datasets.Dataset.from_file(as_stream(part, f"{subset}.arrow")), shards, subset)
    frames = datasets.concatenate_datasets(
        [datasets.Dataset.from_file(as_stream(p, f"frames-{n}.arrow")) for n, p in enumerate(_parts(shards, "frames"))]
    )
    _check_frames(frames, shards)
