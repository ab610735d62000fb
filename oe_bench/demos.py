"""Demo retrieval for VGR / VDL: annotated windows of the source indexed by task and scene, with a fallback rule."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from oe_data.subsets.vdl import demo_frames
from oe_data.records import Window
from oe_data.sources.calvin import CalvinSplit

# What --allow-fallback does for a task without a window in the allowed scenes, tried in this order:
FALLBACKS = {
    "other-scene": "a window of the same task from a scene outside the level's allowed scenes "
    "(hard still changes its viewpoint)",
    "lang": "no window of the task anywhere in the source: the subtask is given CALVIN's evaluation sentence as text",
}


@dataclass(frozen=True)
class Demo:
    """One annotated window usable as a demonstration; frames are ids local to `split`."""

    split: str
    window: Window

    @property
    def key(self) -> str:
        return f"{self.split}/{self.window.index}"

    @property
    def scene(self) -> str:
        return self.window.scene

    @property
    def goal_frame(self) -> int:
        """The goal image of VGR: the window's last frame (CALVIN ends are inclusive)."""
        return self.window.end

    def frames(self, n: int) -> list[int]:
        """`n` demo frames uniform over the window, first and last included (VDL)."""
        return demo_frames(self.window.start, self.window.end, n)

    def provenance(self) -> dict:
        w = self.window
        return {"split": self.split, "window": w.index, "scene": w.scene, "start": w.start, "end": w.end,
                "annotation": w.text}


@dataclass(frozen=True)
class Resolved:
    """The windows a task may draw from, and the fallback taken to find them (None: none needed)."""

    task: str
    demos: tuple[Demo, ...]
    fallback: str | None = None


class DemoIndex:
    """Annotated windows of every split, by (task, scene), in a fixed order (split name, window index)."""

    def __init__(self, splits: Mapping[str, CalvinSplit]):
        self._by_task: dict[str, list[Demo]] = {}
        for name in sorted(splits):
            for window in splits[name].windows:
                self._by_task.setdefault(window.task, []).append(Demo(name, window))

    def find(self, task: str, scenes: Iterable[str] | None = None) -> list[Demo]:
        """Windows of `task` whose scene is in `scenes` (every scene when None)."""
        allowed = None if scenes is None else set(scenes)
        return [d for d in self._by_task.get(task, []) if allowed is None or d.scene in allowed]

    def resolve(self, task: str, scenes: Iterable[str], allow_fallback: bool) -> Resolved | None:
        """Windows for `task` in `scenes`; with `allow_fallback` the FALLBACKS rule, else None when there are none."""
        demos = self.find(task, scenes)
        if demos:
            return Resolved(task, tuple(demos))
        if not allow_fallback:
            return None
        anywhere = self.find(task)
        if anywhere:
            return Resolved(task, tuple(anywhere), "other-scene")
        return Resolved(task, (), "lang")
