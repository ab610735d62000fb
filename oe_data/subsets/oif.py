"""oif (optical instruction following): `follow the command in <img>`, the annotation rendered as an image."""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np

from oe_data import images
from oe_data.errors import OEWarning
from oe_data.records import Sample, Segment
from oe_data.subsets.base import BuildContext, PlanItem, Subset

PROMPT = "follow the command in "


@lru_cache(maxsize=8)
def _renderer(style: str):
    # Fallback when the conversion did not load one: one renderer (one Matplotlib canvas) per style and process.
    from oe_data.render import TextRenderer, TextStyleConfig

    return TextRenderer(TextStyleConfig(style=style))


def describe_styles(options) -> dict:
    """The font families and backgrounds a conversion's OIF subset draws from (for its manifest)."""
    return _renderer(getattr(options, "oif_style", "mixed")).describe()


def instruction(rendered: np.ndarray) -> tuple[Segment, ...]:
    """The prompt and the rendered text image, as PNG: text edges are exactly what JPEG smears."""
    return (Segment(text=PROMPT), Segment(image=images.encode(rendered, "png")))


def build(item: PlanItem, rng: np.random.Generator, ctx: BuildContext) -> Sample | None:
    from oe_data.render import UnrenderableText

    w = item.window
    if w is None:  # OIF renders the annotation; a raw segment has none
        return None
    renderer = ctx.resources.get("text_renderer") or _renderer(getattr(ctx.options, "oif_style", "mixed"))
    try:
        rendered = renderer.render(w.text, rng)
    except UnrenderableText as exc:  # refused in one line, counted as skipped in the manifest
        warnings.warn(f"OIF sample of annotation {w.index} skipped: {exc.problem}", OEWarning, stacklevel=2)
        return None
    provenance = tuple(sorted(rendered.provenance().items()))
    return Sample(item.sample_id, item.subset, w.task, w.text, item.start, item.end, instruction(rendered.image),
                  provenance)


SUBSET = Subset("oif", "OIF", build, prompt=PROMPT, needs=("text_renderer",), suite_row="oe_bench.rows:oif_row", suite_stream=2,
                sheet_image_height=190)
