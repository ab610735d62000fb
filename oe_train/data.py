"""Training examples from a shard set: each (sample, t) gives the observation at t, the instruction, the 5-step chunk."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from oe_data.errors import ConfigError
from oe_data.pairs import parse_pairs
from oe_train.action_tokenizer import ActionTokenizer
from oe_train.prompt import Example, Part, Turn, instruction_prompt
from oe_train.spec import CALVIN_CAMERAS, DatasetSpec, dataset_spec


@dataclass(frozen=True)
class SampleOptions:
    """How a (sample, t) pair becomes an example."""

    # Steps in the action chunk predicted from frame t (the paper: 5).
    chunk: int = 5
    # Steps past the window end: "mask" repeats the last in-window action and keeps those tokens out of the
    # loss (the model still sees a full-length chunk); "repeat" repeats it and trains on it.
    pad: str = "mask"
    # Observation: "concat" = the cameras' views side by side in one image (each resized to the first one's
    # height; the paper's choice for CALVIN's static + gripper views, saves tokens), "separate" = one image each.
    observation: str = "concat"
    # The cameras an observation shows, in order; the first also shows the instruction frames (VDL demo, VGR goal).
    # None: every camera of the shard set (a policy from a checkpoint without them: CALVIN's static + gripper).
    cameras: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.cameras is not None:
            object.__setattr__(self, "cameras", tuple(self.cameras))  # a list when read back from JSON
            if not self.cameras:
                raise ConfigError("an observation needs at least one camera")
        if self.chunk < 1:
            raise ConfigError(f"action chunk must be at least 1 step, got {self.chunk}")
        if self.pad not in ("mask", "repeat"):
            raise ConfigError(f"unknown chunk padding '{self.pad}'; choose mask or repeat")
        if self.observation not in ("concat", "separate"):
            raise ConfigError(f"unknown observation layout '{self.observation}'; choose concat or separate")


    @property
    def observation_cameras(self) -> tuple[str, ...]:
        """The cameras, or CALVIN's pair where none are recorded (a checkpoint from before shard-set format 3)."""
        return self.cameras if self.cameras is not None else CALVIN_CAMERAS

    def for_dataset(self, spec: DatasetSpec) -> "SampleOptions":
        """These options with the cameras filled in from the shard set (every one) and checked against it."""
        cameras = spec.cameras if self.cameras is None else self.cameras
        missing = [c for c in cameras if c not in spec.cameras]
        if missing:
            raise ConfigError(f"camera '{missing[0]}' is not in the shard set (it has {', '.join(spec.cameras)})")
        return replace(self, cameras=cameras)


def observation_images(views: Sequence[np.ndarray], layout: str = "concat") -> list[np.ndarray]:
    """The observation as the model sees it: one image of the views side by side (each resized to the first's
    height), or the views as they are."""
    if layout == "separate" or len(views) == 1:
        return list(views)
    h = views[0].shape[0]
    resized = [views[0]]
    for view in views[1:]:
        w = round(view.shape[1] * h / view.shape[0])
        resized.append(cv2.resize(view, (w, h), interpolation=cv2.INTER_LINEAR))
    return [np.ascontiguousarray(np.concatenate(resized, axis=1))]


def chunk_targets(actions: np.ndarray, chunk: int, pad: str) -> tuple[np.ndarray, np.ndarray]:
    """(n <= chunk, dim) in-window actions -> (chunk, dim) padded with the last one, and which steps are real."""
    n = len(actions)
    padded = np.concatenate([actions, np.repeat(actions[-1:], chunk - n, axis=0)]) if n < chunk else actions[:chunk]
    real = np.arange(chunk) < n
    return padded, (real if pad == "mask" else np.ones(chunk, bool))


class LazyShardSet:
    """Holds a shard set's path; the memory-mapped set is opened on first use in each process (maps do not pickle)."""

    path: Path
    _ds = None
    _bank = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_ds": None, "_bank": None}  # each DataLoader worker reopens

    @property
    def ds(self):
        if self._ds is None:
            import oe_data.shards

            self._ds = oe_data.shards.open(self.path)
        return self._ds


