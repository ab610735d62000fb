"""The one object pool: images of each object, drawn with the caller's generator (conversion VOS, suite VOS, training).

Its images are the crops of a shard set's bank, a suite's crops, renders or user images.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pyarrow as pa

from oe_data.subsets.phrases import Vocabulary, load_vocabulary

USABLE = ("ok", "flagged")  # draw order of statuses; "rejected" items are never drawn


class PoolItem(Protocol):
    """What the pool needs of an item: its object, its scene (None: not from a scene) and its review status."""

    object: str
    scene: str | None
    status: str
    image: Any  # PNG bytes (a bank crop) or an (H, W, 3) uint8 array (a suite image)
    provenance: dict


class ObjectPool:
    """Usable images per object: status ok first; flagged ones only where an object has no ok one; never rejected.

    An object's pool is its images from every scene, in the order given (the paper); `scene` asks for that
    scene's images first.
    """

    def __init__(self, items: Iterable[PoolItem], vocabulary: Vocabulary | None = None):
        self.crops = tuple(items)
        self._vocabulary = vocabulary
        self._by: dict[tuple[str, str], dict[str | None, list]] = defaultdict(lambda: defaultdict(list))
        self._every: dict[tuple[str, str], list] = defaultdict(list)
        for item in self.crops:
            if item.status in USABLE:
                self._by[(item.object, item.status)][item.scene].append(item)
                self._every[(item.object, item.status)].append(item)
        self._by_image: dict[bytes, Any] | None = None

    @classmethod
    def from_table(cls, table: pa.Table, vocabulary: Vocabulary | None = None) -> "ObjectPool":
        """The pool of an objects/ table (oe_data.schema.OBJECTS)."""
        from oe_data.schema import crop_from_row

        return cls((crop_from_row(r) for r in table.to_pylist()), vocabulary)

    @classmethod
    def from_shards(cls, root: str | Path, vocabulary: Vocabulary | None = None) -> "ObjectPool":
        """The bank of a finished shard set (after any review) as a pool."""
        from oe_data.schema import OBJECTS
        from oe_data.shards.reader import ShardSet

        table = ShardSet(root).objects
        return cls.from_table(table if table is not None else OBJECTS.empty_table(), vocabulary)

    @property
    def vocabulary(self) -> Vocabulary:
        """The phrases VOS matches (the built-in vocabulary unless the pool was given one)."""
        if self._vocabulary is None:
            self._vocabulary = load_vocabulary()
        return self._vocabulary

    @property
    def objects(self) -> list[str]:
        """Objects with at least one usable image."""
        return sorted({obj for obj, _ in self._every})

    def pool(self, obj: str, scene: str | None = None) -> list:
        """Images to draw `obj` from: same-scene ok, any ok, same-scene flagged, any flagged (first non-empty)."""
        for status in USABLE:
            scenes = self._by.get((obj, status), {})
            if scene is not None and scenes.get(scene):
                return scenes[scene]
            if self._every.get((obj, status)):
                return self._every[(obj, status)]
        return []

    def items(self, obj: str) -> list:
        """Every usable image of `obj`, in the pool's order."""
        return list(self.pool(obj))

    def has(self, obj: str) -> bool:
        return bool(self.pool(obj))

    def draw(self, obj: str, rng: np.random.Generator, scene: str | None = None):
        """One image of `obj` drawn with `rng` (from `scene` when it has one); LookupError when there is none."""
        pool = self.pool(obj, scene)
        if not pool:
            raise LookupError(f"the object pool has no usable image of '{obj}'")
        return pool[int(rng.integers(len(pool)))]

    def crop_of(self, image: bytes):
        """The item whose PNG is `image` (any status), or None when the image is none of this pool's."""
        if self._by_image is None:
            self._by_image = {c.image: c for c in self.crops if isinstance(c.image, bytes)}
        return self._by_image.get(image)

    def merged(self, other: "ObjectPool", objects: Iterable[str]) -> "ObjectPool":
        """This pool plus `other`'s images of `objects` (after this pool's)."""
        return ObjectPool([*self.crops, *(i for o in objects for i in other.items(o))], self._vocabulary)

    def summary(self) -> dict:
        """Per object: how many usable images and where they came from (for a suite's manifest)."""
        out = {}
        for obj in self.objects:
            items = self.items(obj)
            out[obj] = {"source": "+".join(sorted({i.provenance["source"] for i in items})), "count": len(items),
                        "scenes": sorted({i.provenance.get("scene") for i in items if i.provenance.get("scene")}),
                        "items": [i.provenance for i in items]}
        return out
