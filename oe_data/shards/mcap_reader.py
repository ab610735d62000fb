"""Read an oe-vla MCAP recording back (mcap's reader): frames, vectors and the samples' instructions."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap.records import Schema
from mcap.well_known import MessageEncoding
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from oe_data import images
from oe_data.errors import ShardError
from oe_data.records import Frame, Sample, Segment
from oe_data.shards.mcap_writer import BASE_FIELDS, INSTRUCTION_TOPIC, METADATA_NAME


class _JsonDecoderFactory(DecoderFactory):
    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        return json.loads if message_encoding == MessageEncoding.JSON else None


@dataclass
class Recording:
    """The content of one recording; per-frame lists are aligned and sorted by frame index."""

    path: Path
    frame_index: np.ndarray  # (n,) int64
    episode: np.ndarray  # (n,) int64
    scene: list[str]
    images: dict[str, list[bytes]]  # camera name (e.g. rgb_static) -> encoded bytes, as in the Arrow frames
    vectors: dict[str, np.ndarray]  # vector name (e.g. rel_actions) -> (n, dim) float64
    samples: list[Sample]  # in the order of /instruction (by start frame)
    metadata: dict[str, str] = field(default_factory=dict)

    def frame(self, frame_index: int) -> Frame:
        """One decoded frame."""
        pos = int(np.searchsorted(self.frame_index, frame_index))
        if pos >= len(self.frame_index) or self.frame_index[pos] != frame_index:
            raise ShardError(f"frame {frame_index} is not in this recording", self.path, frame_index)
        return Frame(
            frame_index=int(frame_index),
            episode=int(self.episode[pos]),
            scene=self.scene[pos],
            images={key: images.decode(data[pos]) for key, data in self.images.items()},
            vectors={key: values[pos] for key, values in self.vectors.items()},
        )


def _vector(msg: dict) -> list[float]:
    """A vector message's components, in the order written (every field after the base ones)."""
    return [value for name, value in msg.items() if name not in BASE_FIELDS]


def _sample(msg: dict, pictures: dict[str, bytes]) -> Sample:
    segments = []
    for seg in msg["segments"]:
        if seg["kind"] == "text":
            segments.append(Segment(text=seg["text"]))
        elif seg["kind"] == "frame":
            segments.append(Segment(frame=int(seg["frame"])))
        else:
            segments.append(Segment(image=pictures[seg["frame_id"]]))
    return Sample(msg["sample_id"], msg["subset"], msg["task"], msg["source_text"], int(msg["start_frame"]),
                  int(msg["end_frame"]), tuple(segments))


def read_mcap(path: str | Path, source: dict | None = None) -> Recording:
    """Read a whole recording; raises ShardError when it is missing, not MCAP or not one oe-vla wrote.

    `source` (a manifest's "source" section) names the cameras: images are keyed by camera name (by topic label
    without it). Vectors are keyed by their topic without the leading /."""
    path = Path(path)
    labels = {c.get("label") or c["name"]: c["name"] for c in (source or {}).get("cameras", [])}
    camera_keys: dict[str, str] = {}
    vector_keys: dict[str, str] = {}
    rows: dict[int, dict] = {}
    instructions: list[dict] = []
    pictures: dict[str, bytes] = {}
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream, validate_crcs=True,  # chunk CRCs: damage inside a chunk is caught on read
                                 decoder_factories=[ProtobufDecoderFactory(), _JsonDecoderFactory()])
            metadata = next((dict(m.metadata) for m in reader.iter_metadata() if m.name == METADATA_NAME), {})
            for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
                topic = channel.topic
                if topic.startswith("/camera/") and topic not in camera_keys:
                    camera_keys[topic] = labels.get(topic[len("/camera/"):], topic[len("/camera/"):])
                elif channel.message_encoding == MessageEncoding.JSON and topic != INSTRUCTION_TOPIC:
                    vector_keys.setdefault(topic, topic[1:])
                if topic in camera_keys:
                    rows.setdefault(message.sequence, {})[camera_keys[topic]] = bytes(decoded.data)
                elif topic in vector_keys:
                    row = rows.setdefault(decoded["frame_index"], {})
                    row |= {"episode": decoded["episode"], "scene": decoded["scene"]}
                    row[vector_keys[topic]] = _vector(decoded)
                elif topic == INSTRUCTION_TOPIC:
                    instructions.append(decoded)
                elif topic.startswith(INSTRUCTION_TOPIC + "/image/"):
                    pictures[decoded.frame_id] = bytes(decoded.data)
    except FileNotFoundError:
        raise ShardError("MCAP file is missing", path) from None
    except Exception as exc:  # mcap, zstd, lz4 and protobuf raise many types for a corrupt file
        raise ShardError(f"cannot be read as MCAP ({type(exc).__name__}: {exc})", path) from None
    if not metadata:
        raise ShardError(f"has no '{METADATA_NAME}' metadata record; not an oe-vla recording", path)
    ids = np.array(sorted(rows), dtype=np.int64)
    try:
        ordered = [rows[int(i)] for i in ids]
        recording = Recording(
            path=path,
            frame_index=ids,
            episode=np.array([r["episode"] for r in ordered], dtype=np.int64),
            scene=[r["scene"] for r in ordered],
            images={key: [r[key] for r in ordered] for key in camera_keys.values()},
            vectors={key: np.array([r[key] for r in ordered], dtype=np.float64).reshape(len(ids), -1)
                     for key in vector_keys.values()},
            samples=[_sample(m, pictures) for m in instructions],
            metadata=metadata,
        )
    except KeyError as exc:
        raise ShardError(f"a frame or instruction lacks {exc} (an incomplete recording)", path) from None
    return recording
