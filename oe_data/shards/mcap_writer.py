"""Write one job's frames and samples as a Foxglove-viewable MCAP recording (one file per frame shard).

Channels (log_time = frame_index / fps s, in ns, with the source's fps; 30 Hz when it records none), built from
the source's camera and vector specs:

- `/camera/<label>` per camera (CALVIN: `/camera/static`, `/camera/gripper`; the label defaults to the camera's
  name): `foxglove.CompressedImage` (protobuf, Foxglove's published schema), the frame's encoded bytes as stored in
  the Arrow shards, frame_id `<label>_camera`; the message `sequence` is the frame index.
- `/<vector>` per vector (CALVIN: `/actions`, `/rel_actions`, `/robot_obs`, `/scene_obs`): JSON (with a JSON
  schema), one named field per component (the spec's names, `d<i>` without) so that Foxglove's Plot panel can plot
  `/rel_actions.x` directly, plus `frame_index`, `episode` and `scene`. A source with a scene model may name
  components per scene: CALVIN's block poses in `/scene_obs` are named by colour (`red_block_x`, ...), remapped
  per scene, because the raw slot order differs between scenes; a scene without known geometry keeps slot names.
- `/instruction`: JSON, one message per sample at its window's start time: sample_id, subset, task,
  source_text, start/end frame, `text` (the instruction as it reads, `<img>` for each image) and `segments` in
  order. A text segment holds its text; an image segment names the channel and `frame_id` of its picture;
  a frame segment (VDL demo frames, the VGR goal) holds the frame index.
- `/instruction/image/<k>`: `foxglove.CompressedImage` of the k-th picture of an instruction (image
  segments, and the first camera's image of a referenced frame when that frame lies in this file), at the
  sample's start time, `frame_id` = "<sample_id>#<segment position>". Pictures go on their own image channels
  rather than base64 in the JSON so that a person can watch them in Image panels side by side (one panel per
  k) and so that the bytes are stored once, unchanged.

The file holds no wall-clock time and every collection is written in a fixed order, so the same input gives
the same bytes. Chunks are compressed with zstd (lz4, then none, when the codec is not importable); the
compression used is part of the conversion's recorded environment (oe_data/environment.py).
"""

from __future__ import annotations

import heapq
import json
from pathlib import Path
from typing import Iterator

import mcap
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from oe_data import __version__, images, layout
from oe_data.records import Sample
from oe_data.shards.files import atomic

DEFAULT_FPS = 30
NS = 1_000_000_000
INSTRUCTION_TOPIC = "/instruction"
INSTRUCTION_IMAGE_TOPIC = "/instruction/image/{}"
METADATA_NAME = "oe-vla"
CHUNK_SIZE = 1 << 20  # bytes of messages per chunk: ~50 frames, small enough to seek, large enough to compress
BASE_FIELDS = ("frame_index", "episode", "scene")  # every vector message's first fields


def camera_topic(camera) -> str:
    return f"/camera/{camera.label or camera.name}"


def vector_topic(vector) -> str:
    return f"/{vector.name}"


def vector_fields(vector) -> tuple[str, ...]:
    """A vector's component names: its spec's, or d0, d1, ..."""
    return tuple(vector.names) if vector.names else tuple(f"d{i}" for i in range(vector.dim))


