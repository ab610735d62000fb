"""The shard format in one place: the Arrow schema of every table and the symmetric row codecs of its records.

Every writer turns records into rows with `*_to_row` and every reader turns rows back with `*_from_row`, so the
two directions cannot drift: frames (records.Frame <-> one frames row, images encoded, with their crc32), samples
(records.Sample and its records.Segment instruction <-> one samples row) and object crops (records.Crop <-> one
objects row). Paths and constants are in layout.py, the manifest in shards/manifest.py.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Sequence

import numpy as np
import pyarrow as pa

from oe_data import images
from oe_data.records import Crop, Frame, Sample, Segment

# One instruction segment sets exactly one of text / image (encoded bytes) / frame (a frame_index
# into frames/, used by VDL and VGR so that frames are never copied).
SEGMENT = pa.struct(
    [
        pa.field("text", pa.string()),
        pa.field("image", pa.binary()),
        pa.field("frame", pa.int64()),
    ]
)


class CorruptImage(ValueError):
    """A stored image that fails its crc32 or does not decode (readers add where it is)."""


def crc_column(camera: str) -> str:
    """The checksum column of a camera's image column."""
    return f"{camera}_crc32"


def frames_schema(cameras: Sequence, vectors: Sequence) -> pa.Schema:
    """The frames table of a source with these camera and vector specs (anything with .name, and .dim for vectors).

    Columns, in order: frame_index, episode, scene; one encoded image per camera (see the manifest's image_codec);
    one crc32 per camera; one fixed-size float64 list per vector. For CALVIN this is format 2's schema exactly.
    """
    return pa.schema(
        [
            pa.field("frame_index", pa.int64(), nullable=False),
            pa.field("episode", pa.int32(), nullable=False),  # the source's episode index
            pa.field("scene", pa.string(), nullable=False),  # "" for sources without scenes
            *(pa.field(c.name, pa.binary(), nullable=False) for c in cameras),
            # zlib.crc32 of each encoded image: the reader checks it before decoding, verify checks every one,
            # so damage inside an image is found even when a shard was rewritten and its file checksum recomputed.
            *(pa.field(crc_column(c.name), pa.uint32(), nullable=False) for c in cameras),
            *(pa.field(v.name, pa.list_(pa.float64(), v.dim), nullable=False) for v in vectors),
        ]
    )


SAMPLES = pa.schema(
    [
        pa.field("sample_id", pa.string(), nullable=False),
        pa.field("subset", pa.string(), nullable=False),
        pa.field("task", pa.string()),  # null for VGR segments (not annotation based)
        pa.field("source_text", pa.string()),
        pa.field("start_frame", pa.int64(), nullable=False),
        pa.field("end_frame", pa.int64(), nullable=False),  # inclusive
        pa.field("instruction", pa.list_(SEGMENT), nullable=False),
    ]
)

OBJECTS = pa.schema(
    [
        pa.field("crop_id", pa.string(), nullable=False),
        pa.field("object", pa.string(), nullable=False),
        pa.field("frame_index", pa.int64(), nullable=False),
        pa.field("scene", pa.string(), nullable=False),
        pa.field("box", pa.list_(pa.float32(), 4), nullable=False),  # x0, y0, x1, y1 in pixels
        pa.field("image", pa.binary(), nullable=False),  # PNG crop
        pa.field("detector", pa.string(), nullable=False),
        pa.field("score", pa.float32(), nullable=False),
        pa.field("status", pa.string(), nullable=False),  # ok | flagged | rejected
    ]
)


# -- frames -------------------------------------------------------------------------------------------------------

def frame_to_row(frame: Frame, codec: str, quality: int) -> dict:
    """One frames row: each camera's image encoded once, its crc32, the vectors as given (numpy arrays)."""
    row: dict = {"frame_index": int(frame.frame_index), "episode": int(frame.episode), "scene": frame.scene}
    encoded = {name: images.encode(image, codec, quality) for name, image in frame.images.items()}
    row.update(encoded)
    row.update({crc_column(name): zlib.crc32(data) for name, data in encoded.items()})
    row.update(frame.vectors)
    return row


