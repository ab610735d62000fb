"""Everything a run needs before its first step: shard sets, model, action tokenizer, example sources."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable

from oe_data.errors import ConfigError
import oe_train.checkpoint as checkpoint
import oe_train.model as models
from oe_train.action_tokenizer import ActionTokenizer
from oe_train.config import TrainConfig
from oe_train.data import ObjectDraws, ShardExamples, SampleOptions, parse_weights
from oe_train.prompt import Encoder, PromptFormat
from oe_train.sampling import evenly_spaced
from oe_train.spec import DatasetSpec, binary_dims


def split_roots(path: str | Path) -> tuple[Path, Path | None]:
    """A shard set -> (it, None); a root holding training/ and validation/ shard sets -> (training, validation)."""
    import oe_data.shards
    from oe_data.layout import MANIFEST

    path = Path(path)
    if (path / "training" / MANIFEST).is_file() and not (path / MANIFEST).is_file():
        val = path / "validation"
        return path / "training", (val if (val / MANIFEST).is_file() else None)
    oe_data.shards.open(path)  # raises the reader's one-line ShardError (no manifest, unknown version)
    return path, None


def sample_options(cfg: TrainConfig, spec: DatasetSpec) -> SampleOptions:
    """How examples are built: the config's chunk, padding and layout, the cameras chosen from the shard set's."""
    return SampleOptions(chunk=cfg.chunk, pad=cfg.pad, observation=cfg.observation,
                         cameras=spec.choose_cameras(cfg.cameras))


def make_action_tokenizer(cfg: TrainConfig, spec: DatasetSpec, token_ids: list[int]) -> ActionTokenizer:
    """The manifest's action vector mapped onto [-1, 1]: by its min/max (stats) or by its declared bounds."""
    if cfg.action_range == "bounds":
        if spec.action_bounds is None:
            raise ConfigError(f"--action-range bounds: the shard set declares no bounds for its actions "
                              f"'{spec.action}' (action_bounds null); use --action-range stats")
        lo, hi = spec.action_bounds
        dim = spec.action_dim
        binary = binary_dims(spec.stats.get(spec.action), (lo,) * dim, (hi,) * dim)
        return ActionTokenizer.from_bounds(token_ids, spec.action_bounds, dim, spec.action, binary)
    tok = ActionTokenizer.from_stats(spec.stats, token_ids, spec.action)
    if tok.dim != spec.action_dim:
        raise ConfigError(f"manifest stats of '{spec.action}' have {tok.dim} dims, its vectors say {spec.action_dim}")
    return tok


def load_start_model(cfg: TrainConfig) -> models.Loaded:
    """The weights a fresh run starts from: --init (a run or checkpoint) or --model."""
    if cfg.init:
        return models.load(str(checkpoint.resolve(cfg.init)), dtype=cfg.dtype)
    return models.load(cfg.model, seed=cfg.seed, dtype=cfg.dtype)


@dataclass
class Sources:
    """Example sources by name, their item counts and the mixing weights."""

    examples: dict[str, Callable] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    weights: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def instruct_sources(cfg: TrainConfig, train: Path, spec: DatasetSpec,
                     action_tokenizer: ActionTokenizer) -> tuple[Sources, ShardExamples]:
    import oe_data.shards

    present = oe_data.shards.open(train).subsets
    weights = parse_weights(cfg.subsets, present)
    draws = ObjectDraws(cfg.seed, cfg.same_scene) if cfg.object_images == "draw" else None
    shard = ShardExamples(train, list(weights), action_tokenizer, sample_options(cfg, spec), draws)
    src = Sources(weights=weights)
    for s in weights:
        src.examples[s] = partial(shard.example, s)
        src.counts[s] = shard.count(s)
        if cfg.overfit:
            items = list(evenly_spaced(shard.count(s), cfg.overfit))
            src.examples[s] = partial(_pick, src.examples[s], items)
            src.counts[s] = len(items)
    empty = [s for s, n in src.counts.items() if n == 0]
    if empty:
        raise ConfigError(f"subset(s) {', '.join(empty)} have no samples", train)
    return src, shard


def _pick(example: Callable, items: list[int], i: int, draw: int | None = None):
    return example(items[i], draw)


def grounding_sources(cfg: TrainConfig, train: Path) -> Sources:
    from oe_train.grounding import BankGroundingExamples, MGroundingExamples

    src = Sources()
    for n, path in enumerate(cfg.grounding_json):
        reader = MGroundingExamples(path, cfg.image_root)
        name = f"mgrounding{n}"
        src.examples[name], src.counts[name] = reader.example, len(reader)
        if reader.skipped:
            src.notes.append(f"{path}: skipped {reader.skipped_summary()}")
    if cfg.bank_grounding:
        bank = BankGroundingExamples(train, seed=cfg.seed)
        if len(bank):
            src.examples["bank"], src.counts["bank"] = bank.example, len(bank)
        else:
            src.notes.append(f"{train}: no object bank (objects/ table absent or empty): no generated grounding samples")
    src.counts = {k: v for k, v in src.counts.items() if v}
    if not src.counts:
        raise ConfigError("stage grounding has no data: give --grounding-json (MGrounding-style) or --bank-grounding "
                          "with a shard set that has an object bank (oe-data convert with the vos subset)", train)
    src.weights = {k: float(v) for k, v in src.counts.items()}  # uniform over all grounding items
    return src


def encoder_for(loaded: models.Loaded, style: str | None = None) -> Encoder:
    fmt = PromptFormat(style) if style else PromptFormat.for_tokenizer(loaded.tokenizer)
    return Encoder(loaded.processor, fmt)