def frame_time(frame_index: int, fps: float | None = DEFAULT_FPS) -> int:
    """Log time in ns of a frame, rounded to the nearest ns (exact integer arithmetic for a whole fps)."""
    fps = fps or DEFAULT_FPS
    if float(fps).is_integer():
        fps = int(fps)
        return (int(frame_index) * NS + fps // 2) // fps
    return round(int(frame_index) * NS / fps)


def image_format(data: bytes) -> str:
    """foxglove.CompressedImage `format` of encoded bytes, from their magic number."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "png"
    if data[:2] == b"\xff\xd8":
        return "jpeg"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "webp"
    return "unknown"


def compression_name() -> str:
    """The chunk compression this machine writes (recorded in the conversion's environment, never a silent fallback)."""
    return _compression().name.lower()


def _compression() -> CompressionType:
    for kind, module in ((CompressionType.ZSTD, "zstandard"), (CompressionType.LZ4, "lz4.frame")):
        try:
            __import__(module)
            return kind
        except ImportError:
            continue
    return CompressionType.NONE


def _json_schema(title: str, properties: dict, description: str = "") -> bytes:
    schema = {"title": title, "type": "object", "properties": properties} | ({"description": description} if description else {})
    return json.dumps(schema, sort_keys=True).encode()


def _vector_schema(vector, scene_model) -> bytes:
    props: dict = {"frame_index": {"type": "integer"}, "episode": {"type": "integer"}, "scene": {"type": "string"}}
    variants, note = scene_model.field_variants(vector.name) if scene_model is not None else (set(), "")
    for name in sorted(set(vector_fields(vector)) | variants):
        props[name] = {"type": "number"}
    return _json_schema(f"oe_vla.{vector.name}", props, note)


INSTRUCTION_SCHEMA = _json_schema(
    "oe_vla.Instruction",
    {
        "sample_id": {"type": "string"},
        "subset": {"type": "string"},
        "task": {"type": ["string", "null"]},
        "source_text": {"type": ["string", "null"]},
        "start_frame": {"type": "integer"},
        "end_frame": {"type": "integer", "description": "inclusive"},
        "text": {"type": "string", "description": "the instruction as it reads, <img> for each picture"},
        "segments": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "kind": {"enum": ["text", "image", "frame"]},
                    "text": {"type": "string"},
                    "frame": {"type": "integer"},
                    "format": {"type": "string"},
                    "topic": {"type": "string", "description": "channel of this segment's picture"},
                    "frame_id": {"type": "string", "description": "frame_id of that picture's message"},
                },
            },
        },
    },
)


def _dumps(obj: dict) -> bytes:
    return json.dumps(obj, separators=(",", ":"), ensure_ascii=False).encode()


def _image(data: bytes, time_ns: int, frame_id: str, fmt: str | None = None) -> bytes:
    msg = CompressedImage(frame_id=frame_id, data=data, format=fmt or image_format(data))
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(time_ns, NS)
    return msg.SerializeToString(deterministic=True)


def _frame_messages(columns: dict[str, list], codec: str, source) -> Iterator[tuple]:
    """(log_time, order, sequence, topic, payload) of every frame channel, in frame order."""
    model = source.scene_model
    names: dict[tuple[str, str], tuple[str, ...]] = {}
    for row, fid in enumerate(columns["frame_index"]):
        fid = int(fid)
        t = frame_time(fid, source.fps)
        base = {"frame_index": fid, "episode": int(columns["episode"][row]), "scene": str(columns["scene"][row])}
        for camera in source.cameras:
            frame_id = f"{camera.label or camera.name}_camera"
            yield t, 0, fid, camera_topic(camera), _image(columns[camera.name][row], t, frame_id, images.MEDIA_TYPES[codec])
        for vector in source.vectors:
            key = (vector.name, base["scene"])
            if key not in names:
                names[key] = (model.field_names(*key) if model is not None else None) or vector_fields(vector)
            values = [float(v) for v in columns[vector.name][row]]
            yield t, 0, fid, vector_topic(vector), _dumps(base | dict(zip(names[key], values)))


def instruction_message(sample: Sample, frame_images: dict[int, bytes]) -> tuple[dict, list[tuple[str, str, bytes]]]:
    """The `/instruction` JSON of a sample and its pictures as (topic, frame_id, encoded bytes)."""
    segments, pictures, words = [], [], []
    for pos, seg in enumerate(sample.instruction):
        if seg.text is not None:
            segments.append({"kind": "text", "text": seg.text})
            words.append(seg.text)
            continue
        entry: dict = {"kind": "image"} if seg.image is not None else {"kind": "frame", "frame": int(seg.frame)}
        data = seg.image if seg.image is not None else frame_images.get(int(seg.frame))
        if data is not None:
            topic, frame_id = INSTRUCTION_IMAGE_TOPIC.format(len(pictures)), f"{sample.sample_id}#{pos}"
            entry |= {"format": image_format(data), "topic": topic, "frame_id": frame_id}
            pictures.append((topic, frame_id, data))
        segments.append(entry)
        words.append("<img>")
    message = {
        "sample_id": sample.sample_id,
        "subset": sample.subset,
        "task": sample.task,
        "source_text": sample.source_text,
        "start_frame": int(sample.start_frame),
        "end_frame": int(sample.end_frame),
        "text": " ".join("".join(f" {w} " if w == "<img>" else w for w in words).split()),
        "segments": segments,
    }
    return message, pictures


