"""The conversion config: every option that changes the output bytes (and nothing that does not)."""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

from oe_data.errors import ConfigError, OEWarning
from oe_data.subsets import registry

SUBSETS = registry.names()  # the built-in subsets, in the canonical order

IMAGE_CODECS = ("jpeg", "png")
FORMATS = ("arrow", "mcap", "both")
# The OIF styles a conversion may draw: render.styles.TRAINING_STYLES (kept equal by a test; named here so
# that checking a config does not import Matplotlib). The held-out style is for benchmark suites only.
OIF_STYLES = ("plain", "hard", "mixed")


def check_seed(seed: int) -> int:
    """A seed numpy accepts: a non-negative integer."""
    if not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"--seed must be a non-negative integer, got {seed}")
    return seed


@dataclass(frozen=True)
class ConvertConfig:
    """What changes a conversion's bytes; each field's comment is also its `oe-data convert --help` text."""

    # Subsets to build (written in the canonical order of the subset registry, whatever order they are given in).
    subsets: tuple[str, ...] = SUBSETS
    # Fraction of the annotated windows drawn for each subset (independently per subset); VGR draws
    # fraction x windows raw segments. 0.4 each gives about twice the source (the paper's recipe).
    fractions: dict[str, float] = field(default_factory=lambda: {s: 0.4 for s in SUBSETS})
    seed: int = 0  # seed of every random choice; same input + config + seed => identical bytes
    # VGR segment length in frames (consecutive frames; the last one is the goal image).
    segment_length: int = 80
    vdl_frames: int = 4  # VDL demo frames, sampled uniformly over the window, first and last included
    # Frame image codec: jpeg (small, lossy) or png (lossless, ~4x larger).
    image_codec: str = "jpeg"
    jpeg_quality: int = 95  # JPEG quality 1-100
    shard_size: int = 1000  # frames per frame shard; also the unit of work of one conversion job
    # Output formats: arrow (what oe-train reads), mcap (Foxglove-viewable recordings) or both.
    format: str = "arrow"
    # OIF text style: plain, hard or mixed (a per-sample choice); never the suite's held-out fonts/backgrounds.
    oif_style: str = "mixed"
    detector: str = "scene-state"  # VOS object-bank detector: scene-state, owlv2 or grounding-dino
    detector_model: str | None = None  # model id or local path for owlv2 / grounding-dino
    objects_per_scene: int = 64  # frames sampled per scene for the VOS object bank
    # A shard set whose (reviewed, e.g. with 'oe-data objects reject') object bank is reused instead of detecting
    # one: its rejected crops are never drawn. Default: build the bank from this source.
    objects: str | None = None
    # VOS windows whose annotation names no known object: skip (counted) or lang (kept as plain language).
    vos_fallback: str = "skip"
    # JSON file {object: [phrases]} extending the built-in VOS object vocabulary.
    vocabulary: str | None = None
    # Cameras that make the observation, in order (a LeRobot dataset's camera features). Default: every camera of
    # the source, in the file's order.
    cameras: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        known = registry.names()
        unknown = [s for s in self.subsets if s not in known]
        if unknown:
            raise ConfigError(f"unknown subset(s) {', '.join(unknown)}; choose from {', '.join(known)}")
        if not self.subsets:
            raise ConfigError("no subsets selected")
        for name, value in self.fractions.items():
            if name not in known:
                raise ConfigError(f"fraction for unknown subset '{name}'")
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"fraction for '{name}' must lie in [0, 1], got {value}")
        if self.image_codec not in IMAGE_CODECS:
            raise ConfigError(f"unknown image codec '{self.image_codec}'; choose from {', '.join(IMAGE_CODECS)}")
        if self.format not in FORMATS:
            raise ConfigError(f"unknown format '{self.format}'; choose from {', '.join(FORMATS)}")
        if self.shard_size < 1:
            raise ConfigError(f"shard size must be at least 1 frame, got {self.shard_size}")
        if self.segment_length < 2:
            raise ConfigError(f"segment length must be at least 2 frames, got {self.segment_length}")
        if self.vdl_frames < 2:
            raise ConfigError(f"VDL needs at least 2 frames, got {self.vdl_frames}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"JPEG quality must lie in 1..100, got {self.jpeg_quality}")
        if self.oif_style not in OIF_STYLES:
            reserved = " (heldout is reserved for benchmark suites)" if self.oif_style == "heldout" else ""
            raise ConfigError(f"unknown OIF text style '{self.oif_style}'; choose --oif-style from "
                              f"{', '.join(OIF_STYLES)}{reserved}")
        if self.vos_fallback not in ("skip", "lang"):
            raise ConfigError(f"unknown VOS fallback '{self.vos_fallback}'; choose skip or lang")
        check_seed(self.seed)
        if self.objects_per_scene < 1:
            raise ConfigError(f"--objects-per-scene must be at least 1 (frames sampled per scene for the VOS bank), "
                              f"got {self.objects_per_scene}")
        if self.cameras is not None:
            if not self.cameras or len(set(self.cameras)) != len(self.cameras):
                raise ConfigError(f"--cameras must name each camera once, got {', '.join(self.cameras) or 'none'}")
            object.__setattr__(self, "cameras", tuple(self.cameras))
        # Canonical order, so that the same selection always hashes the same.
        object.__setattr__(self, "subsets", registry.ordered(self.subsets))
        # Every built-in subset has a fraction (so that a config hashes the same whatever is registered), and
        # so has every selected one.
        fractions = {s: float(self.fractions.get(s, 0.4)) for s in registry.ordered((*SUBSETS, *self.subsets))}
        object.__setattr__(self, "fractions", fractions)

    def validate(self) -> "ConvertConfig":
        """What needs a look-up (detector names, the vocabulary file): called before any output exists. The detector's
        weights are checked with the source (oe_data.resources, why_unavailable)."""
        from oe_data.detect.registry import DETECTORS, OPEN_VOCABULARY
        from oe_data.subsets.phrases import read_vocabulary_file

        if self.detector not in DETECTORS:
            raise ConfigError(f"unknown detector '{self.detector}'; choose --detector from {', '.join(DETECTORS)}")
        if self.detector_model is not None and self.detector not in OPEN_VOCABULARY:
            raise ConfigError(f"detector '{self.detector}' takes no model; drop --detector-model or choose "
                              f"--detector {' or '.join(OPEN_VOCABULARY)}")
        if self.vocabulary is not None:
            if not Path(self.vocabulary).is_file():
                raise ConfigError("--vocabulary file does not exist; give a JSON file {object: [phrases]}", self.vocabulary)
            read_vocabulary_file(self.vocabulary)
        return self

    def check_source(self, split) -> None:
        """Refuse options that leave a selected subset empty on `split`; warn (OEWarning) about degenerate samples."""
        path = split.path
        longest = max(len(e) for e in split.episodes)
        if "vgr" in self.subsets and self.segment_length > longest:
            raise ConfigError(f"--segment-length {self.segment_length} is longer than every episode (the longest has "
                              f"{longest} frames), so VGR would be empty; choose at most {longest} or leave vgr out of --subsets", path)
        lengths = [w.end - w.start + 1 for w in split.windows]
        if "vdl" in self.subsets and lengths and self.vdl_frames > max(lengths):
            raise ConfigError(f"--vdl-frames {self.vdl_frames} is more than the frames of every annotation window (the "
                              f"longest has {max(lengths)}); choose at most {max(lengths)} or leave vdl out of --subsets", path)
        short = sum(n < self.vdl_frames for n in lengths)
        if "vdl" in self.subsets and short:
            warnings.warn(f"{path}: {short} of {len(lengths)} annotation windows are shorter than --vdl-frames "
                          f"{self.vdl_frames}; their VDL demos have fewer frames", OEWarning, stacklevel=2)
        single = sum(n == 1 for n in lengths)
        if single:
            warnings.warn(f"{path}: {single} of {len(lengths)} annotation windows are a single frame (start == end); "
                          "their samples show no motion", OEWarning, stacklevel=2)

    def fraction(self, subset: str) -> float:
        return self.fractions[subset]

    @property
    def formats(self) -> tuple[str, ...]:
        return ("arrow", "mcap") if self.format == "both" else (self.format,)

    def to_dict(self) -> dict:
        out = asdict(self) | {"subsets": list(self.subsets)}
        if self.cameras is None:  # the default leaves the digest of every earlier config (and its bytes) unchanged
            del out["cameras"]
        else:
            out["cameras"] = list(self.cameras)
        return out

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]
