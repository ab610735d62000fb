"""Source kind -> (detect, open). Adding a source is one plug-in package under sources/ and one line in SOURCES."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from oe_data.errors import SourceError
from oe_data.sources.protocol import Source


@dataclass(frozen=True)
class Plugin:
    """Where a source kind lives: `detect(path) -> bool` and `open(path, **options) -> {split: Source}` in `module`."""

    module: str
    detect: str
    open: str
    looks_for: str  # what detect looks for, for the error when nothing matches
    root: str  # "split": one shard set per split under --out unless the path is one split; "one": one at --out

    def function(self, name: str):
        return getattr(importlib.import_module(self.module), name)


SOURCES: dict[str, Plugin] = {
    "calvin": Plugin("oe_data.sources.calvin", "is_calvin_path", "open_calvin", "a CALVIN split folder (ep_start_end_ids.npy, episode_*.npz) or a root with training/ or validation/", "split"),
    "lerobot": Plugin("oe_data.sources.lerobot", "is_lerobot_root", "open_lerobot", "a LeRobot dataset root (meta/info.json)", "one"),
}


@dataclass(frozen=True)
class SourceRef:
    """A picklable reference to one split of a source: what job workers reopen it from (cached per process)."""

    kind: str
    path: str  # the split's own path
    split: str
    options: tuple[tuple[str, Any], ...] = ()  # keyword options of the plug-in's open (e.g. cameras)

    def open(self) -> Source:
        return _reopen(self)

    @classmethod
    def of(cls, source: Source) -> "SourceRef":
        """The reference of an open source (its kind from its metadata, its camera selection kept)."""
        cameras = tuple(c.name for c in source.cameras)
        return cls(source.metadata()["kind"], str(source.path), source.name, (("cameras", cameras),))


@dataclass(frozen=True)
class Opened:
    """A source path opened: its kind, its splits, and whether the path is a root (one shard set per split)."""

    kind: str
    splits: dict[str, Source]
    is_root: bool


def kind_of(path: str | Path) -> str | None:
    """The kind of source at `path`, or None when no registered source recognises it."""
    path = Path(path)
    return next((kind for kind, plugin in SOURCES.items() if plugin.function(plugin.detect)(path)), None)


def detect(path: str | Path) -> str:
    """The kind of source at `path`; SourceError naming what was looked for when none matches."""
    path = Path(path)
    if not path.exists():
        raise SourceError("does not exist", path)
    kind = kind_of(path)
    if kind is not None:
        return kind
    wanted = "; nor ".join(p.looks_for for p in SOURCES.values())
    raise SourceError(f"is not a dataset oe-data reads: it is neither {wanted}", path)


def open_source(path: str | Path, **options: Any) -> Opened:
    """Open the source at `path` ({split: Source}); options (e.g. cameras) go to the plug-in's open."""
    kind = detect(path)
    plugin = SOURCES[kind]
    splits = plugin.function(plugin.open)(Path(path), **{k: v for k, v in options.items() if v is not None})
    is_root = plugin.root == "split" and not (len(splits) == 1 and Path(next(iter(splits.values())).path) == Path(path))
    return Opened(kind, splits, is_root)


@lru_cache(maxsize=4)
def _reopen(ref: SourceRef) -> Source:
    plugin = SOURCES[ref.kind]
    return plugin.function(plugin.open)(Path(ref.path), **dict(ref.options))[ref.split]
