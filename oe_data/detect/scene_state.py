"""The `scene-state` detector: object boxes from a source's scene model (CALVIN: recorded scene_obs, camera calibration)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Sequence

import numpy as np

from oe_data.detect.base import Detection, FrameContext
from oe_data.errors import OEError, SourceError
from oe_data.sources.calvin.model import CalvinSceneModel
from oe_data.sources.calvin.scene import Box


@dataclass
class SceneStateDetector:
    """Projects each object's 3-D extent into the scene model's camera; needs no weights and scores every box 1.0."""

    name: ClassVar[str] = "scene-state"
    needs_weights: ClassVar[bool] = False
    # Pixels added on every side of a box (the projected box is already tight; 4 px suits block crops).
    pad: float = 0.0
    # Drop a box when the gripper's 2-D box covers more than this fraction of it; None keeps every box.
    max_gripper_overlap: float | None = None
    # Keep objects whose box the image border cuts (e.g. the lightbulb in scenes A and D).
    keep_clipped: bool = True
    # Keep blocks known to be hidden behind the sliding door (their crop would show the door).
    keep_hidden: bool = False
    # The source's scene model (Source.scene_model); CALVIN's, the only simulator source, by default.
    model: Any = field(default_factory=CalvinSceneModel)

    def boxes(self, context: FrameContext) -> dict[str, Box]:
        """Every object's box for one frame, with its clipped / hidden / gripper-overlap flags."""
        try:
            return self.model.object_boxes(context.scene, {"scene_obs": context.scene_obs, "robot_obs": context.robot_obs})
        except OEError as exc:
            raise SourceError(exc.problem, exc.path, context.frame_index) from None

    def keep(self, box: Box) -> bool:
        """Whether a box passes this detector's filters."""
        if box.area <= 0 or (box.hidden and not self.keep_hidden):
            return False
        if box.clipped and not self.keep_clipped:
            return False
        overlap = box.gripper_overlap
        return self.max_gripper_overlap is None or overlap is None or overlap <= self.max_gripper_overlap

    def detect(
        self,
        images: Sequence[np.ndarray | None],
        objects: Sequence[str],
        contexts: Sequence[FrameContext],
    ) -> list[list[Detection]]:
        """One box per requested object per image; names that are not objects of the scene model get none."""
        if len(images) != len(contexts):
            raise ValueError(f"{len(images)} images but {len(contexts)} contexts")
        wanted = list(dict.fromkeys(n for n in map(self.model.canonical_object, objects) if n is not None))
        out = []
        for image, context in zip(images, contexts):
            sx, sy = _scale(image, self.model.image_size)
            found = []
            boxes = self.boxes(context)
            for name in wanted:
                box = boxes[name]
                if not self.keep(box):
                    continue
                x0, y0, x1, y1 = box.as_tuple()
                x0, y0 = max(x0 - self.pad, 0.0), max(y0 - self.pad, 0.0)
                x1 = min(x1 + self.pad, float(self.model.image_size))
                y1 = min(y1 + self.pad, float(self.model.image_size))
                found.append(Detection(name, (x0 * sx, y0 * sy, x1 * sx, y1 * sy), 1.0))
            out.append(found)
        return out


def _scale(image: np.ndarray | None, size: int) -> tuple[float, float]:
    """Boxes are computed for the model's (size x size) camera image; scale them when the caller passes a resized one."""
    if image is None:
        return 1.0, 1.0
    h, w = np.asarray(image).shape[:2]
    return w / size, h / size