def check_image(data: bytes, crc: int, camera: str, frame_index: int) -> bytes:
    """An encoded image checked against its stored crc32; CorruptImage when it does not match."""
    if zlib.crc32(data) != crc:
        raise CorruptImage(f"{camera} of frame {frame_index} does not match its checksum (corrupt)")
    return data


def decode_image(data: bytes, camera: str, frame_index: int) -> np.ndarray:
    """An encoded image as (h, w, 3) uint8; CorruptImage when it does not decode."""
    try:
        return images.decode(data)
    except ValueError:
        raise CorruptImage(f"{camera} of frame {frame_index} does not decode") from None


def frame_from_row(row: dict, cameras: Sequence[str], vectors: Sequence[str]) -> Frame:
    """The Frame of a frames row: every image checked against its crc32 and decoded; vectors as float64 arrays."""
    return Frame(
        frame_index=row["frame_index"],
        episode=row["episode"],
        scene=row["scene"],
        images={c: decode_image(check_image(row[c], row[crc_column(c)], c, row["frame_index"]), c, row["frame_index"])
                for c in cameras},
        vectors={v: np.asarray(row[v], dtype=np.float64) for v in vectors},
    )


def frames_table(columns: dict[str, list], schema: pa.Schema) -> pa.Table:
    """The frames table of column lists (frame_to_row's values, appended per column); vectors stacked once."""
    arrays = []
    for field in schema:
        values = columns[field.name]
        if pa.types.is_fixed_size_list(field.type):
            dim = field.type.list_size
            stacked = np.stack(values).astype(np.float64, copy=False) if values else np.zeros((0, dim))
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(stacked.ravel(), pa.float64()), dim))
        else:
            arrays.append(pa.array(values, type=field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


# -- samples ------------------------------------------------------------------------------------------------------

def segment_to_row(segment: Segment) -> dict:
    return {"text": segment.text, "image": segment.image, "frame": segment.frame}


def segment_from_row(row: dict) -> Segment:
    return Segment(text=row["text"], image=row["image"], frame=row["frame"])


def sample_to_row(sample: Sample) -> dict:
    """One samples row (provenance is tallied into the manifest, never stored in the table)."""
    return {
        "sample_id": sample.sample_id,
        "subset": sample.subset,
        "task": sample.task,
        "source_text": sample.source_text,
        "start_frame": sample.start_frame,
        "end_frame": sample.end_frame,
        "instruction": [segment_to_row(s) for s in sample.instruction],
    }


def sample_from_row(row: dict) -> Sample:
    return Sample(row["sample_id"], row["subset"], row["task"], row["source_text"], row["start_frame"],
                  row["end_frame"], tuple(segment_from_row(s) for s in row["instruction"]))


def samples_table(samples: Iterable[Sample]) -> pa.Table:
    return pa.Table.from_pylist([sample_to_row(s) for s in samples], schema=SAMPLES)


# -- object crops -------------------------------------------------------------------------------------------------

def crop_to_row(crop: Crop) -> dict:
    return {"crop_id": crop.crop_id, "object": crop.object, "frame_index": crop.frame_index, "scene": crop.scene,
            "box": list(crop.box), "image": crop.image, "detector": crop.detector, "score": crop.score,
            "status": crop.status}


def crop_from_row(row: dict) -> Crop:
    return Crop(row["crop_id"], row["object"], row["frame_index"], row["scene"], tuple(row["box"]), row["image"],
                row["detector"], row["score"], row["status"])


def crops_table(crops: Iterable[Crop]) -> pa.Table:
    return pa.Table.from_pylist([crop_to_row(c) for c in crops], schema=OBJECTS)