class ShardExamples(LazyShardSet):
    """Random access to every (sample, t) of the chosen subsets of one shard set.

    The shard set is opened lazily in each process (DataLoader workers each map the Arrow files themselves).
    Every image of an example is decoded once; vectors are read without touching the images.
    """

    def __init__(self, path: str | Path, subsets: list[str] | None, action_tokenizer: ActionTokenizer,
                 options: SampleOptions = SampleOptions(), draws: ObjectDraws | None = None):
        self.path = Path(path)
        self.spec = dataset_spec(self.ds.manifest, self.path)
        try:
            self.options = options.for_dataset(self.spec)
        except ConfigError as exc:
            raise ConfigError(exc.problem, self.path) from None
        self.action_tokenizer = action_tokenizer
        if (action_tokenizer.action, action_tokenizer.dim) != (self.spec.action, self.spec.action_dim):
            raise ConfigError(f"the actions are '{self.spec.action}' ({self.spec.action_dim} dims) here, the action "
                              f"tokenizer's '{action_tokenizer.action}' ({action_tokenizer.dim} dims)", self.path)
        self.draws = draws
        present = self.ds.subsets
        self.subsets = list(present if subsets is None else subsets)
        for s in self.subsets:
            if s not in present:
                raise ConfigError(f"subset '{s}' is not in the shard set (it has {', '.join(present)})", self.path)
        self.fingerprint = self.ds.fingerprint
        self._starts: dict[str, np.ndarray] = {}
        self._ends: dict[str, np.ndarray] = {}
        self._offsets: dict[str, np.ndarray] = {}  # cumulative item counts per sample
        for s in self.subsets:
            table = self.ds.samples(s)
            start = table.column("start_frame").to_numpy().astype(np.int64)
            end = table.column("end_frame").to_numpy().astype(np.int64)
            self._starts[s], self._ends[s] = start, end
            self._offsets[s] = np.concatenate([[0], np.cumsum(end - start + 1)])

    # -- indexing -------------------------------------------------------------------------------

    def count(self, subset: str) -> int:
        """Number of (sample, t) items of one subset."""
        return int(self._offsets[subset][-1])

    def counts(self) -> dict[str, int]:
        return {s: self.count(s) for s in self.subsets}

    def locate(self, subset: str, item: int) -> tuple[int, int]:
        """Item number within a subset -> (sample row, frame t)."""
        offsets = self._offsets[subset]
        row = int(np.searchsorted(offsets, item, side="right")) - 1
        return row, int(self._starts[subset][row] + item - offsets[row])

    # -- building -------------------------------------------------------------------------------

    def example(self, subset: str, item: int, draw: int | None = None) -> Example:
        """Item `item` of a subset; `draw` (the run's draw number) picks its object crops when draws are on."""
        row, t = self.locate(subset, item)
        return self.example_at(subset, row, t, draw)

    @property
    def bank(self):
        """The shard set's object bank (read once per process), or None when it has none."""
        if self._bank is None and self.ds.objects is not None:
            from oe_data.objects.pool import ObjectPool

            self._bank = ObjectPool.from_table(self.ds.objects)
        return self._bank

    def example_at(self, subset: str, row: int, t: int, draw: int | None = None) -> Example:
        ds, opt = self.ds, self.options
        sample = ds.sample(subset, row)
        cameras = opt.cameras
        obs_row = ds.frame_row(t, cameras)
        views = [ds.decode_image(obs_row[c]) for c in cameras]
        firsts = {t: views[0]}  # the first camera's view of each frame the example shows

        def first(frame: int) -> np.ndarray:
            if frame not in firsts:
                firsts[frame] = ds.decode_image(ds.frame_row(frame, cameras[:1])[cameras[0]])
            return firsts[frame]

        observation = observation_images(views, opt.observation)
        redraw = self.draws is not None and draw is not None and self.bank is not None
        instruction: list[Part] = []
        crops: list[str] = []  # crop ids of the object images this example shows
        for k, seg in enumerate(sample.instruction):
            if seg.text is not None:
                instruction.append(seg.text)
            elif seg.image is not None:
                crop = self.bank.crop_of(seg.image) if self.bank is not None else None
                if redraw and crop is not None:
                    obj = crop.object
                    scene = ds.frame_row(t, ("scene",))["scene"] if self.draws.same_scene else None
                    crop = self.draws.draw(self.bank, obj, draw, k, scene)
                    if crop is None:  # every crop of the object was rejected: its plain name instead
                        instruction.append(obj.replace("_", " "))
                        continue
                instruction.append(ds.decode_image(crop.image if crop is not None else seg.image))
                if crop is not None:
                    crops.append(crop.crop_id)
            else:
                instruction.append(first(int(seg.frame)))
        last = min(t + opt.chunk - 1, sample.end_frame)
        actions, keep = chunk_targets(ds.vectors(self.action_tokenizer.action, t, last), opt.chunk, opt.pad)
        ids = self.action_tokenizer.encode(actions)
        mask = np.repeat(keep[:, None], ids.shape[1], axis=1)
        turn = Turn(instruction_prompt(observation, instruction), target_ids=ids.reshape(-1), target_mask=mask.reshape(-1))
        meta = {"subset": subset, "task": sample.task, "sample_id": sample.sample_id, "t": t,
                "actions": actions, "action_mask": keep, "crops": crops}
        return Example([turn], meta)


@dataclass(frozen=True)
class ObjectDraws:
    """Training-time VOS images: each object mention shows a crop drawn from that object's pool (never a rejected
    one), seeded by the run seed, the draw number and the mention's position, so a resumed run draws the same."""

    seed: int = 0
    same_scene: bool = False  # prefer crops from the sample's own scene

    def draw(self, bank, obj: str, draw: int, position: int, scene: str | None):
        """A crop of `obj`, or None when the object has no usable crop left."""
        if not bank.has(obj):
            return None
        rng = np.random.default_rng([self.seed, draw, position])
        return bank.draw(obj, rng, scene)


def parse_weights(text: str | None, present: list[str]) -> dict[str, float]:
    """`lang=1,vos=0.5` -> {subset: weight}; None -> every present subset at weight 1. Zero drops a subset."""
    if text is None or not text.strip():
        return {s: 1.0 for s in present}
    weights = parse_pairs(text, "--subsets", bare="name", value="WEIGHT")
    for name, weight in weights.items():
        if name not in present:
            raise ConfigError(f"--subsets: unknown subset '{name}' (the shard set has {', '.join(present)})")
        if not weight >= 0 or weight == float("inf"):
            raise ConfigError(f"--subsets: weight of '{name}' must be a finite number >= 0, got {weight:g}")
    weights = {s: w for s, w in weights.items() if w > 0}
    if not weights:
        raise ConfigError("--subsets: every weight is zero")
    return weights
