"""The subset plan: which windows and raw segments become samples of which subset (seeded, no frame reads)."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from oe_data.config import ConvertConfig
from oe_data.subsets import registry
from oe_data.subsets.base import SEGMENTS, PlanItem
from oe_data.sources.protocol import Source


def subset_key(subset: str) -> int:
    return zlib.crc32(subset.encode())


def sample_rng(seed: int, item: PlanItem) -> np.random.Generator:
    """A per-sample RNG: depends on the sample only, never on scheduling or worker count."""
    window = -1 if item.window is None else item.window.index
    return np.random.default_rng(np.random.SeedSequence([seed, subset_key(item.subset), item.start, item.end, window + 1]))


@dataclass(frozen=True)
class Plan:
    items: tuple[PlanItem, ...]  # sorted by (start, subset order, end)
    frames: np.ndarray  # sorted unique frame ids that any item needs
    vgr_candidates: int  # raw segments the segment subsets could draw from (the manifest's plan section)

    def count(self, subset: str) -> int:
        return sum(1 for item in self.items if item.subset == subset)


def make_plan(split: Source, config: ConvertConfig) -> Plan:
    windows = split.windows
    items: list[PlanItem] = []
    candidates = 0
    for subset in config.subsets:
        spec = registry.get(subset)
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, subset_key(subset)]))
        if spec.made_from == SEGMENTS:  # raw segments, e.g. VGR's: as many as fraction x windows, at most all
            pool = spec.segments(split, config)
            candidates = len(pool)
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
    if not candidates:  # no segment subset selected: the manifest still says what VGR could draw from
        candidates = len(registry.get("vgr").segments(split, config))
    return Plan(tuple(items), frames, candidates)
