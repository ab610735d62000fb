"""vos (visual object specification): each object phrase becomes an image of that object, `grasp the <img> and ...`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from oe_data.records import Sample, Segment
from oe_data.subsets.base import BuildContext, PlanItem, Subset
from oe_data.subsets.phrases import Match, Vocabulary


def instruction(text: str, vocabulary: Vocabulary, draw: Callable[[Match], bytes | None]) -> list[Segment]:
    """Text pieces verbatim; each object phrase -> the image `draw` gives for it, or its words when it gives None."""
    out: list[Segment] = []
    pending = ""
    for piece in vocabulary.split(text):
        image = draw(piece) if isinstance(piece, Match) else None
        if image is not None:
            if pending:
                out.append(Segment(text=pending))
                pending = ""
            out.append(Segment(image=image))
        else:
            pending += piece.text if isinstance(piece, Match) else piece
    if pending:
        out.append(Segment(text=pending))
    return out


def segments(text: str, pool, rng: np.random.Generator, scene: str | None = None) -> list[Segment]:
    """`instruction` with crops drawn with `rng` from the shard set's object pool (from `scene` first when given).

    The crop is the sample's default image: it is a crop of the shard set's pool, so a trainer can recognise
    the mention by it and draw another crop of the same object per training example (oe_train.data)."""
    return instruction(text, pool.vocabulary,
                       lambda m: pool.draw(m.object, rng, scene).image if pool.has(m.object) else None)


def build(item: PlanItem, rng: np.random.Generator, ctx: BuildContext) -> Sample | None:
    w = item.window
    parts = segments(w.text, ctx.resources["objects"], rng)  # the object's pool, every scene (the paper)
    # No phrase, or none whose object has a usable crop: the configured fallback.
    if not any(s.image is not None for s in parts):
        if ctx.options.vos_fallback == "skip":
            return None
        parts = [Segment(text=w.text)]  # fallback "lang": the annotation as it is
    return Sample(item.sample_id, item.subset, w.task, w.text, item.start, item.end, tuple(parts))


SUBSET = Subset("vos", "VOS", build, needs=("objects",), suite_row="oe_bench.rows:vos_row", suite_stream=1,
                sheet_image_height=64)
