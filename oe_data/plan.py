"""The subset plan: which windows and raw segments become samples of which subset (seeded, no frame reads)."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from oe_data.config import ConvertConfig
from oe_data.instructions.base import PlanItem
from oe_data.sources.protocol import Source


def subset_key(subset: str) -> int:
    return zlib.crc32(subset.encode())


def sample_rng(seed: int, item: PlanItem) -> np.random.Generator:
    """A per-sample RNG: depends on the sample only, never on scheduling or worker count."""
    window = -1 if item.window is None else item.window.index
    return np.random.default_rng(np.random.SeedSequence([seed, subset_key(item.subset), item.start, item.end, window + 1]))


def vgr_candidates(split: Source, length: int) -> list[tuple[int, int, int]]:
    """Non-overlapping `length`-frame segments from each episode's start; none crosses an episode boundary."""
    out = []
    for episode in split.episodes:
        for start in range(episode.start, episode.end - length + 2, length):
            out.append((start, start + length - 1, episode.index))
    return out


@dataclass(frozen=True)
class Plan:
    items: tuple[PlanItem, ...]  # sorted by (start, subset order, end)
    frames: np.ndarray  # sorted unique frame ids that any item needs
    vgr_candidates: int

    def count(self, subset: str) -> int:
        return sum(1 for item in self.items if item.subset == subset)


def make_plan(split: Source, config: ConvertConfig) -> Plan:
    windows = split.windows
    items: list[PlanItem] = []
    for subset in config.subsets:
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, subset_key(subset)]))
        if subset == "vgr":
            pool = vgr_candidates(split, config.segment_length)
            k = min(round(config.fraction(subset) * len(windows)), len(pool))
            for i in sorted(rng.choice(len(pool), size=k, replace=False).tolist()):
                start, end, episode = pool[i]
                items.append(PlanItem(subset, start, end, episode, split.scene_of(start)))
        else:
            k = round(config.fraction(subset) * len(windows))
            for i in sorted(rng.choice(len(windows), size=k, replace=False).tolist()):
                w = windows[i]
                items.append(PlanItem(subset, w.start, w.end, w.episode, w.scene, w))
    order = {s: n for n, s in enumerate(config.subsets)}
    items.sort(key=lambda it: (it.start, order[it.subset], it.end, it.sample_id))
    if items:
        frames = np.unique(np.concatenate([np.arange(it.start, it.end + 1, dtype=np.int64) for it in items]))
    else:
        frames = np.zeros(0, dtype=np.int64)
    return Plan(tuple(items), frames, len(vgr_candidates(split, config.segment_length)))
