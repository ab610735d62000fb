"""lang: the original annotation, unchanged (keeps plain language ability); a suite's control."""

from __future__ import annotations

import numpy as np

from oe_data.records import Sample, Segment
from oe_data.subsets.base import BuildContext, PlanItem, Subset


def instruction(text: str) -> tuple[Segment, ...]:
    """The text as it is (also every other subset's fallback)."""
    return (Segment(text=text),)


def build(item: PlanItem, rng: np.random.Generator, ctx: BuildContext) -> Sample:
    w = item.window
    return Sample(item.sample_id, item.subset, w.task, w.text, item.start, item.end, instruction(w.text))


SUBSET = Subset("lang", "Lang", build, suite_row="oe_bench.rows:lang_row", suite_stream=0)
