"""The training config: one dataclass, saved with the run, compared on --resume."""

from __future__ import annotations

import json
import math
from pathlib import Path
from dataclasses import asdict, dataclass, field, fields, replace

from oe_data.config import check_seed
from oe_data.errors import ConfigError

STAGES = ("grounding", "instruct")
MIXED_PRECISION = ("no", "bf16", "fp16")
# Fields that may differ when a run is resumed (they do not change what is computed).
RESUMABLE = ("shards", "out", "resume", "num_workers", "log_every", "save_every", "keep_checkpoints", "eval_items",
             "max_steps", "epochs")
OBJECT_IMAGES = ("draw", "fixed")
ACTION_RANGES = ("stats", "bounds")


@dataclass(frozen=True)
class FamilyDefaults:
    """What `lr`, `warmup_steps` and the run length default to for one kind of start model."""

    lr: float
    warmup: float  # warm-up steps (>= 1) or a fraction of the run (< 1)
    max_steps: int | None = None
    epochs: float | None = None


# A model trained from scratch (tiny) needs a large step size and a short warm-up; a pretrained LLaVA being
# fine-tuned needs the paper's LLaVA recipe (lr 2e-5, 3 % warm-up, one epoch). Measured in oe_train/README.md.
FAMILY_DEFAULTS = {
    "scratch": FamilyDefaults(lr=3e-3, warmup=10, max_steps=300),
    "finetune": FamilyDefaults(lr=2e-5, warmup=0.03, epochs=1.0),
}


def _run_model(init: str) -> str | None:
    """The --model of the run an --init path (a run directory or one of its checkpoints) belongs to, if known."""
    path = Path(init)
    for run_json in (path / "run.json", path.parent.parent / "run.json"):
        if run_json.is_file():
            try:
                return json.loads(run_json.read_text())["config"]["model"]
            except (ValueError, KeyError, TypeError):
                return None
    return None


