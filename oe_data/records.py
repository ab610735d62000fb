"""Plain records passed between the stages of the data flow."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Window:
    """One language-annotated window; `end` is inclusive (as every CALVIN reference loader reads it)."""

    index: int  # position in auto_lang_ann.npy
    start: int
    end: int
    task: str
    text: str
    episode: int  # row of ep_start_end_ids holding the window
    scene: str


@dataclass(frozen=True)
class Segment:
    """One instruction segment: exactly one of text, image (encoded bytes) or frame (a frame index)."""

    text: str | None = None
    image: bytes | None = None
    frame: int | None = None

    def __post_init__(self) -> None:
        if sum(v is not None for v in (self.text, self.image, self.frame)) != 1:
            raise ValueError("a segment sets exactly one of text, image, frame")


@dataclass(frozen=True)
class Sample:
    sample_id: str
    subset: str
    task: str | None
    source_text: str | None
    start_frame: int
    end_frame: int  # inclusive
    instruction: tuple[Segment, ...]
    # How the builder made it, (key, value) pairs (e.g. OIF style, font, background): tallied into the
    # manifest's counts.drawn, never written to the sample tables, not part of equality.
    provenance: tuple[tuple[str, str | bool], ...] = field(default=(), compare=False)

    def frames(self) -> list[int]:
        """Frame indices the instruction references (VDL demo frames, VGR goal)."""
        return [s.frame for s in self.instruction if s.frame is not None]


@dataclass(frozen=True)
class Crop:
    """One object crop of the object bank (objects/part-*.arrow): a PNG crop and where it came from."""

    crop_id: str
    object: str
    frame_index: int
    scene: str
    box: tuple[float, float, float, float]  # x0, y0, x1, y1 of the detected (unpadded) box, static-image pixels
    image: bytes  # PNG of the padded crop
    detector: str
    score: float
    status: str  # ok | flagged | rejected

    @property
    def provenance(self) -> dict:
        return {"source": "frame", "scene": self.scene, "frame": self.frame_index, "crop_id": self.crop_id}


@dataclass
class Frame:
    """One decoded frame: its cameras' images and its vectors by name (also readable as attributes, frame.rgb_static)."""

    frame_index: int
    episode: int
    scene: str
    images: dict[str, np.ndarray]  # camera name -> (h, w, 3) uint8, in observation order
    vectors: dict[str, np.ndarray]  # vector name -> (dim,) float64

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_") or name in ("images", "vectors"):  # not yet set (copy, unpickling)
            raise AttributeError(name)
        for table in (self.images, self.vectors):
            if name in table:
                return table[name]
        raise AttributeError(f"frame has no camera or vector '{name}' (cameras {', '.join(self.images)}; "
                             f"vectors {', '.join(self.vectors)})")

    @property
    def observation(self) -> list[np.ndarray]:
        """The cameras' images in observation order."""
        return list(self.images.values())


def tally_provenance(samples: list[Sample]) -> dict[str, dict[str, int]]:
    """Per provenance key, how many samples drew each value (values as strings, sorted)."""
    return tally_pairs(s.provenance for s in samples)


def tally_pairs(provenances) -> dict[str, dict[str, int]]:
    """tally_provenance over bare provenances (each an iterable of (key, value) pairs)."""
    tally: dict[str, dict[str, int]] = {}
    for provenance in provenances:
        for key, value in provenance:
            counts = tally.setdefault(key, {})
            counts[str(value)] = counts.get(str(value), 0) + 1
    return {k: dict(sorted(v.items())) for k, v in sorted(tally.items())}
