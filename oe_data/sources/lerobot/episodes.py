"""Episode and task tables of a LeRobot dataset: meta/episodes/*.parquet + meta/tasks.parquet (v3.0), or
meta/episodes.jsonl + meta/tasks.jsonl (v2.1). Each episode knows its global frame range and its files."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa

from oe_data.errors import SourceError
from oe_data.sources.lerobot.info import DatasetInfo
from oe_data.sources.lerobot.parquet import open_parquet


@dataclass(frozen=True)
class LeRobotEpisode:
    """One episode: global frame indices start..end (inclusive), its tasks, data file and per-camera videos."""

    index: int
    start: int
    end: int
    tasks: tuple[str, ...]
    data_file: Path
    videos: dict[str, tuple[Path, float]] = field(default_factory=dict)  # camera -> (mp4, from_timestamp)

    def __len__(self) -> int:
        return self.end - self.start + 1


def _read_parquet(path: Path, columns: list[str] | None = None) -> pa.Table:
    file = open_parquet(path, columns or [], what="file")
    try:
        return file.read(columns=columns, use_threads=False)  # small tables: a thread pool only adds scheduling
    except (pa.ArrowException, OSError) as exc:
        raise SourceError(f"cannot be read as parquet ({exc})", path) from None


def _read_jsonl(path: Path) -> list[dict]:
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise SourceError("file is missing", path) from None
    rows = []
    for i, line in enumerate(lines):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except ValueError as exc:
                raise SourceError(f"line is not JSON ({exc})", path, i) from None
    return rows


def read_tasks(info: DatasetInfo) -> dict[int, str]:
    """task_index -> task text."""
    if info.version == "v2.1":
        path = info.root / "meta" / "tasks.jsonl"
        try:
            return {int(r["task_index"]): str(r["task"]) for r in _read_jsonl(path)}
        except (KeyError, TypeError, ValueError):
            raise SourceError("rows need task_index and task", path) from None
    path = info.root / "meta" / "tasks.parquet"
    table = _read_parquet(path)
    # LeRobot writes a pandas frame indexed by the task text; the index is stored as a column.
    text = next((n for n in ("task", "__index_level_0__") if n in table.column_names), None)
    if text is None or "task_index" not in table.column_names:
        raise SourceError("needs columns task_index and task", path)
    return dict(zip(table.column("task_index").to_pylist(), map(str, table.column(text).to_pylist())))


def _check_order(episodes: list[LeRobotEpisode], path: Path) -> list[LeRobotEpisode]:
    """Episode indices must run 0..N-1 and their frames must tile the global index without gaps."""
    if not episodes:
        raise SourceError("holds no episodes", path)
    episodes = sorted(episodes, key=lambda e: e.index)
    expected_start = episodes[0].start
    for i, episode in enumerate(episodes):
        if episode.index != i:
            raise SourceError(f"episode index {episode.index} follows {i - 1} (episode index gap)", path, episode.index)
        if episode.end < episode.start:
            raise SourceError("episode has no frames", path, episode.index)
        if episode.start != expected_start:
            raise SourceError(f"episode starts at frame {episode.start}, expected {expected_start} (frame index gap)", path, episode.index)
        expected_start = episode.end + 1
    return episodes


def _video_file(info: DatasetInfo, camera: str, **fields: int) -> Path:
    return Path(info.video_path.format(video_key=camera, **fields))


def _read_v30(info: DatasetInfo, video_cameras: list[str]) -> list[LeRobotEpisode]:
    folder = info.root / "meta" / "episodes"
    files = sorted(folder.glob("chunk-*/file-*.parquet"))
    if not files:
        raise SourceError("holds no chunk-*/file-*.parquet episode tables", folder)
    columns = ["episode_index", "tasks", "dataset_from_index", "dataset_to_index", "data/chunk_index", "data/file_index"]
    for camera in video_cameras:
        columns += [f"videos/{camera}/chunk_index", f"videos/{camera}/file_index", f"videos/{camera}/from_timestamp"]
    episodes = []
    for path in files:
        for row in _read_parquet(path, columns).to_pylist():
            videos = {
                cam: (_video_file(info, cam, chunk_index=row[f"videos/{cam}/chunk_index"], file_index=row[f"videos/{cam}/file_index"]),
                      float(row[f"videos/{cam}/from_timestamp"]))
                for cam in video_cameras
            }
            data = Path(info.data_path.format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]))
            episodes.append(LeRobotEpisode(int(row["episode_index"]), int(row["dataset_from_index"]),
                                           int(row["dataset_to_index"]) - 1, tuple(row["tasks"] or ()), data, videos))
    return _check_order(episodes, folder)


def _read_v21(info: DatasetInfo, video_cameras: list[str]) -> list[LeRobotEpisode]:
    path = info.root / "meta" / "episodes.jsonl"
    episodes, start = [], 0
    for i, row in enumerate(sorted(_read_jsonl(path), key=lambda r: r.get("episode_index", -1))):
        try:
            index, length, tasks = int(row["episode_index"]), int(row["length"]), tuple(row.get("tasks") or ())
        except (KeyError, TypeError, ValueError):
            raise SourceError("rows need episode_index and length", path, i) from None
        names = {"episode_chunk": index // info.chunks_size, "episode_index": index}
        videos = {cam: (_video_file(info, cam, **names), 0.0) for cam in video_cameras}
        episodes.append(LeRobotEpisode(index, start, start + length - 1, tasks, Path(info.data_path.format(**names)), videos))
        start += length
    return _check_order(episodes, path)


def read_episodes(info: DatasetInfo) -> list[LeRobotEpisode]:
    """Every episode in episode_index order, validated for gaps; data and video files must exist."""
    video_cameras = [f.name for f in info.cameras if f.dtype == "video"]
    episodes = _read_v21(info, video_cameras) if info.version == "v2.1" else _read_v30(info, video_cameras)
    seen: set[Path] = set()
    for episode in episodes:
        for rel, kind in [(episode.data_file, "data file")] + [(v[0], "video file") for v in episode.videos.values()]:
            if rel not in seen:
                seen.add(rel)
                if not (info.root / rel).is_file():
                    raise SourceError(f"{kind} of episode {episode.index} is missing", info.root / rel)
    return episodes
