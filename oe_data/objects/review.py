"""Review the object bank of a shard set: a contact sheet per object, and marking crops rejected (atomically)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import pyarrow as pa
import pyarrow.compute as pc
from PIL import Image, ImageDraw

from oe_data import images, layout
from oe_data.errors import ConfigError, ShardError
from oe_data.objects.bank import STATUSES, Crop, read_objects
from oe_data.schema import crop_from_row
from oe_data.render.sheet import font, save_png
from oe_data.shards.files import write_json, write_table
from oe_data.shards.manifest import load_manifest

STATUS_COLOURS = {"ok": (46, 160, 67), "flagged": (230, 140, 0), "rejected": (210, 40, 40)}
BACKGROUND = (250, 250, 250)
INK = (20, 20, 20)


def _object_entries(root: Path) -> tuple[dict, list[dict]]:
    manifest = load_manifest(root)
    entries = manifest["shards"].get("objects", [])
    if not entries:
        raise ShardError("has no object bank (convert with the vos subset)", root)
    return manifest, entries


def read_crops(root: str | Path) -> list[Crop]:
    """Every crop of a shard set's object bank, in stored order."""
    root = Path(root)
    _, entries = _object_entries(root)
    return [crop_from_row(r) for e in entries for r in read_objects(root / e["path"]).to_pylist()]


# -- contact sheet ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SheetLayout:
    columns: int = 8
    tile: int = 136  # crop area per tile (px); crops are scaled up to fit, keeping their aspect
    label: int = 34  # room for the crop id and the scene/score line under each tile
    gap: int = 10
    header: int = 30
    font_size: int = 12


def _tile(crop: Crop, lay: SheetLayout) -> Image.Image:
    rgb = images.decode(crop.image)
    h, w = rgb.shape[:2]
    scale = (lay.tile - 8) / max(h, w)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    # Nearest neighbour shows the crop's real pixels (they are small: 20-80 px in CALVIN).
    thumb = Image.fromarray(rgb).resize(size, Image.NEAREST)
    tile = Image.new("RGB", (lay.tile, lay.tile + lay.label), BACKGROUND)
    draw = ImageDraw.Draw(tile)
    draw.rectangle([0, 0, lay.tile - 1, lay.tile - 1], outline=STATUS_COLOURS.get(crop.status, INK), width=4)
    tile.paste(thumb, ((lay.tile - size[0]) // 2, (lay.tile - size[1]) // 2))
    face = font(lay.font_size - 1)
    draw.text((2, lay.tile + 2), crop.crop_id, fill=INK, font=face)
    scene = crop.scene.replace("calvin_scene_", "scene ")
    draw.text((2, lay.tile + 2 + lay.font_size + 2), f"{scene} · {crop.score:.2f} · {crop.status}",
              fill=STATUS_COLOURS.get(crop.status, INK), font=face)
    return tile


def render_sheet(crops: Sequence[Crop], lay: SheetLayout = SheetLayout()) -> Image.Image:
    """One section per object (in stored order): a header with counts, then its crops in rows."""
    groups: dict[str, list[Crop]] = {}
    for crop in crops:
        groups.setdefault(crop.object, []).append(crop)
    cell_w, cell_h = lay.tile + lay.gap, lay.tile + lay.label + lay.gap
    width = lay.gap + lay.columns * cell_w
    heights = [lay.header + max(1, -(-len(g) // lay.columns)) * cell_h for g in groups.values()]
    sheet = Image.new("RGB", (width, lay.gap + sum(heights) if heights else 60), BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    if not groups:
        draw.text((lay.gap, lay.gap), "the object bank is empty", fill=INK, font=font(lay.font_size + 2))
        return sheet
    y = lay.gap
    for (obj, group), h in zip(groups.items(), heights):
        counts = Counter(c.status for c in group)
        summary = ", ".join(f"{counts[s]} {s}" for s in STATUSES if counts[s])
        draw.text((lay.gap, y + 4), f"{obj}  ({len(group)} crops: {summary})", fill=INK, font=font(lay.font_size + 4))
        for n, crop in enumerate(group):
            r, c = divmod(n, lay.columns)
            sheet.paste(_tile(crop, lay), (lay.gap + c * cell_w, y + lay.header + r * cell_h))
        y += h
    return sheet


def contact_sheet(root: str | Path, out: str | Path, objects: Iterable[str] | None = None,
                  statuses: Iterable[str] = STATUSES, lay: SheetLayout = SheetLayout()) -> dict[str, dict[str, int]]:
    """Write a PNG contact sheet of a shard set's crops (border colour = status); returns counts per object."""
    wanted_status = set(statuses)
    unknown = wanted_status - set(STATUSES)
    if unknown:
        raise ConfigError(f"unknown status {', '.join(sorted(unknown))}; choose from {', '.join(STATUSES)}")
    crops = [c for c in read_crops(root) if c.status in wanted_status]
    if objects is not None:
        wanted = set(objects)
        crops = [c for c in crops if c.object in wanted]
    save_png(render_sheet(crops, lay), out)
    summary: dict[str, Counter] = {}
    for c in crops:
        summary.setdefault(c.object, Counter())[c.status] += 1
    return {obj: dict(n) for obj, n in summary.items()}


# -- rejecting --------------------------------------------------------------------------------------


def reject(root: str | Path, crop_ids: Sequence[str]) -> list[str]:
    """Mark crops rejected (objects part, then manifest entry, each written atomically); returns the newly rejected ids."""
    # Idempotent: running it again rewrites the same bytes and repairs an entry left stale by an interrupted run.
    root = Path(root)
    manifest, entries = _object_entries(root)
    if not crop_ids:
        raise ConfigError("no crop ids given")
    wanted = list(dict.fromkeys(crop_ids))
    tables = {e["path"]: read_objects(root / e["path"]) for e in entries}
    known = {cid for t in tables.values() for cid in t.column("crop_id").to_pylist()}
    unknown = [cid for cid in wanted if cid not in known]
    if unknown:
        more = f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""
        raise ConfigError(f"unknown crop id '{unknown[0]}'{more}", root / entries[0]["path"])
    newly: list[str] = []
    ids = pa.array(wanted, pa.string())
    for entry in entries:
        table = tables[entry["path"]]
        hit = pc.is_in(table.column("crop_id"), value_set=ids)
        if not pc.any(hit).as_py():
            continue
        status = table.column("status")
        newly += [cid for cid, h, s in zip(table.column("crop_id").to_pylist(), hit.to_pylist(), status.to_pylist())
                  if h and s != "rejected"]
        new_status = pc.if_else(hit, pa.scalar("rejected"), status)
        table = table.set_column(table.schema.get_field_index("status"), table.schema.field("status"), new_status)
        entry.update(write_table(root / entry["path"], table))
    write_json(root / layout.MANIFEST, manifest)
    return newly


def status_counts(root: str | Path) -> dict[str, int]:
    counts = Counter(c.status for c in read_crops(root))
    return {s: counts[s] for s in STATUSES}
