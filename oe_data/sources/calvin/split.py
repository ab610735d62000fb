"""CALVIN source: a validated, lazy view of one split folder (training/ or validation/) or a dataset root."""

from __future__ import annotations

import bisect
import hashlib
import logging
import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from oe_data.errors import ConfigError, SourceError
from oe_data.records import Window
from oe_data.sources.calvin import shapes
from oe_data.sources.calvin.shapes import FRAME_KEYS
from oe_data.sources.protocol import describe

FRAME_PATTERN = "episode_{:07d}.npz"
ANNOTATIONS = Path("lang_annotations") / "auto_lang_ann.npy"
VALIDATION_SCENE = "calvin_scene_D"  # every released validation folder is scene D (FACTS §1.6)

SPLITS = ("training", "validation")


def _load_pickled(path: Path) -> object:
    try:
        obj = np.load(path, allow_pickle=True)
    except FileNotFoundError:
        raise SourceError("file is missing", path) from None
    except Exception as exc:  # numpy raises many types for a corrupt file
        raise SourceError(f"cannot be read ({type(exc).__name__}: {exc})", path) from None
    if isinstance(obj, np.ndarray) and obj.dtype == object and obj.shape == ():
        return obj.item()
    if isinstance(obj, np.ndarray) and obj.dtype == object and obj.size == 1:
        return obj.reshape(-1)[0]
    return obj


@dataclass(frozen=True)
class Episode:
    """One contiguous recording segment of `ep_start_end_ids.npy` (inclusive ids)."""

    index: int  # row in ep_start_end_ids.npy
    start: int
    end: int

    def __len__(self) -> int:
        return self.end - self.start + 1