def _instruction_messages(samples: list[Sample], frame_images: dict[int, bytes], fps: float | None) -> Iterator[tuple]:
    ordered = sorted(enumerate(samples), key=lambda p: (p[1].start_frame, p[0]))
    for seq, (_, sample) in enumerate(ordered):
        t = frame_time(sample.start_frame, fps)
        message, pictures = instruction_message(sample, frame_images)
        yield t, 1, seq, INSTRUCTION_TOPIC, _dumps(message)
        for topic, frame_id, data in pictures:
            yield t, 1, seq, topic, _image(data, t, frame_id)


def _max_pictures(samples: list[Sample]) -> int:
    return max((sum(s.text is None for s in sample.instruction) for sample in samples), default=0)


def write_mcap(path: Path, columns: dict[str, list], samples: list[Sample], source, image_codec: str,
               config_digest: str) -> None:
    """Write one job's recording atomically at `path` (temporary name, fsync, rename).

    `columns` are the job's frames columns (schema.frames_table's input); `source` gives the camera and vector specs,
    the fps and the optional scene model (a Source, or any object with those members); `config_digest` identifies
    the conversion config in the recording's metadata."""
    frame_ids = [int(f) for f in columns["frame_index"]]
    frame_images = dict(zip(frame_ids, columns[source.cameras[0].name]))
    with atomic(path) as tmp, open(tmp, "wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=_compression())
        writer.start(profile="", library=f"oe-vla/{__version__} mcap-python/{mcap.__version__}")
        image_schema = register_schema(writer, CompressedImage)
        channels = {}
        for camera in source.cameras:
            channels[camera_topic(camera)] = writer.register_channel(camera_topic(camera), MessageEncoding.Protobuf, image_schema)
        for vector in source.vectors:
            schema = writer.register_schema(f"oe_vla.{vector.name}", SchemaEncoding.JSONSchema,
                                            _vector_schema(vector, source.scene_model))
            channels[vector_topic(vector)] = writer.register_channel(vector_topic(vector), MessageEncoding.JSON, schema)
        schema = writer.register_schema("oe_vla.Instruction", SchemaEncoding.JSONSchema, INSTRUCTION_SCHEMA)
        channels[INSTRUCTION_TOPIC] = writer.register_channel(INSTRUCTION_TOPIC, MessageEncoding.JSON, schema)
        for k in range(_max_pictures(samples)):
            topic = INSTRUCTION_IMAGE_TOPIC.format(k)
            channels[topic] = writer.register_channel(topic, MessageEncoding.Protobuf, image_schema)

        stream_order = heapq.merge(
            _frame_messages(columns, image_codec, source),
            _instruction_messages(samples, frame_images, source.fps),
            key=lambda m: (m[0], m[1]),
        )
        for t, _order, seq, topic, payload in stream_order:
            writer.add_message(channels[topic], log_time=t, data=payload, publish_time=t, sequence=seq)
        writer.add_metadata(
            METADATA_NAME,
            {
                "format_version": str(layout.MCAP_FORMAT_VERSION),
                "tool_version": __version__,
                "fps": f"{source.fps or DEFAULT_FPS:g}",
                "image_codec": image_codec,
                "frames": str(len(frame_ids)),
                "first_frame": str(frame_ids[0]) if frame_ids else "",
                "last_frame": str(frame_ids[-1]) if frame_ids else "",
                "samples": str(len(samples)),
                "config_digest": config_digest,
            },
        )
        writer.finish()
