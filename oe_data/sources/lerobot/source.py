"""LeRobot source: a validated view of one LeRobot dataset root (v3.0 or v2.1), frames streamed on demand."""

from __future__ import annotations

import bisect
import hashlib
from collections import defaultdict
from collections.abc import Iterator, Sequence
from functools import cached_property
from pathlib import Path

import numpy as np

from oe_data.errors import ConfigError, SourceError
from oe_data.records import Window
from oe_data.sources.lerobot.episodes import LeRobotEpisode, read_episodes, read_tasks
from oe_data.sources.lerobot.images import decode_image
from oe_data.sources.lerobot.info import INFO, read_info
from oe_data.sources.lerobot.parquet import check_columns, iter_rows, vector_array
from oe_data.sources.lerobot.video import TOLERANCE_S, VideoCursor
from oe_data.sources.protocol import NO_SCENE, CameraSpec, VectorSpec, describe

ACTION = "action"  # LeRobot's feature names for what a policy outputs and for proprioception
STATE = "observation.state"


class LeRobotSource:
    """One LeRobot dataset. Metadata and the task column are read and validated on open; frames lazily."""

    def __init__(self, path: str | Path, cameras: Sequence[str] | None = None, tolerance_s: float = TOLERANCE_S):
        self.path = Path(path)
        self.info = read_info(self.path)
        self.name = self.path.resolve().name
        self.tolerance_s = tolerance_s
        self.cameras = self._select_cameras(cameras)
        self.vectors = tuple(VectorSpec(f.name, f.dim, f.names) for f in self.info.vectors)
        self.episodes: list[LeRobotEpisode] = read_episodes(self.info)
        self._starts = [e.start for e in self.episodes]
        self.tasks = read_tasks(self.info)
        self.windows = self._read_windows()
        self._paths: dict[Path, Path] = {}
        self._videos: dict[tuple[int, str], tuple[Path, float]] = {}

    def _select_cameras(self, names: Sequence[str] | None) -> tuple[CameraSpec, ...]:
        available = {f.name: CameraSpec(f.name, f.shape, f.dtype) for f in self.info.cameras}
        if names is None:
            return tuple(available.values())
        unknown = [n for n in names if n not in available]
        if unknown:
            raise ConfigError(f"camera '{unknown[0]}' is not a camera of the dataset ({', '.join(available) or 'none'})", self.info.path)
        return tuple(available[n] for n in names)

    # -- windows --------------------------------------------------------------------------------

    def _task_runs(self, rel: Path) -> list[tuple[int, int, int, int]]:
        """(episode_index, task_index, first index, last index) for each run of rows with one episode and task."""
        path = self.path / rel
        table = check_columns(self.info, path).read(columns=["index", "episode_index", "task_index"], use_threads=False)
        idx, ep, task = (table.column(c).to_numpy() for c in ("index", "episode_index", "task_index"))
        if len(idx) and np.any(np.diff(idx) != 1):
            row = int(np.flatnonzero(np.diff(idx) != 1)[0]) + 1
            raise SourceError(f"global index jumps from {idx[row - 1]} to {idx[row]} (frame index gap)", path, row)
        cuts = np.flatnonzero((np.diff(ep) != 0) | (np.diff(task) != 0)) + 1
        bounds = np.concatenate([[0], cuts, [len(idx)]]).astype(int)
        return [(int(ep[a]), int(task[a]), int(idx[a]), int(idx[b - 1])) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]

    def _read_windows(self) -> list[Window]:
        runs: dict[int, list[tuple[int, int, int]]] = defaultdict(list)
        for rel in dict.fromkeys(e.data_file for e in self.episodes):
            for episode, task, first, last in self._task_runs(rel):
                runs[episode].append((task, first, last))
        windows = []
        for episode in self.episodes:
            got = runs.get(episode.index, [])
            covered = (got[0][1], got[-1][2]) if got else None
            if covered != (episode.start, episode.end):
                raise SourceError(f"episode {episode.index} rows cover frames {covered}, its table says "
                                  f"({episode.start}, {episode.end})", self.path / episode.data_file, episode.index)
            for task, first, last in got:
                if task not in self.tasks:
                    raise SourceError(f"task_index {task} is not in the task table", self.path / episode.data_file, first)
                text = self.tasks[task]
                windows.append(Window(len(windows), first, last, text, text, episode.index, NO_SCENE))
        return windows

    # -- lookups --------------------------------------------------------------------------------

    @property
    def scenes(self) -> list[str]:
        return []

    def scene_of(self, frame: int) -> str:
        return NO_SCENE

    def episode_of(self, frame: int) -> LeRobotEpisode:
        i = bisect.bisect_right(self._starts, frame) - 1
        if i >= 0 and frame <= self.episodes[i].end:
            return self.episodes[i]
        raise SourceError(f"frame {frame} is in no episode", self.info.path, frame)

    @property
    def num_frames(self) -> int:
        return self.episodes[-1].end - self.episodes[0].start + 1

    @property
    def fps(self) -> float:
        return self.info.fps

    @cached_property
    def fingerprint(self) -> str:
        """sha256 over info.json and the episode and task tables."""
        digest = hashlib.sha256()
        meta = self.path / "meta"
        files = [self.path / INFO, *sorted(meta.glob("episodes*.jsonl")), *sorted(meta.glob("tasks*")),
                 *sorted((meta / "episodes").glob("chunk-*/file-*.parquet"))]
        for path in files:
            digest.update(str(path.relative_to(self.path)).encode())
            digest.update(path.read_bytes())
        return digest.hexdigest()

    scene_model = None  # no simulator scene: VOS needs an open-vocabulary detector
    vocabulary = None  # no built-in object vocabulary (a --vocabulary file gives one)

    def metadata(self) -> dict:
        """Plain data for the manifest (protocol.py's contract): counts, cameras and vectors with their names."""
        names = [v.name for v in self.vectors]
        # action_bounds None: the trainer normalises with the manifest's statistics.
        return describe(self, "lerobot", ACTION if ACTION in names else None, None, STATE if STATE in names else None) | {
            "codebase_version": self.info.version,
            "robot_type": self.info.robot_type,
            "tasks": len(self.tasks),
        }

    # -- frames ---------------------------------------------------------------------------------

    def _keys(self, keys: Sequence[str] | None) -> tuple[str, ...]:
        known = [c.name for c in self.cameras] + [v.name for v in self.vectors] + ["timestamp"]
        if keys is None:
            return tuple(known[:-1])
        unknown = [k for k in keys if k not in known]
        if unknown:
            raise ConfigError(f"key '{unknown[0]}' is not a selected camera or vector ({', '.join(known)})", self.info.path)
        return tuple(keys)

    def read(self, frame: int, keys: tuple[str, ...] | None = None, optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
        """One frame (random access: a video frame is decoded from its keyframe). Prefer `iter_frames`."""
        known = set(self._keys(None)) | {"timestamp"}
        wanted = (*self._keys(keys), *(k for k in optional if k in known))
        return next(self.iter_frames([frame], wanted))[1]

    def iter_frames(self, frames: Sequence[int], keys: Sequence[str] | None = None) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """(frame, arrays) for sorted unique `frames`: parquet rows streamed per file, each video frame decoded once."""
        keys = self._keys(keys)
        frames = np.asarray(frames, dtype=np.int64)
        if len(frames) == 0:
            return
        if np.any(np.diff(frames) <= 0):
            raise ConfigError("frames must be sorted and unique", self.path)
        for f in (int(frames[0]), int(frames[-1])):
            self.episode_of(f)
        cursors = {c.name: VideoCursor(self.tolerance_s) for c in self.cameras if c.storage == "video" and c.name in keys}
        try:
            for rel, chunk in self._by_data_file(frames):
                yield from self._file_frames(rel, chunk, keys, cursors)
        finally:
            for cursor in cursors.values():
                cursor.close()

    def _by_data_file(self, frames: np.ndarray) -> Iterator[tuple[Path, np.ndarray]]:
        episode = np.searchsorted(self._starts, frames, side="right") - 1
        files = [self.episodes[i].data_file for i in episode.tolist()]
        start = 0
        for i in range(1, len(files) + 1):
            if i == len(files) or files[i] != files[start]:
                yield files[start], frames[start:i]
                start = i

    def _video(self, episode: int, camera: str) -> tuple[Path, float]:
        """(absolute mp4 path, from_timestamp), one Path object per file (cheap identity checks per frame)."""
        key = (episode, camera)
        if key not in self._videos:
            rel, offset = self.episodes[episode].videos[camera]
            self._videos[key] = (self._paths.setdefault(rel, self.path / rel), offset)
        return self._videos[key]

    def _file_frames(self, rel: Path, frames: np.ndarray, keys: tuple[str, ...], cursors: dict) -> Iterator[tuple[int, dict]]:
        specs = {c.name: c for c in self.cameras}
        columns = [k for k in keys if k not in cursors] + (["timestamp", "episode_index"] if cursors else [])
        found = 0
        for path, batch, positions in iter_rows(self.path, rel, frames, columns):
            found += len(positions)
            index = batch.column("index").to_pylist()
            vectors = {v.name: vector_array(batch.column(v.name), self.info.feature(v.name), path)
                       for v in self.vectors if v.name in keys}
            stamps = batch.column("timestamp").to_pylist() if "timestamp" in columns else None
            episodes = batch.column("episode_index").to_pylist() if cursors else None
            images = {k: batch.column(k) for k in keys if k in specs and k not in cursors}
            for p in positions.tolist():
                fid = index[p]
                out: dict[str, np.ndarray] = {}
                for key in keys:
                    if key in vectors:
                        out[key] = vectors[key][p]
                    elif key in images:
                        out[key] = decode_image(images[key][p].as_py(), specs[key].shape, path, fid, key)
                    elif key == "timestamp":
                        out[key] = np.array(stamps[p], dtype=np.float32)
                    else:
                        video, offset = self._video(episodes[p], key)
                        out[key] = cursors[key].frame(video, offset + stamps[p], fid)
                yield fid, out
        if found != len(frames):  # the file changed since it was opened
            raise SourceError(f"holds {found} of the {len(frames)} rows asked for (frames {frames[0]}..{frames[-1]})", self.path / rel)