class CalvinSplit:
    """One CALVIN split folder. Metadata is read and validated on open; frames are read lazily, per key."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_dir():
            raise SourceError("is not a directory", self.path)
        self.name = self.path.name
        self.episodes = self._read_episodes()
        self._episode_starts = [e.start for e in self.episodes]
        self._scene_ranges = self._read_scenes()
        self.windows = self._read_windows()

    # -- metadata -------------------------------------------------------------------------------

    def _read_episodes(self) -> list[Episode]:
        path = self.path / "ep_start_end_ids.npy"
        if not path.exists():
            has_npz = any(self.path.glob("episode_*.npz"))
            raise SourceError("file is missing" if has_npz else "file is missing (empty or not a CALVIN split)", path)
        ids = _load_pickled(path)
        if not isinstance(ids, np.ndarray) or ids.ndim != 2 or ids.shape[1] != 2 or ids.dtype.kind not in "iu":
            shape = getattr(ids, "shape", None)
            raise SourceError(f"expected an (N, 2) integer array, got {shape}", path)
        if len(ids) == 0:
            raise SourceError("holds no episodes (empty split)", path)
        episodes = []
        for row, (start, end) in enumerate(ids.tolist()):
            if end < start:
                raise SourceError(f"episode end {end} is before its start {start}", path, row)
            episodes.append(Episode(row, int(start), int(end)))
        ordered = sorted(episodes, key=lambda e: e.start)
        for a, b in zip(ordered, ordered[1:]):
            if b.start <= a.end:
                raise SourceError(f"episodes {a.index} and {b.index} overlap", path, b.index)
        for e in ordered:  # two stat calls per episode: an id past the frame files is caught here, not later
            for frame in (e.start, e.end):
                if not self.frame_path(frame).exists():
                    raise SourceError(f"episode {e.index} ({e.start}..{e.end}) names frame {frame}, but "
                                      f"{self.frame_path(frame).name} does not exist; fix the ids or restore the file",
                                      path, e.index)
        return ordered

    def _read_scenes(self) -> list[tuple[int, int, str]]:
        path = self.path / "scene_info.npy"
        if not path.exists():
            # Only training folders ship scene_info.npy; validation is always scene D (FACTS §1.6).
            # Any other folder would have every frame silently labelled D: refuse it.
            if self.name != "validation":
                raise SourceError(
                    "file is missing: a training split needs it to tell its scenes apart (only validation/ is "
                    "scene D by definition); restore it from the CALVIN download, or name a scene-D folder validation/",
                    path,
                )
            return [(self.episodes[0].start, self.episodes[-1].end, VALIDATION_SCENE)]
        info = _load_pickled(path)
        if not isinstance(info, dict) or not info:
            raise SourceError("expected a non-empty dict {scene: [first_id, last_id]}", path)
        ranges = []
        for scene, bounds in info.items():
            try:
                first, last = (int(v) for v in bounds)
            except (TypeError, ValueError):
                raise SourceError(f"scene range {bounds!r} is not [first_id, last_id]", path, scene) from None
            ranges.append((first, last, str(scene)))
        return sorted(ranges)

    def _read_windows(self) -> list[Window]:
        path = self.path / ANNOTATIONS
        ann = _load_pickled(path)
        try:
            indx = list(ann["info"]["indx"])
            texts = list(ann["language"]["ann"])
            tasks = list(ann["language"]["task"])
        except (TypeError, KeyError, IndexError) as exc:
            raise SourceError(f"missing key {exc} (expected info.indx, language.ann, language.task)", path) from None
        if not (len(indx) == len(texts) == len(tasks)):
            raise SourceError(
                f"info.indx ({len(indx)}), language.ann ({len(texts)}) and language.task ({len(tasks)}) differ in length",
                path,
            )
        windows = []
        for i, (bounds, text, task) in enumerate(zip(indx, texts, tasks)):
            try:
                start, end = (int(v) for v in bounds)
            except (TypeError, ValueError):
                raise SourceError(f"info.indx entry {bounds!r} is not (start, end)", path, i) from None
            if end < start:
                raise SourceError(f"annotation range ({start}, {end}) is reversed: its end is before its start", path, i)
            for what, value in (("language.ann", text), ("language.task", task)):
                if not isinstance(value, str) or not value.strip():
                    problem = "is empty" if isinstance(value, str) else f"is {type(value).__name__} {value!r}, not text"
                    raise SourceError(f"{what} {problem}", path, i)
            row = bisect.bisect_right(self._episode_starts, start) - 1
            episode = self.episodes[row] if row >= 0 else None
            if episode is None or start > episode.end:
                raise SourceError(f"annotation range ({start}, {end}) lies outside the split's episodes", path, i)
            if end > episode.end:
                raise SourceError(
                    f"annotation range ({start}, {end}) crosses the end of episode {episode.index} "
                    f"({episode.start}..{episode.end})",
                    path,
                    i,
                )
            windows.append(Window(i, start, end, str(task), str(text), episode.index, self.scene_of(start)))
        return _distinct(windows, path)

    # -- lookups --------------------------------------------------------------------------------

    def scene_of(self, frame: int) -> str:
        i = bisect.bisect_right(self._scene_ranges, (frame, float("inf"))) - 1
        if i >= 0 and self._scene_ranges[i][0] <= frame <= self._scene_ranges[i][1]:
            return self._scene_ranges[i][2]
        raise SourceError(f"frame {frame} is in no scene of scene_info.npy", self.path / "scene_info.npy", frame)

    def episode_of(self, frame: int) -> Episode:
        i = bisect.bisect_right(self._episode_starts, frame) - 1
        if i >= 0 and frame <= self.episodes[i].end:
            return self.episodes[i]
        raise SourceError(f"frame {frame} is in no episode", self.path / "ep_start_end_ids.npy", frame)

    @property
    def scenes(self) -> list[str]:
        return sorted({scene for _, _, scene in self._scene_ranges})

    @property
    def num_frames(self) -> int:
        return sum(len(e) for e in self.episodes)

    # -- what every source describes (oe_data/sources/protocol.py) -------------------------------

    cameras = shapes.CAMERAS
    vectors = shapes.VECTORS
    fps = shapes.FPS

    @property
    def scene_model(self):
        from oe_data.sources.calvin.model import CalvinSceneModel

        return CalvinSceneModel()

    @property
    def vocabulary(self) -> dict[str, tuple[str, ...]]:
        from oe_data.sources.calvin.vocabulary import VOCABULARY

        return VOCABULARY

    @property
    def vocabulary_aliases(self) -> dict[str, str]:
        from oe_data.sources.calvin.vocabulary import ALIASES

        return ALIASES

    def metadata(self) -> dict:
        """The manifest's "source" section (the contract of protocol.py; CALVIN adds its split name)."""
        return describe(self, "calvin", shapes.ACTION, list(shapes.ACTION_BOUNDS), shapes.STATE) | {"split": self.name}

    def frame_path(self, frame: int) -> Path:
        return self.path / FRAME_PATTERN.format(frame)

    @cached_property
    def fingerprint(self) -> str:
        """sha256 over the split's metadata files: changes when episodes, scenes or annotations change."""
        digest = hashlib.sha256()
        for name in ("ep_start_end_ids.npy", "scene_info.npy", str(ANNOTATIONS)):
            path = self.path / name
            digest.update(name.encode())
            digest.update(path.read_bytes() if path.exists() else b"-")
        return digest.hexdigest()

    # -- frames ---------------------------------------------------------------------------------

    def read(self, frame: int, keys: tuple[str, ...] = tuple(FRAME_KEYS), optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
        """Decompress only `keys` of one frame (and those of `optional` the file has), validating shape and dtype."""
        path = self.frame_path(frame)
        out = {}
        try:
            npz = np.load(path)
            if not isinstance(npz, np.lib.npyio.NpzFile):
                raise SourceError("is not an npz archive (one bare array)", path, frame)
            with npz:
                for key in (*keys, *optional):
                    if key not in npz.files:
                        if key in optional:
                            continue
                        raise SourceError(f"key '{key}' is missing", path, frame)
                    value = npz[key]
                    shape, kind = FRAME_KEYS.get(key, (value.shape, value.dtype.kind))
                    if value.shape != shape or value.dtype.kind != kind:
                        raise SourceError(
                            f"key '{key}' has shape {value.shape} {value.dtype}, expected {shape} ({'float' if kind == 'f' else 'uint8'})",
                            path,
                            frame,
                        )
                    if kind == "f":
                        value = value.astype(np.float64, copy=False)
                        finite = np.isfinite(value)
                        if not finite.all():
                            bad = int(np.flatnonzero(~finite)[0])
                            raise SourceError(f"key '{key}' holds {value[bad]} at position {bad} (NaN/Inf)", path, frame)
                    out[key] = value
        except FileNotFoundError:
            raise SourceError("frame file is missing", path, frame) from None
        except SourceError:
            raise
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise SourceError(f"is corrupt or truncated ({type(exc).__name__}: {exc})", path, frame) from None
        return out

    def iter_frames(self, frames: Sequence[int], keys: Sequence[str] | None = None) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """(frame, arrays) for `frames` in order: each frame file opened and decompressed once."""
        keys = tuple(FRAME_KEYS) if keys is None else tuple(keys)
        for frame in frames:
            yield int(frame), self.read(int(frame), keys)


_WARNED: set[Path] = set()


def _distinct(windows: list[Window], path: Path) -> list[Window]:
    """Drop annotations that repeat an earlier (start, end, task, text): the ABC/ABCD validation files are padded
    with such copies (FACTS.md). Warns in one line; the first of each is kept, with its index."""
    seen: set[tuple] = set()
    kept = []
    for w in windows:
        key = (w.start, w.end, w.task, w.text)
        if key not in seen:
            seen.add(key)
            kept.append(w)
    if len(kept) < len(windows) and path not in _WARNED:  # once per process, however often the split is opened
        _WARNED.add(path)
        logging.getLogger("oe_data").warning(
            f"warning: {path}: {len(windows) - len(kept)} of {len(windows)} annotations repeat an earlier one "
            f"(padded duplicates); using the {len(kept)} distinct spans")
    return kept


def is_split_folder(path: Path) -> bool:
    """Whether `path` looks like one split folder (its episode table or its frame files), not a dataset root."""
    return (path / "ep_start_end_ids.npy").exists() or any(path.glob("episode_*.npz"))


def is_calvin_path(path: Path) -> bool:
    """Whether `path` is a CALVIN split folder or a dataset root holding training/ or validation/."""
    return path.is_dir() and (is_split_folder(path) or any((path / name).is_dir() for name in SPLITS))


def open_calvin(path: str | Path, cameras: Sequence[str] | None = None) -> dict[str, CalvinSplit]:
    """Open a split folder ({name: split}) or a dataset root holding training/ and/or validation/."""
    path = Path(path)
    names = [c.name for c in shapes.CAMERAS]
    if cameras is not None and list(cameras) != names:
        raise ConfigError(f"--cameras: a CALVIN conversion keeps both of its cameras ({', '.join(names)}), in this order", path)
    if not path.exists():
        raise SourceError("does not exist", path)
    if not path.is_dir():
        raise SourceError("is not a directory", path)
    if is_split_folder(path):
        return {path.name: CalvinSplit(path)}
    splits = {name: CalvinSplit(path / name) for name in SPLITS if (path / name).is_dir()}
    if not splits:
        raise SourceError("is neither a CALVIN split folder nor a dataset root with training/ or validation/", path)
    return splits