@dataclass
class TrainConfig:
    """One training run; each field's comment is also its `oe-train --help` text (cli/options.py reads it).

    None in lr, warmup_steps and max_steps/epochs means the model family's default (FAMILY_DEFAULTS)."""

    # A shard set, or a root holding training/ (trained on) and validation/ (offline metrics at the end).
    shards: str
    out: str  # run directory (must not exist unless resuming)
    # The start model: tiny (built-in, CPU), a local model/checkpoint directory, or a hub id such as
    # llava-hf/llava-interleave-qwen-0.5b-hf (or the -7b-hf sibling).
    model: str = "tiny"
    # Training stage: grounding (stage 1: multi-image grounding) or instruct (stage 2: the shards' action samples).
    stage: str = "instruct"
    init: str | None = None  # start from this run's newest checkpoint (or this checkpoint), e.g. the stage-1 run
    # Subset mixing weights, e.g. lang=1,vos=1,vdl=0.5 (draw probability ∝ weight; 0 drops a subset).
    # Default: every subset at 1.
    subsets: str | None = None
    # Run length in optimizer steps (give this or epochs).
    max_steps: int | None = None
    # Run length in passes over the mixed training items, instead of max_steps (the paper trains 1).
    epochs: float | None = None
    batch_size: int = 8  # samples per device per micro-step
    grad_accum: int = 1  # micro-steps per optimizer step (gradient accumulation)
    # Peak learning rate (AdamW; linear warm-up, then cosine decay to 0 at max_steps).
    lr: float | None = None
    warmup_steps: int | None = None  # linear warm-up steps
    weight_decay: float = 0.0  # AdamW weight decay
    max_grad_norm: float = 1.0  # gradient clipping (global L2 norm); 0 disables it
    seed: int = 0  # same seed => same data order and, on CPU, the same losses
    resume: bool = False  # continue the run in its run directory from its newest checkpoint
    num_workers: int = 2  # DataLoader worker processes (JPEG decoding and image preprocessing happen there)
    mixed_precision: str = "no"  # mixed precision: no, bf16 or fp16 (through accelerate)
    dtype: str | None = None  # weights dtype of a pretrained model, e.g. bfloat16; default: as saved
    gradient_checkpointing: bool = False  # recompute activations to save memory (7B)
    log_every: int = 10  # optimizer steps per metrics line in RUN/metrics.jsonl
    save_every: int = 500  # optimizer steps between checkpoints (the last step is always saved)
    keep_checkpoints: int = 2  # newest checkpoints kept; older ones are deleted
    eval_items: int = 64  # validation items per subset for the offline metrics (0 = none)
    chunk: int = 5  # action-chunk length: steps predicted from each frame (see oe_train.data.SampleOptions)
    pad: str = "mask"  # chunk steps past the window end: mask (out of the loss) or repeat
    # Observation images: concat (the cameras side by side, each at the first one's height) or separate images.
    observation: str = "concat"
    # Observation cameras, comma-separated, in order (e.g. rgb_static); default: every camera of the shard set, in
    # its manifest's order (CALVIN: rgb_static,rgb_gripper). The first also shows the VDL/VGR instruction frames.
    cameras: str | None = None
    # Action bins -> token ids: least-used (the vocabulary's tail, the paper) or added (256 new tokens).
    action_tokens: str = "least-used"
    # Normalisation of the manifest's action vector onto [-1, 1] per dimension: stats (the manifest's min/max of
    # each dimension) or bounds (the range the source declares, e.g. CALVIN's [-1, 1]: as is; "unit" is its old name).
    action_range: str = "stats"
    # Stage 1 data: MGrounding-style JSON files (images resolved against image_root or the JSON's folder).
    grounding_json: list[str] = field(default_factory=list)
    image_root: str | None = None  # stage 1: the folder the grounding JSON's image paths are relative to
    # Sanity check: train on only this many items per subset (spread evenly); 0 = all. Loss should reach ~0.
    overfit: int = 0
    # VOS object images: draw (a crop from the object's pool per training example, seeded by seed and draw
    # number, as the paper) or fixed (the crop chosen at conversion).
    object_images: str = "draw"
    same_scene: bool = False  # draw VOS crops from the sample's own scene where that scene has some
    # Stage 1: also train on grounding items made from the shard set's object bank (the paper uses MGrounding only).
    bank_grounding: bool = False

    def __post_init__(self) -> None:
        check_seed(self.seed)
        if self.stage not in STAGES:
            raise ConfigError(f"unknown stage '{self.stage}'; choose {' or '.join(STAGES)}")
        if self.mixed_precision not in MIXED_PRECISION:
            raise ConfigError(f"unknown mixed precision '{self.mixed_precision}'; choose {', '.join(MIXED_PRECISION)}")
        for name in ("max_steps", "batch_size", "grad_accum", "log_every", "save_every", "keep_checkpoints"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ConfigError(f"{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.lr is not None and not self.lr > 0:
            raise ConfigError(f"learning rate must be > 0, got {self.lr}")
        if self.max_steps is not None and self.epochs is not None:
            raise ConfigError("give --max-steps or --epochs, not both")
        if self.epochs is not None and not 0 < self.epochs < float("inf"):
            raise ConfigError(f"epochs must be a finite number > 0, got {self.epochs}")
        if self.object_images not in OBJECT_IMAGES:
            raise ConfigError(f"unknown object images '{self.object_images}'; choose draw or fixed")
        if (self.warmup_steps or 0) < 0 or self.num_workers < 0 or self.eval_items < 0 or self.overfit < 0:
            raise ConfigError("warmup-steps, num-workers, eval-items and overfit must be >= 0")
        if self.action_range == "unit":  # the name of bounds when every source was CALVIN ([-1, 1])
            self.action_range = "bounds"
        if self.action_range not in ACTION_RANGES:
            raise ConfigError(f"unknown action range '{self.action_range}'; choose stats or bounds")

    @property
    def family(self) -> str:
        """scratch (the built-in tiny model, or --init from a run of it) or finetune (a pretrained model, or --init
        from a run of one)."""
        start = self.model if self.init is None else _run_model(self.init)
        return "scratch" if start == "tiny" else "finetune"

    def resolved(self, items: int, per_step: int) -> "TrainConfig":
        """This config with lr, warm-up and max_steps filled in (family defaults; epochs -> steps over `items`)."""
        d = FAMILY_DEFAULTS[self.family]
        steps, epochs = self.max_steps, self.epochs
        if steps is None and epochs is None:
            steps, epochs = d.max_steps, d.epochs
        if steps is None:
            steps = max(1, math.ceil(epochs * items / per_step))
        warmup = self.warmup_steps
        if warmup is None:
            warmup = int(d.warmup) if d.warmup >= 1 else round(d.warmup * steps)
        # The steps are what a resumed run compares; the epochs they came from are recorded in run.json's defaults.
        return replace(self, lr=self.lr if self.lr is not None else d.lr, warmup_steps=warmup, max_steps=steps,
                       epochs=None)

    def defaults_used(self) -> dict:
        """The family and which of lr / warm-up / run length come from its defaults (recorded in run.json)."""
        d = FAMILY_DEFAULTS[self.family]
        return {"family": self.family, "epochs": self.epochs if self.max_steps is None else None,
                "from_family": [k for k in ("lr", "warmup_steps") if getattr(self, k) is None]
                + (["max_steps"] if self.max_steps is None and self.epochs is None else []),
                "family_defaults": asdict(d)}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})

    def differences(self, other: "TrainConfig") -> list[str]:
        """Fields that differ from `other`, ignoring those a resumed run may change."""
        a, b = self.to_dict(), other.to_dict()
        return [k for k in a if k not in RESUMABLE and a[k] != b[k]]
