"""A sheet of one suite sequence: the five subtasks' instructions in every subset, laid out as a person reads them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, ImageDraw

from oe_bench.sim_render import CameraMove
from oe_bench.suite import Subtask, Suite, SuiteError, SuiteSequence
from oe_data import images
from oe_data.render.sheet import font, save_png, wrap_words
from oe_data.subsets import registry

CELL_W = 330  # px per subtask column
LABEL_W = 70  # px of the subset column
PAD = 10
LINE = 20  # px per text line
FONT_PX = 15


def image_height(subset: str) -> int:
    """Px an inline image of `subset` is drawn at (Subset.sheet_image_height: small VOS crops are enlarged)."""
    return registry.get(subset).sheet_image_height if subset in registry.names() else DEFAULT_IMAGE_H


DEFAULT_IMAGE_H = 96
INK, GREY, WARN, RULE, PAPER = (20, 20, 20), (110, 110, 110), (190, 40, 30), (205, 205, 205), (255, 255, 255)


@dataclass
class _Item:
    """One placed token: a word or an image, at (x, y) inside its cell."""

    x: int
    y: int
    word: str | None = None
    image: np.ndarray | None = None


def _tokens(subtask: Subtask) -> list[str | np.ndarray]:
    out: list[str | np.ndarray] = []
    for seg in subtask.instruction:
        if seg.image is not None:
            out.append(images.decode(seg.image))
        elif seg.text is not None:
            out.extend(seg.text.split())
    return out


def _scaled(rgb: np.ndarray, height: int, max_w: int) -> np.ndarray:
    h, w = rgb.shape[:2]
    scale = min(height / h, max_w / w)
    size = (max(int(round(w * scale)), 1), max(int(round(h * scale)), 1))
    return cv2.resize(rgb, size, interpolation=cv2.INTER_CUBIC if scale > 1 else cv2.INTER_AREA)


def _flow(tokens: list[str | np.ndarray], width: int, image_h: int) -> tuple[list[_Item], int]:
    """Greedy line filling of words and images; returns the items and the height used."""
    face = font(FONT_PX)
    space = int(face.getlength(" "))
    items: list[_Item] = []
    x = y = 0
    line_h = LINE
    for token in tokens:
        if isinstance(token, str):
            w, h, image = int(face.getlength(token)), LINE, None
        else:
            image = _scaled(token, image_h, width)
            w, h = image.shape[1], image.shape[0]
        if x and x + w > width:
            x, y, line_h = 0, y + line_h + 4, LINE
        line_h = max(line_h, h)
        items.append(_Item(x, y, None if image is not None else token, image))
        x += w + space
    # Words sit at the bottom of their line, next to the images they refer to.
    return items, (y + line_h if items else 0)


def _note(subtask: Subtask, subset: str) -> str:
    p = subtask.provenance
    parts = []
    if p.get("fallback"):
        parts.append(f"fallback: {p['fallback']}")
    if subset in ("vgr", "vdl") and p.get("scene"):
        short = p["scene"].replace("calvin_scene_", "scene ")
        demo = p.get("demo")
        if demo is not None:  # a composed goal: rendered in one scene, its robot/block from a demo maybe elsewhere
            short += f" · demo {demo['scene'].replace('calvin_scene_', '')} {demo['split']}/{demo['window']}"
        elif "window" in p:
            short += f" {p['split']}/{p['window']}"
        parts.append(short)
        if p.get("view"):
            parts.append(f"view: {p['view']['kind']}")
        if "camera_move" in p:
            m = p["camera_move"]
            parts.append(f"camera: az {m['azimuth_deg']:+.1f}° el {m['elevation_deg']:+.1f}° ×{m['distance_scale']:.2f}"
                         if not CameraMove(**m).is_identity else "camera: evaluation static")
        goal = p.get("goal", {})
        if goal.get("approximate"):
            parts.append("approximate goal (dataset frame)")
        elif goal.get("placement"):
            parts.append(f"goal: {goal['placement']}")
    if subset == "oif" and p.get("font"):
        kind = "handwriting font" if p.get("handwriting_font") else "handwriting effect" if p.get("handwriting_effect") else ""
        parts.append(f"{p['font']}, {p['background']}" + (f", {kind}" if kind else ""))
    if subset == "vos":
        for o in p.get("objects", []):
            src = o.get("scene", o.get("file", "")).replace("calvin_scene_", "")
            parts.append(f"{o['object']}: " + (f"fallback {o['fallback']}" if o.get("fallback") else src))
    return " · ".join(parts)


def sequence_sheet(suite: Suite, sequence_id: int, subsets: list[str] | None = None) -> Image.Image:
    """The sheet of one sequence: a header with the initial state, one column per subtask, one row per subset."""
    subsets = subsets or [t for t in suite.subsets if sequence_id in suite.sequence_ids(t)]
    if not subsets:
        _no_sequence(suite, sequence_id)
    rows = [(t, t, suite.sequence(sequence_id, t)) for t in subsets]
    return _sheet(f"sequence {sequence_id} · {suite.level} · {suite.path.name}", rows)


def _no_sequence(suite: Suite, sequence_id: int) -> None:
    ids = suite.sequence_ids()
    raise SuiteError(f"holds no sequence {sequence_id} (it has {len(ids)}: {ids[0]}..{ids[-1]})", suite.path)


def goal_sheet(base: Suite, hard: Suite, sequence_id: int) -> Image.Image:
    """Base and hard VGR goals of the same subtasks side by side, each with the scene and camera it was rendered with."""
    rows = []
    for s in (base, hard):
        if "vgr" not in s.subsets or sequence_id not in s.sequence_ids("vgr"):
            _no_sequence(s, sequence_id)
        rows.append((f"{s.level}", "vgr", s.sequence(sequence_id, "vgr")))
    return _sheet(f"sequence {sequence_id} · VGR goals · {base.path.name} vs {hard.path.name}", rows)


def _sheet(title: str, rows: list[tuple[str, str, SuiteSequence]]) -> Image.Image:
    """Rows of (label, subset, chain) under a header with the initial state and one column per subtask."""
    first = rows[0][2]
    small, bold, face = font(12), font(FONT_PX, bold=True), font(FONT_PX)
    width = LABEL_W + len(first.subtasks) * CELL_W + PAD

    # Lay out every cell first, to know each row's height.
    laid = []
    for label, subset, seq in rows:
        cells = []
        for sub in seq.subtasks:
            items, h = _flow(_tokens(sub), CELL_W - 2 * PAD, image_height(subset))
            note = wrap_words(_note(sub, subset), CELL_W - 2 * PAD, small)
            cells.append((items, h, note))
        laid.append((label, cells, max(h + 15 * len(n) for _, h, n in cells) + 2 * PAD + 6))

    state = ", ".join(f"{k}={v}" for k, v in first.initial_state.items())
    header_h = 62
    heads = [wrap_words(f"{i + 1}. {s.task}", CELL_W - 2 * PAD, bold) + wrap_words(f'"{s.source_text}"', CELL_W - 2 * PAD, small)
             for i, s in enumerate(first.subtasks)]
    heads_h = max(len(h) for h in heads) * 17 + PAD
    height = header_h + heads_h + sum(h for _, _, h in laid) + PAD
    sheet = Image.new("RGB", (width, height), PAPER)
    draw = ImageDraw.Draw(sheet)
    draw.text((PAD, 8), title, font=font(18, bold=True), fill=INK)
    for n, line in enumerate(wrap_words(f"initial state: {state}", width - 2 * PAD, small)):
        draw.text((PAD, 34 + 15 * n), line, font=small, fill=GREY)
    y = header_h
    for i, lines in enumerate(heads):
        for n, line in enumerate(lines):
            draw.text((LABEL_W + i * CELL_W + PAD, y + 17 * n), line, font=bold if not line.startswith('"') else small,
                      fill=INK if not line.startswith('"') else GREY)
    y += heads_h
    for subset, cells, row_h in laid:
        draw.line([(PAD, y), (width - PAD, y)], fill=RULE, width=1)
        draw.text((PAD, y + PAD), subset, font=bold, fill=INK)
        for i, (items, h, note) in enumerate(cells):
            x0, y0 = LABEL_W + i * CELL_W + PAD, y + PAD
            _draw_items(sheet, draw, items, x0, y0, face)
            for n, line in enumerate(note):
                draw.text((x0, y0 + h + 6 + 15 * n), line, font=small, fill=WARN if "fallback" in line else GREY)
        y += row_h
    for i in range(1, len(first.subtasks)):
        x = LABEL_W + i * CELL_W
        draw.line([(x, header_h), (x, height - PAD)], fill=RULE, width=1)
    return sheet


def _draw_items(sheet: Image.Image, draw: ImageDraw.ImageDraw, items: list[_Item], x0: int, y0: int, face) -> None:
    # Words are drawn at the bottom of their line, so that "take the [img] and" reads along one baseline.
    lines: dict[int, int] = {}
    for it in items:
        h = it.image.shape[0] if it.image is not None else LINE
        lines[it.y] = max(lines.get(it.y, LINE), h)
    for it in items:
        base = y0 + it.y + lines[it.y]
        if it.image is not None:
            img = it.image
            sheet.paste(Image.fromarray(img), (x0 + it.x, base - img.shape[0]))
            draw.rectangle([x0 + it.x - 1, base - img.shape[0] - 1, x0 + it.x + img.shape[1], base], outline=RULE)
        else:
            draw.text((x0 + it.x, base - LINE + 1), it.word, font=face, fill=INK)


def show(suite: Suite, sequence_id: int, out: str | Path, subsets: list[str] | None = None,
         compare: Suite | None = None) -> Path:
    """Draw the sheet of `sequence_id` into `out` (PNG); with `compare`, the base-vs-hard goal sheet."""
    if compare is not None:
        return save_png(goal_sheet(suite, compare, sequence_id), out)
    return save_png(sequence_sheet(suite, sequence_id, subsets), out)
