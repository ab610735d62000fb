"""Arrow schemas of every table: the writer and the reader both import them from here."""

from __future__ import annotations

from collections.abc import Sequence

import pyarrow as pa

# One instruction segment sets exactly one of text / image (encoded bytes) / frame (a frame_index
# into frames/, used by VDL and VGR so that frames are never copied).
SEGMENT = pa.struct(
    [
        pa.field("text", pa.string()),
        pa.field("image", pa.binary()),
        pa.field("frame", pa.int64()),
    ]
)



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
