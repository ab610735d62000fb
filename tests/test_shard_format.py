"""The shard format's row codecs round-trip every record through real Arrow files; ShardSetWriter.finalize."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pyarrow as pa
import pytest

from oe_data import images, layout
from oe_data.errors import ShardError
from oe_data.records import Crop, Frame, Sample, Segment
from oe_data.schema import (OBJECTS, SAMPLES, CorruptImage, crop_from_row, crop_to_row, crops_table, frame_from_row,
                            frame_to_row, frames_schema, frames_table, sample_from_row, samples_table)
from oe_data.shards.files import read_table, write_table
from oe_data.shards.writer import ShardSetWriter

CAMERAS = (SimpleNamespace(name="top"), SimpleNamespace(name="wrist"))
VECTORS = (SimpleNamespace(name="action", dim=3), SimpleNamespace(name="observation.state", dim=2))


def _frame(i: int) -> Frame:
    rng = np.random.default_rng(i)
    img = np.zeros((8, 12, 3), np.uint8)
    img[:, : 4 + i] = (200, 30, 10)  # a red band whose width names the frame
    return Frame(100 + i, i // 2, "D", {"top": img, "wrist": img[::-1].copy()},
                 {"action": rng.normal(size=3), "observation.state": rng.normal(size=2)})


def _round_trip(table: pa.Table, tmp_path) -> pa.Table:
    write_table(tmp_path / "t.arrow", table)
    return read_table(tmp_path / "t.arrow")


def test_frames_round_trip(tmp_path):
    frames = [_frame(i) for i in range(4)]
    columns: dict[str, list] = {}
    for f in frames:
        for k, v in frame_to_row(f, "png", 95).items():
            columns.setdefault(k, []).append(v)
    schema = frames_schema(CAMERAS, VECTORS)
    rows = _round_trip(frames_table(columns, schema), tmp_path).to_pylist()
    assert list(rows[0]) == ["frame_index", "episode", "scene", "top", "wrist", "top_crc32", "wrist_crc32", "action",
                             "observation.state"]
    for f, row in zip(frames, rows):
        back = frame_from_row(row, ["top", "wrist"], ["action", "observation.state"])
        assert (back.frame_index, back.episode, back.scene) == (f.frame_index, f.episode, f.scene)
        for cam in ("top", "wrist"):  # png: lossless, pixel for pixel
            np.testing.assert_array_equal(back.images[cam], f.images[cam])
        for vec in f.vectors:  # float64: exact
            np.testing.assert_array_equal(back.vectors[vec], f.vectors[vec])
    bad = dict(rows[1], top=images.encode(frames[2].images["top"], "png"))  # another frame's image, old checksum
    with pytest.raises(CorruptImage, match="top of frame 101 does not match its checksum"):
        frame_from_row(bad, ["top"], [])


def test_samples_and_segments_round_trip(tmp_path):
    samples = [
        Sample("vdl-0000003", "vdl", "open_drawer", "open the drawer", 10, 40,
               (Segment(text="do as shown"), Segment(frame=7), Segment(frame=9))),
        Sample("oif-0000004", "oif", "lift", "lift it", 5, 6, (Segment(text="read"), Segment(image=b"\x89PNG..."))),
        Sample("vgr-0000001-0000080", "vgr", None, None, 1, 80, (Segment(frame=80),), (("style", "plain"),)),
    ]
    table = _round_trip(samples_table(samples), tmp_path)
    assert table.schema.equals(SAMPLES)
    back = [sample_from_row(r) for r in table.to_pylist()]
    assert back == samples  # provenance is not stored and not part of equality
    assert back[0].frames() == [7, 9] and back[1].instruction[1].image == b"\x89PNG..."


def test_crops_round_trip(tmp_path):
    crops = [Crop("red_block-000012-0", "red_block", 12, "D", (1.0, 2.5, 30.0, 40.25), b"png-bytes", "owlv2", 0.75, "ok"),
             Crop("pink_block-000013-1", "pink_block", 13, "", (0.0, 0.0, 4.0, 4.0), b"x", "scene-state", 1.0, "flagged")]
    table = _round_trip(crops_table(crops), tmp_path)
    assert table.schema.equals(OBJECTS)
    assert [crop_from_row(r) for r in table.to_pylist()] == crops
    assert crop_to_row(crops[0])["box"] == [1.0, 2.5, 30.0, 40.25]


def _sections(frames: int = 2) -> dict:
    stats = {"count": frames, "sum": [1.0], "sumsq": [1.0], "min": [0.0], "max": [1.0]}
    record = {"job": 0, "frames": {"count": frames, "first": 0, "last": frames - 1}, "counts": {"lang": {"t": 1}},
              "skipped": {"lang": 0}, "drawn": {}, "stats": {"v": stats}}
    return {"records": [record], "source": {"kind": "test"}, "config": {"subsets": ["lang"]}, "identity": {},
            "plan": {"windows": 1}, "resource_files": {}}


def test_finalize_writes_the_manifest_last_and_is_idempotent(tmp_path):
    writer = ShardSetWriter(tmp_path)
    sections = _sections()
    writer.samples("lang", 0, [Sample("lang-0000000", "lang", "t", "x", 0, 1, (Segment(text="x"),))])
    sections["records"][0]["files"] = dict(writer.files)
    assert not (tmp_path / layout.MANIFEST).exists()
    manifest = writer.finalize(**sections)
    text = (tmp_path / layout.MANIFEST).read_text()
    assert json.loads(text) == manifest and manifest["shards"]["samples"]["lang"][0]["rows"] == 1
    assert ShardSetWriter(tmp_path).finalize(**sections) == manifest  # same data: a no-op
    assert (tmp_path / layout.MANIFEST).read_text() == text
    other = _sections()
    other["records"][0]["files"] = dict(writer.files)
    other["plan"] = {"windows": 2}
    with pytest.raises(ShardError, match="already finalized with a different manifest"):
        ShardSetWriter(tmp_path).finalize(**other)
    assert (tmp_path / layout.MANIFEST).read_text() == text


def test_finalize_refuses_a_missing_part(tmp_path):
    writer = ShardSetWriter(tmp_path)
    writer.samples("lang", 0, [])
    sections = _sections()
    sections["records"][0]["files"] = dict(writer.files)
    (tmp_path / layout.sample_part("lang", 0)).unlink()
    with pytest.raises(ShardError, match="missing or of another size"):
        writer.finalize(**sections)
    assert not (tmp_path / layout.MANIFEST).exists()
