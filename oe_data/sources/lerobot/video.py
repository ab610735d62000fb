"""Streaming video decode with PyAV: frames asked for at increasing timestamps are each decoded once."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np
from av.video.reformatter import VideoReformatter

from oe_data.errors import SourceError

TOLERANCE_S = 1e-4  # LeRobotDataset's default tolerance_s between a parquet timestamp and a video frame
SEEK_AHEAD_S = 1.0  # a forward jump longer than this seeks to the nearest keyframe instead of decoding through


class VideoCursor:
    """One camera's decoder: holds at most one open file and one decoded frame, so memory stays flat."""

    def __init__(self, tolerance_s: float = TOLERANCE_S):
        self.tolerance_s = tolerance_s
        self._path: Path | None = None
        self._container = None
        self._stream = None
        self._frames = None
        self._current: tuple[float, av.VideoFrame] | None = None
        self._rgb: np.ndarray | None = None
        # One converter per cursor: PyAV's shared one rebuilds its swscale context whenever cameras of
        # different sizes alternate, which costs more than the decode itself.
        self._reformatter = VideoReformatter()

    def _open(self, path: Path, t: float) -> None:
        self.close()
        try:
            self._container = av.open(str(path))
            self._stream = self._container.streams.video[0]
        except FileNotFoundError:
            raise SourceError("video file is missing", path) from None
        except (av.FFmpegError, IndexError) as exc:
            raise SourceError(f"cannot be opened as a video ({exc})", path) from None
        self._path = path
        # A job starting inside a file decodes from the keyframe before t, not from the file's start.
        self._restart(t if t > SEEK_AHEAD_S else None)

    def _restart(self, t: float | None) -> None:
        if t is not None:
            self._container.seek(max(int(t / self._stream.time_base), 0), stream=self._stream, backward=True)
        self._frames = self._container.decode(self._stream)
        self._current = None
        self._rgb = None

    def _advance(self, path: Path, index: int, t: float) -> None:
        try:
            frame = next(self._frames)
        except StopIteration:
            end = "no frames" if self._current is None else f"its last frame at {self._current[0]:.4f} s"
            raise SourceError(f"video is shorter than its timestamps: {end}, frame {index} needs {t:.4f} s", path, index) from None
        except av.FFmpegError as exc:
            raise SourceError(f"cannot be decoded ({exc})", path, index) from None
        self._current = (float(frame.time), frame)
        self._rgb = None

    def frame(self, path: Path, t: float, index: int) -> np.ndarray:
        """The (h, w, 3) uint8 frame of `path` within tolerance of `t` seconds (`index` names it in errors)."""
        if path is not self._path and path != self._path:
            self._open(path, t)
        elif self._current is not None and (t < self._current[0] - self.tolerance_s or t > self._current[0] + SEEK_AHEAD_S):
            self._restart(t)
        while self._current is None or self._current[0] < t - self.tolerance_s:
            self._advance(path, index, t)
        ts, frame = self._current
        if abs(ts - t) >= self.tolerance_s:
            raise SourceError(f"no video frame within {self.tolerance_s} s of {t:.4f} s (nearest {ts:.4f} s)", path, index)
        if self._rgb is None:
            self._rgb = self._reformatter.reformat(frame, format="rgb24").to_ndarray()
        return self._rgb

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
        self._path = self._container = self._stream = self._frames = self._current = self._rgb = None
