"""The interface the pipeline reads a dataset through: what every source (CALVIN, LeRobot, ...) provides.

plan, job, convert, the manifest, schema, verify, info, preview and the MCAP writer depend on `Source` alone;
sources are found through oe_data/sources/registry.py. Optional parts: `scene_model` (simulator scene logic:
object boxes from the recorded state, per-scene names of vector components; None when the source has none,
e.g. LeRobot), `vocabulary` (the default VOS object vocabulary {object: phrases}; None: none known) and,
outside the protocol class, `vocabulary_aliases` (other names a user vocabulary file may give its objects).
`missing_members` names what an object lacks.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from oe_data.records import Window

NO_SCENE = ""  # scene of every frame of a source without simulator scenes (Window.scene, scene_of)


@dataclass(frozen=True)
class CameraSpec:
    """One camera stream: its key in frame dicts, (h, w, 3) uint8 shape and how the source stores it."""

    name: str
    shape: tuple[int, int, int]
    storage: str  # "video", "image" (encoded images in a table) or "array"
    label: str | None = None  # short name for viewers (MCAP topic /camera/<label>); default: the name


@dataclass(frozen=True)
class VectorSpec:
    """One float vector per frame (action, proprioception, ...): its key, length and per-dimension names."""

    name: str
    dim: int
    names: tuple[str, ...] | None = None


class EpisodeLike(Protocol):
    """A contiguous run of frames; start and end are frame indices, end inclusive."""

    index: int
    start: int
    end: int

    def __len__(self) -> int: ...


class SceneModel(Protocol):
    """A simulator's scene logic: what the scene-state detector and the MCAP writer use."""

    camera: str  # the camera whose image object_boxes are in
    image_size: int  # that image's width and height in pixels
    vectors: tuple[str, ...]  # the frame's vectors object_boxes reads
    depth: str | None  # key of `camera`'s depth image where a frame may have one

    def knows(self, scene: str) -> bool: ...  # whether it has the scene's facts: the methods below need them

    def object_boxes(self, scene: str, arrays: dict[str, np.ndarray]) -> dict: ...  # object -> box in `camera`

    def gripper_overlap(self, scene: str, box: tuple, arrays: dict[str, np.ndarray]) -> float: ...

    def near_depth(self, scene: str, obj: str, arrays: dict[str, np.ndarray]) -> float | None: ...  # metres

    def canonical_object(self, name: str) -> str | None: ...

    def field_names(self, vector: str, scene: str) -> tuple[str, ...] | None: ...  # None: the vector's own names

    def field_variants(self, vector: str) -> tuple[set[str], str]: ...  # every name field_names may give, a note


@runtime_checkable
class Source(Protocol):
    """One readable split of a dataset: episodes, annotated windows, frames with named cameras and vectors."""

    path: Path
    name: str  # split or dataset name recorded in the manifest
    episodes: Sequence[EpisodeLike]  # in frame order
    windows: list[Window]  # language-annotated windows (text, task, episode, scene)

    @property
    def scenes(self) -> list[str]: ...  # empty for sources without scenes

    @property
    def num_frames(self) -> int: ...

    @property
    def fingerprint(self) -> str: ...  # changes when episodes or annotations change

    @property
    def cameras(self) -> tuple[CameraSpec, ...]: ...

    @property
    def vectors(self) -> tuple[VectorSpec, ...]: ...

    @property
    def fps(self) -> float | None: ...

    @property
    def scene_model(self) -> SceneModel | None: ...  # simulator scene logic, None without one

    @property
    def vocabulary(self) -> dict[str, tuple[str, ...]] | None: ...  # default VOS object vocabulary

    def scene_of(self, frame: int) -> str: ...

    def episode_of(self, frame: int) -> EpisodeLike: ...

    def read(self, frame: int, keys: tuple[str, ...] = ..., optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
        """One frame's arrays by key (random access; may be slow for video sources)."""
        ...

    def iter_frames(self, frames: Sequence[int], keys: tuple[str, ...] | None = None) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """(frame, arrays) for sorted `frames`, each read and decoded once, streaming."""
        ...

    def metadata(self) -> dict:
        """The manifest's "source" section, plain data: every key of METADATA_KEYS, then kind-specific extras."""
        ...


# manifest["source"]: kind ("calvin" | "lerobot"), path, name, fingerprint, frames, episodes, windows, scenes, fps
# (null: unknown), cameras (camera_entry, observation order), vectors (vector_entry), action (the vector a policy
# outputs), action_bounds ([lo, hi] when already normalised, null: normalise with the manifest's stats), state
# (proprioception, or null).
METADATA_KEYS = ("kind", "path", "name", "fingerprint", "frames", "episodes", "windows", "scenes", "fps", "cameras",
                 "vectors", "action", "action_bounds", "state")


def describe(source: "Source", kind: str, action: str | None, action_bounds: list | None, state: str | None) -> dict:
    """The contract's keys of `source.metadata()`, in METADATA_KEYS order; a source adds its own after them."""
    return {
        "kind": kind,
        "path": str(Path(source.path).resolve()),
        "name": source.name,
        "fingerprint": source.fingerprint,
        "frames": source.num_frames,
        "episodes": len(source.episodes),
        "windows": len(source.windows),
        "scenes": source.scenes,
        "fps": source.fps,
        "cameras": [camera_entry(c) for c in source.cameras],
        "vectors": [vector_entry(v) for v in source.vectors],
        "action": action,
        "action_bounds": action_bounds,
        "state": state,
    }


def camera_entry(camera: CameraSpec) -> dict:
    """A camera spec as plain data for the manifest (its label only where it has one)."""
    entry = {"name": camera.name, "shape": list(camera.shape), "storage": camera.storage}
    return entry | ({"label": camera.label} if camera.label else {})


def vector_entry(vector: VectorSpec) -> dict:
    """A vector spec as plain data for the manifest."""
    return {"name": vector.name, "dim": vector.dim, "names": list(vector.names) if vector.names else None}


def camera_specs(entries: Sequence[dict]) -> tuple[CameraSpec, ...]:
    """The inverse of camera_entry (a manifest's cameras)."""
    return tuple(CameraSpec(e["name"], tuple(e["shape"]), e["storage"], e.get("label")) for e in entries)


def vector_specs(entries: Sequence[dict]) -> tuple[VectorSpec, ...]:
    """The inverse of vector_entry (a manifest's vectors)."""
    return tuple(VectorSpec(e["name"], int(e["dim"]), tuple(e["names"]) if e.get("names") else None) for e in entries)


def missing_members(obj: object) -> list[str]:
    """Members of `Source` that `obj` lacks (empty when it satisfies the protocol)."""
    members = [name for name in dir(Source) if not name.startswith("_")]
    members += list(Source.__annotations__)
    return sorted({name for name in members if not hasattr(obj, name)})
