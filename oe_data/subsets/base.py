"""What a subset is (its spec) and what its builder receives: the plan item, a per-sample RNG, shared resources."""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from oe_data.records import Sample, Window

WINDOWS = "windows"  # made from annotated windows (the annotation text is the source)
SEGMENTS = "segments"  # made from raw segments cut from episodes (no annotation)


@dataclass(frozen=True)
class PlanItem:
    """One sample to build: an annotated window (lang/vos/oif/vdl) or a raw segment (vgr, window=None)."""

    subset: str
    start: int
    end: int  # inclusive
    episode: int
    scene: str
    window: Window | None = None

    @property
    def sample_id(self) -> str:
        if self.window is not None:
            return f"{self.subset}-{self.window.index:07d}"
        return f"{self.subset}-{self.start:07d}-{self.end:07d}"


@dataclass
class BuildContext:
    """Resources shared by all builders of one conversion (read-only while building)."""

    options: Any  # oe_data.config.ConvertConfig
    resources: dict[str, Any] = field(default_factory=dict)  # resource name (Subset.needs) -> prepared resource


class Builder(Protocol):
    def __call__(self, item: PlanItem, rng: np.random.Generator, ctx: BuildContext) -> Sample | None:
        """Build the sample, or None when this item cannot make one (counted as skipped in the manifest)."""
        ...


# (split, config) -> candidate raw segments (start, end inclusive, episode) a SEGMENTS subset draws from.
Segmenter = Callable[[Any, Any], list[tuple[int, int, int]]]


@dataclass(frozen=True)
class Subset:
    """One subset: its names, what it is made from and needs prepared, how it builds a sample and a suite row."""

    name: str  # on-disk and command-line name, e.g. "vos"
    display: str  # the name a report or a sheet shows, e.g. "VOS"
    build: Builder  # conversion: a plan item -> a Sample
    prompt: str | None = None  # the text an instruction starts with (None: the source text's own words)
    made_from: str = WINDOWS  # WINDOWS or SEGMENTS
    segments: Segmenter | None = None  # SEGMENTS: the candidates a plan draws from
    needs: tuple[str, ...] = ()  # resources (oe_data.resources.RESOURCES) prepared before any job
    # Suite side: "module:function" of its row builder (kit, task, rng) -> (instruction, provenance), imported
    # when a suite is built (oe_data does not import oe_bench); None: the subset has no suite rows.
    suite_row: str | None = None
    # The row builder takes a goal chain too, (kit, task, rng, chain) -> (instruction, provenance, goal): each
    # subtask's goal is composed from the state the previous one left (VGR).
    suite_chain: bool = False
    # Stream of a suite subtask's RNG; the built-in subsets keep the numbers their suites were built with.
    suite_stream: int | None = None
    sheet_image_height: int = 96  # px an inline image is drawn at in a suite sheet (oe_bench.show)

    def __post_init__(self) -> None:
        if self.made_from not in (WINDOWS, SEGMENTS):
            raise ValueError(f"subset {self.name}: made_from must be {WINDOWS!r} or {SEGMENTS!r}")
        if (self.made_from == SEGMENTS) != (self.segments is not None):
            raise ValueError(f"subset {self.name}: a {SEGMENTS!r} subset, and only one, gives `segments`")

    @property
    def stream(self) -> int:
        """The suite RNG stream: the declared one, else a hash of the name (independent of the registry order)."""
        return self.suite_stream if self.suite_stream is not None else zlib.crc32(self.name.encode())
