"""vgr (visual goal reaching): `reach the goal state in <img>`, the goal being a raw segment's last frame."""

from __future__ import annotations

import numpy as np

from oe_data.records import Sample, Segment
from oe_data.subsets.base import SEGMENTS, BuildContext, PlanItem, Subset

PROMPT = "reach the goal state in "


def candidates(split, config) -> list[tuple[int, int, int]]:
    """Non-overlapping `segment_length`-frame segments from each episode's start; none crosses an episode boundary."""
    length = config.segment_length
    out = []
    for episode in split.episodes:
        for start in range(episode.start, episode.end - length + 2, length):
            out.append((start, start + length - 1, episode.index))
    return out


def instruction(goal: Segment) -> tuple[Segment, ...]:
    """The prompt and the goal picture (a frame reference or an inline image)."""
    return (Segment(text=PROMPT), goal)


def build(item: PlanItem, rng: np.random.Generator, ctx: BuildContext) -> Sample:
    # VGR segments are cut from raw episodes, so they carry no task label or annotation text.
    return Sample(item.sample_id, item.subset, None, None, item.start, item.end, instruction(Segment(frame=item.end)))


# The suite's VGR rows are chains of composed goals (oe_bench.goal_images), built by oe_bench.rows.build_sequence.
SUBSET = Subset("vgr", "VGR", build, prompt=PROMPT, made_from=SEGMENTS, segments=candidates,
                suite_row="oe_bench.goal_images:vgr_row", suite_chain=True, suite_stream=3, sheet_image_height=190)
