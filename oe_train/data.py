"""Training examples from a shard set: each (sample, t) gives the observation at t, the instruction, the 5-step chunk."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from oe_data.errors import ConfigError
from oe_data.pairs import parse_pairs
from oe_train.action_tokenizer import ActionTokenizer
from oe_train.prompt import Example, Part, Turn, instruction_prompt

ACTION_KEY = "rel_actions"  # CALVIN's relative actions: already in [-1, 1], gripper ±1


@dataclass(frozen=True)
class SampleOptions:
    """How a (sample, t) pair becomes an example."""

    # Steps in the action chunk predicted from frame t (the paper: 5).
    chunk: int = 5
    # Steps past the window end: "mask" repeats the last in-window action and keeps those tokens out of the
    # loss (the model still sees a full-length chunk); "repeat" repeats it and trains on it.
    pad: str = "mask"
    # Observation: "concat" = static and gripper views side by side in one image (gripper resized to the
    # static height; the paper's choice, saves tokens), "separate" = two images.
    observation: str = "concat"

    def __post_init__(self) -> None:
        if self.chunk < 1:
            raise ConfigError(f"action chunk must be at least 1 step, got {self.chunk}")
        if self.pad not in ("mask", "repeat"):
            raise ConfigError(f"unknown chunk padding '{self.pad}'; choose mask or repeat")
        if self.observation not in ("concat", "separate"):
            raise ConfigError(f"unknown observation layout '{self.observation}'; choose concat or separate")


def observation_images(rgb_static: np.ndarray, rgb_gripper: np.ndarray, layout: str = "concat") -> list[np.ndarray]:
    """The observation as the model sees it: one side-by-side image, or the two views."""
    if layout == "separate":
        return [rgb_static, rgb_gripper]
    h = rgb_static.shape[0]
    w = round(rgb_gripper.shape[1] * h / rgb_gripper.shape[0])
    gripper = cv2.resize(rgb_gripper, (w, h), interpolation=cv2.INTER_LINEAR)
    return [np.ascontiguousarray(np.concatenate([rgb_static, gripper], axis=1))]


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
        self.options = options
        self.action_tokenizer = action_tokenizer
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
            from oe_data.objects.bank import ObjectBank

            self._bank = ObjectBank.from_table(self.ds.objects)
        return self._bank

    def example_at(self, subset: str, row: int, t: int, draw: int | None = None) -> Example:
        ds, opt = self.ds, self.options
        sample = ds.sample(subset, row)
        obs_row = ds.frame_row(t, ("rgb_static", "rgb_gripper"))
        statics = {t: ds.decode_image(obs_row["rgb_static"])}

        def static(frame: int) -> np.ndarray:
            if frame not in statics:
                statics[frame] = ds.decode_image(ds.frame_row(frame, ("rgb_static",))["rgb_static"])
            return statics[frame]

        observation = observation_images(statics[t], ds.decode_image(obs_row["rgb_gripper"]), opt.observation)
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
                instruction.append(static(int(seg.frame)))
        last = min(t + opt.chunk - 1, sample.end_frame)
        actions, keep = chunk_targets(ds.vectors(ACTION_KEY, t, last), opt.chunk, opt.pad)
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
        return bank.draw_crop(obj, rng, scene)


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
