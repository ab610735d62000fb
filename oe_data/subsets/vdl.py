"""vdl (video demo learning): `perform the demonstrated actions in <img> <img> <img> <img>`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from oe_data.records import Sample, Segment
from oe_data.subsets.base import BuildContext, PlanItem, Subset

PROMPT = "perform the demonstrated actions in "


def demo_frames(start: int, end: int, n: int) -> list[int]:
    """`n` frames spread uniformly over [start, end], both ends included (fewer if the window is shorter)."""
    return sorted(set(np.rint(np.linspace(start, end, n)).astype(np.int64).tolist()))


def instruction(pictures: Sequence[Segment]) -> tuple[Segment, ...]:
    """The prompt, then the demo's pictures (frame references or inline images) separated by spaces."""
    segments = [Segment(text=PROMPT)]
    for n, picture in enumerate(pictures):
        if n:
            segments.append(Segment(text=" "))
        segments.append(picture)
    return tuple(segments)


def build(item: PlanItem, rng: np.random.Generator, ctx: BuildContext) -> Sample:
    w = item.window
    frames = demo_frames(item.start, item.end, ctx.options.vdl_frames)
    segments = instruction([Segment(frame=frame) for frame in frames])
    return Sample(item.sample_id, item.subset, w.task, w.text, item.start, item.end, segments)


SUBSET = Subset("vdl", "VDL", build, prompt=PROMPT, suite_row="oe_bench.rows:vdl_row", suite_stream=4, sheet_image_height=74)
