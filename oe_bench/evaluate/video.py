"""Rollout videos: static and gripper views side by side under a caption, as MP4 (OpenCV) or GIF (Pillow)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from oe_data.errors import ConfigError
from oe_data.shards.files import commit

FORMATS = ("mp4", "gif")
FPS = 30  # CALVIN's control rate
GIF_STRIDE = 3  # GIFs keep every 3rd step (10 fps) to stay small
CAPTION_H = 22
VIEW = 200  # each view is scaled to VIEW x VIEW


def video_name(subset: str, sequence_id: int, fmt: str) -> str:
    return f"{subset}-{sequence_id:05d}.{fmt}"


def compose(obs: dict, caption: str) -> np.ndarray:
    """(CAPTION_H + VIEW, 2 * VIEW, 3) uint8 RGB: caption bar over static | gripper."""
    views = []
    for key in ("rgb_static", "rgb_gripper"):
        img = obs.get(key)
        views.append(np.zeros((VIEW, VIEW, 3), np.uint8) if img is None
                     else cv2.resize(np.asarray(img, np.uint8), (VIEW, VIEW), interpolation=cv2.INTER_NEAREST))
    bar = np.full((CAPTION_H, 2 * VIEW, 3), 255, np.uint8)
    cv2.putText(bar, caption[:64], (4, CAPTION_H - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, np.concatenate(views, axis=1)], axis=0)


class VideoRecorder:
    """A rollout observer that writes one sequence's video; the file appears (atomically) on close()."""

    def __init__(self, path: str | Path, title: str, tasks: list[str], fmt: str = "mp4"):
        if fmt not in FORMATS:
            raise ConfigError(f"unknown video format '{fmt}'; choose {', '.join(FORMATS)}")
        self.path = Path(path)
        self.title, self.tasks, self.fmt = title, tasks, fmt
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp.{fmt}")
        self._writer = None
        self._gif: list = []
        self.frames = 0

    def wants(self, step: int) -> bool:
        """Whether step `step`'s frame goes into the video (only those are rendered for it)."""
        return self.fmt != "gif" or step % GIF_STRIDE == 0

    def __call__(self, subtask: int, step: int, obs: dict) -> None:
        if not self.wants(step):
            return
        task = self.tasks[subtask] if subtask < len(self.tasks) else "?"
        frame = compose(obs, f"{self.title}  {subtask + 1}/{len(self.tasks)} {task}  t={step}")
        self.frames += 1
        if self.fmt == "mp4":
            if self._writer is None:
                h, w = frame.shape[:2]
                self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (w, h))
            self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        else:
            from PIL import Image

            self._gif.append(Image.fromarray(frame).quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=0))

    def abort(self) -> None:
        """Drop an unfinished video (its rollout failed): release the writer, remove the temporary file."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        self._gif = []
        self._tmp.unlink(missing_ok=True)

    def close(self) -> Path | None:
        if self.fmt == "mp4":
            if self._writer is None:
                return None
            self._writer.release()
        else:
            if not self._gif:
                return None
            self._gif[0].save(self._tmp, save_all=True, append_images=self._gif[1:], loop=0,
                              duration=int(1000 * GIF_STRIDE / FPS))
            self._gif = []
        commit(self._tmp, self.path)
        return self.path
