"""Stage-1 data: multi-image grounding, from MGrounding-style JSON or generated from the shard set's object bank."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oe_data.errors import ConfigError
from oe_train.data import LazyShardSet
from oe_train.prompt import Example, Part, Turn
from oe_train.spec import dataset_spec

IMAGE = "<image>"  # MGrounding's placeholder, one per entry of "images", in order
GRID = 1000  # boxes are written on a 0..1000 grid relative to the image size (Qwen2-VL / MGrounding)


def box_text(box: tuple[float, float, float, float], width: int, height: int) -> str:
    """Pixel box (x0, y0, x1, y1) -> `<|box_start|>(x0,y0),(x1,y1)<|box_end|>` on the 0..1000 grid."""
    x0, y0, x1, y1 = box
    g = [int(np.clip(round(v / s * GRID), 0, GRID)) for v, s in ((x0, width), (y0, height), (x1, width), (y1, height))]
    return f"<|box_start|>({g[0]},{g[1]}),({g[2]},{g[3]})<|box_end|>"


def read_image(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def image_problem(path: Path) -> str | None:
    """None when the image file exists and decodes completely; else "missing" or "corrupted"."""
    from PIL import Image

    if not path.is_file():
        return "missing"
    try:
        with Image.open(path) as im:
            im.load()  # decodes every pixel: a truncated file fails here, not in a DataLoader worker
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError):
        return "corrupted"
    return None


@dataclass(frozen=True)
class GroundingRecord:
    """One MGrounding entry: images and an alternating human/gpt conversation."""

    id: str
    images: tuple[Path, ...]
    turns: tuple[tuple[str, str], ...]  # (human text with <image> placeholders, gpt answer)


class MGroundingExamples:
    """Reader for MGrounding-630k style JSON: a list of {id, images, conversations: [{from, value}], type}.

    Image paths are resolved against `image_root` (default: the JSON file's folder). Entries with a missing or
    corrupted image (each is decoded once, on open) are skipped and counted, as the paper skipped corrupted
    files; malformed entries fail.
    """

    def __init__(self, path: str | Path, image_root: str | Path | None = None):
        self.path = Path(path)
        if not self.path.is_file():
            raise ConfigError("grounding JSON does not exist", self.path)
        try:
            entries = json.loads(self.path.read_text())
        except ValueError as exc:
            raise ConfigError(f"is not valid JSON ({exc})", self.path) from None
        if not isinstance(entries, list):
            raise ConfigError("expected a JSON list of entries", self.path)
        root = Path(image_root) if image_root is not None else self.path.parent
        self.records: list[GroundingRecord] = []
        self.skipped: dict[str, str] = {}  # entry id -> missing | corrupted
        problems: dict[Path, str | None] = {}
        for i, entry in enumerate(entries):
            record = self._parse(entry, i, root)
            found = [problems.setdefault(p, image_problem(p)) for p in record.images]
            bad = next((f for f in found if f is not None), None)
            if bad is None:
                self.records.append(record)
            else:
                self.skipped[record.id] = bad

    def skipped_summary(self) -> str:
        """e.g. "3 entries (2 with missing images, 1 with corrupted images)"."""
        kinds = Counter(self.skipped.values())
        detail = ", ".join(f"{n} with {kind} images" for kind, n in sorted(kinds.items()))
        return f"{len(self.skipped)} entries ({detail})"

    def _parse(self, entry: object, i: int, root: Path) -> GroundingRecord:
        if not isinstance(entry, dict) or not isinstance(entry.get("conversations"), list):
            raise ConfigError("entry has no 'conversations' list", self.path, i)
        images = entry.get("images") or ([entry["image"]] if entry.get("image") else [])
        if not isinstance(images, list) or not all(isinstance(p, str) for p in images):
            raise ConfigError("'images' is not a list of paths", self.path, i)
        conv = entry["conversations"]
        if len(conv) < 2 or len(conv) % 2:
            raise ConfigError(f"conversation has {len(conv)} messages; expected human/gpt pairs", self.path, i)
        turns = []
        for k in range(0, len(conv), 2):
            human, gpt = conv[k], conv[k + 1]
            if not (isinstance(human, dict) and isinstance(gpt, dict) and "value" in human and "value" in gpt
                    and human.get("from") == "human" and gpt.get("from") == "gpt"):
                raise ConfigError(f"messages {k}, {k + 1} are not a human/gpt pair with values", self.path, i)
            turns.append((str(human["value"]), str(gpt["value"])))
        n_placeholders = sum(h.count(IMAGE) for h, _ in turns)
        if n_placeholders != len(images):
            raise ConfigError(f"{n_placeholders} {IMAGE} placeholders for {len(images)} images", self.path, i)
        return GroundingRecord(str(entry.get("id", i)), tuple(root / p for p in images), tuple(turns))

    def __len__(self) -> int:
        return len(self.records)

    def example(self, i: int, draw: int | None = None) -> Example:
        record = self.records[i]
        pending = iter(record.images)
        turns = []
        for human, gpt in record.turns:
            parts: list[Part] = []
            for n, text in enumerate(human.split(IMAGE)):
                if n:
                    parts.append(read_image(next(pending)))
                if text:
                    parts.append(text)
            turns.append(Turn(parts, target_text=gpt))
        return Example(turns, {"subset": "mgrounding", "sample_id": record.id})


class BankGroundingExamples(LazyShardSet):
    """`find <crop> in <frame>` -> the object's box, made from the object bank (`objects/` of a shard set).

    The query crop and the target frame are two crops of the same object (often from different frames), so
    the model must find the object again rather than copy a position. Rejected crops are left out.
    """

    PROMPT = ("find ", " in ")

    def __init__(self, shard_path: str | Path, seed: int = 0):
        self.path = Path(shard_path)
        self.seed = seed
        # The bank's boxes are in the first camera's pixels (CALVIN: rgb_static); the objects table names no camera.
        self.camera = dataset_spec(self.ds.manifest, self.path).cameras[0]
        table = self.ds.objects
        if table is None or table.num_rows == 0:
            self.rows: list[dict] = []
        else:
            rows = table.select(["crop_id", "object", "frame_index", "box", "image", "status"]).to_pylist()
            # A crop can serve as a target only if its frame was stored (the bank may sample other frames).
            self.rows = [r for r in rows if r["status"] != "rejected" and self.ds.has_frame(r["frame_index"])]
        self._by_object: dict[str, list[int]] = {}
        for n, r in enumerate(self.rows):
            self._by_object.setdefault(r["object"], []).append(n)

    def __len__(self) -> int:
        return len(self.rows)

    def example(self, i: int, draw: int | None = None) -> Example:
        query = self.rows[i]
        peers = self._by_object[query["object"]]
        target = self.rows[peers[int(np.random.default_rng([self.seed, i]).integers(len(peers)))]]
        frame = self.ds.decode_image(self.ds.frame_row(target["frame_index"], (self.camera,))[self.camera])
        crop = self.ds.decode_image(query["image"])
        answer = box_text(tuple(target["box"]), frame.shape[1], frame.shape[0])
        prompt: list[Part] = [self.PROMPT[0], crop, self.PROMPT[1], frame]
        return Example([Turn(prompt, target_text=answer)],
                       {"subset": "bank", "sample_id": f"{query['crop_id']}->{target['crop_id']}", "task": query["object"]})
