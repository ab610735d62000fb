"""What gets rolled out: a suite's sequences or a CALVIN split's annotated windows, chosen by subset, range and limit.

A suite's instruction images are decoded; a split's windows carry their recorded actions (for the replay policy).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from oe_bench.evaluate.rollout import SequenceSpec, SubtaskSpec
from oe_data import images
from oe_data.errors import ConfigError


@dataclass(frozen=True)
class Selection:
    subsets: tuple[str, ...] | None = None  # None = every subset of the suite, in its order
    start: int | None = None  # sequence ids in [start, stop) (python slice semantics on the ids)
    stop: int | None = None
    limit: int | None = None  # at most this many sequences per subset (after the range)

    def keep(self, sequence_id: int) -> bool:
        return (self.start is None or sequence_id >= self.start) and (self.stop is None or sequence_id < self.stop)


def parse_range(text: str | None) -> tuple[int | None, int | None]:
    """`0:50`, `10:`, `:50` or a single id `7` -> (start, stop)."""
    if not text:
        return None, None
    try:
        if ":" not in text:
            i = int(text)
            return i, i + 1
        a, b = text.split(":", 1)
        return (int(a) if a.strip() else None), (int(b) if b.strip() else None)
    except ValueError:
        raise ConfigError(f"--sequences '{text}' is not START:STOP (e.g. 0:50)") from None


@dataclass
class Inputs:
    """The selected sequences, the subset order, what the report says about the source, and the env's dataset."""

    sequences: list[SequenceSpec]
    subsets: list[str]
    meta: dict
    dataset: str | None  # where the env's merged_config.yaml lives, when the source says


def is_calvin_split(path: Path) -> bool:
    return (path / "ep_start_end_ids.npy").is_file() or (path / "validation" / "ep_start_end_ids.npy").is_file()


def load_inputs(path: str | Path, selection: Selection = Selection(), replay_key: str = "actions") -> Inputs:
    """A suite folder, or (for --policy replay) a CALVIN split / dataset root."""
    path = Path(path)
    if not path.exists():
        raise ConfigError("does not exist", path)
    if is_calvin_split(path) and not (path / "manifest.json").is_file():
        return replay_inputs(path, selection, replay_key)
    return suite_inputs(path, selection)


def suite_inputs(path: Path, selection: Selection) -> Inputs:
    from oe_bench.suite import open_suite

    suite = open_suite(path)  # SuiteError (one line) for a missing manifest or an unknown format version
    subsets = list(selection.subsets or suite.subsets)
    unknown = [t for t in subsets if t not in suite.subsets]
    if unknown:
        raise ConfigError(f"suite has no subset {', '.join(unknown)} (it has {', '.join(suite.subsets)})", path)
    specs = []
    for subset in subsets:
        chosen = [s for s in suite.sequences(subset) if selection.keep(s.sequence_id)]
        specs += [suite_spec(s, path) for s in chosen[: selection.limit]]
    m = suite.manifest
    fingerprint = hashlib.sha256(json.dumps(sorted(f["sha256"] for f in m["files"])).encode()).hexdigest()
    meta = {"kind": m.get("kind"), "path": str(path.resolve()), "format_version": m.get("format_version"),
            "level": m.get("level"), "seed": m.get("seed"), "fingerprint": fingerprint}
    source = m.get("source") or {}
    return Inputs(specs, subsets, meta, source.get("path"))


def suite_spec(seq, where: Path) -> SequenceSpec:
    """A suite sequence with every instruction image decoded to (H, W, 3) uint8."""
    subtasks = []
    for i, sub in enumerate(seq.subtasks):
        parts = []
        for seg in sub.instruction:
            if seg.text is not None:
                parts.append(seg.text)
            elif seg.image is not None:
                try:
                    parts.append(images.decode(seg.image))
                except ValueError:
                    raise ConfigError(f"{seq.subset} sequence {seq.sequence_id} subtask {i}: instruction image is not "
                                      "decodable", where) from None
            else:
                raise ConfigError(f"{seq.subset} sequence {seq.sequence_id} subtask {i}: instruction references a "
                                  "dataset frame; suites must inline their images", where)
        subtasks.append(SubtaskSpec(sub.task, tuple(parts), fallback=fallback_of(sub.provenance)))
    return SequenceSpec(int(seq.sequence_id), seq.subset, np.asarray(seq.robot_obs, np.float64),
                        np.asarray(seq.scene_obs, np.float64), tuple(subtasks))


def fallback_of(provenance: dict) -> str | None:
    """The fallback a suite subtask's provenance records (oe_bench.build): its own, else its objects' (VOS)."""
    if provenance.get("fallback"):
        return str(provenance["fallback"])
    kinds = sorted({f"object {o['fallback']}" for o in provenance.get("objects", []) if o.get("fallback")})
    return ", ".join(kinds) or None


def replay_inputs(path: Path, selection: Selection, key: str = "actions") -> Inputs:
    """Each annotated window of a CALVIN split as a one-subtask `lang` sequence: reset to its first frame, with the
    recorded `key` from its start to its episode's end (replays run past the window, as the recipe advises)."""
    from oe_data.sources.calvin import CalvinSplit

    split_dir = path if (path / "ep_start_end_ids.npy").is_file() else path / "validation"
    split = CalvinSplit(split_dir)
    if selection.subsets and tuple(selection.subsets) != ("lang",):
        raise ConfigError("a CALVIN split replays as subset lang only", path)
    # Windows overlap and every replay runs to its episode's end: decompress each frame's actions once.
    action = lru_cache(maxsize=None)(lambda t: split.read(t, (key,))[key])
    specs = []
    for w in split.windows:
        if not selection.keep(w.index):
            continue
        if selection.limit is not None and len(specs) >= selection.limit:
            break
        first = split.read(w.start, ("robot_obs", "scene_obs"))
        episode = split.episode_of(w.start)
        demo = np.stack([action(t) for t in range(w.start, episode.end + 1)])
        specs.append(SequenceSpec(w.index, "lang", first["robot_obs"], first["scene_obs"],
                                  (SubtaskSpec(w.task, (w.text,), demo),)))
    meta = {"kind": "calvin-split", "path": str(split_dir.resolve()), "fingerprint": split.fingerprint,
            "replay": key}
    return Inputs(specs, ["lang"], meta, str(split_dir))

