"""Contact sheets: the samples sheet drawn with Matplotlib (Agg), one row per sample, the instruction laid out as it
reads; and what every sheet of the tools shares (the suite sheet of oe-bench show, the object-bank review sheet):
one font, word wrapping and one PNG writer that gives the same bytes for the same sheet."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from matplotlib import font_manager
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.offsetbox import AnchoredOffsetbox, HPacker, OffsetImage, PaddedBox, TextArea, VPacker
from PIL import Image, ImageFont

from oe_data.shards.files import atomic

DPI = 100
WIDTH_IN = 15.0
ROW_IN = 2.4
HEADER_IN = 0.55
# Column widths (relative): static camera, gripper camera, instruction, action plot.
COLUMNS = (1.0, 1.0, 4.6, 2.2)
# Tried from the top until the instruction fits its panel: (picture height in points, font size).
LADDER = ((110, 13), (96, 13), (80, 12), (66, 12), (54, 11), (44, 10), (36, 9), (28, 8), (22, 7))
UPSCALE = 3.0  # a picture is never drawn more than this many points per pixel (small crops stay sharp)
BREAK = "\n"  # a text segment "\n" starts a new line
ACTION_NAMES = ("x", "y", "z", "rx", "ry", "rz", "grip")
ACTION_STYLES = (("C0", "-"), ("C1", "-"), ("C2", "-"), ("C0", ":"), ("C1", ":"), ("C2", ":"), ("k", "-"))


@dataclass
class Picture:
    """An image inside an instruction, with an optional caption drawn under it (e.g. its frame index)."""

    rgb: np.ndarray
    caption: str | None = None


@dataclass
class SheetRow:
    """One sample of the sheet: first observation, instruction segments in order, rel_actions over the window."""

    title: str
    static: np.ndarray | None
    gripper: np.ndarray | None
    instruction: list[str | Picture]
    actions: np.ndarray | None = None  # (T, 7)
    first_frame: int = 0  # x axis of the action plot starts here
    note: str | None = None  # small grey line under the instruction (e.g. the source annotation)
    labels: dict = field(default_factory=dict)


def _tokens(instruction: list[str | Picture]) -> list[str | Picture]:
    """Words, line breaks and pictures in reading order (text split on whitespace so that lines can wrap)."""
    out: list[str | Picture] = []
    for seg in instruction:
        if isinstance(seg, Picture):
            out.append(seg)
            continue
        for n, line in enumerate(seg.split("\n")):
            if n:
                out.append(BREAK)
            out.extend(line.split())
    return out


def _box(token: str | Picture, height: float, size: float):
    if isinstance(token, str):
        return TextArea(token, textprops={"size": size, "color": "#111111"})
    zoom = min(height / token.rgb.shape[0], UPSCALE)
    image = PaddedBox(OffsetImage(token.rgb, zoom=zoom, interpolation="antialiased"), pad=0.6, draw_frame=True,
                      patch_attrs={"edgecolor": "#9a9a9a", "facecolor": "none", "linewidth": 0.6})  # pale pictures need an edge
    if token.caption is None:
        return image
    caption = TextArea(token.caption, textprops={"size": max(size - 4, 6), "color": "#555555"})
    return VPacker(children=[image, caption], align="center", pad=0, sep=1)


def _layout(tokens, width_px: float, height_px: float, renderer, height: float, size: float, fig: Figure):
    """Greedy line filling; returns the packed box, or None when it does not fit `height_px`.

    A run of consecutive pictures (VDL demo frames) moves to a new line as a whole when it fits on one line,
    so that a demonstration reads as one strip.
    """
    space = size * 0.35 * renderer.points_to_pixels(1.0)
    boxes = []
    for token in tokens:
        if token is BREAK:
            boxes.append((None, 0.0, False))
            continue
        box = _box(token, height, size)
        box.set_figure(fig)  # text needs the figure's dpi to be measured
        boxes.append((box, box.get_bbox(renderer).width, isinstance(token, Picture)))
    if height_px != float("inf") and any(w > width_px for _, w, _ in boxes):
        return None
    lines, line, used = [], [], 0.0
    for i, (box, w, is_picture) in enumerate(boxes):
        if box is None:
            lines.append(line)
            line, used = [], 0.0
            continue
        starts_run = is_picture and (i == 0 or not boxes[i - 1][2])
        if starts_run and line:
            run = 0.0
            for _, rw, rp in boxes[i:]:
                if not rp:
                    break
                run += rw + space
            if used + run > width_px and run - space <= width_px:
                lines.append(line)
                line, used = [], 0.0
        if line and used + space + w > width_px:
            lines.append(line)
            line, used = [], 0.0
        used += (space if line else 0.0) + w
        line.append(box)
    if line:
        lines.append(line)
    packed = VPacker(
        children=[HPacker(children=ln, align="center", pad=0, sep=size * 0.35) for ln in lines if ln],
        align="left", pad=0, sep=size * 0.3,
    )
    packed.set_figure(fig)
    return packed if packed.get_bbox(renderer).height <= height_px else None


def _draw_instruction(ax, row: SheetRow, renderer) -> None:
    ax.set_axis_off()
    ax.text(0, 1, row.title, transform=ax.transAxes, va="top", ha="left", size=9, color="#444444", weight="bold")
    if row.note:
        ax.text(0, 0, row.note, transform=ax.transAxes, va="bottom", ha="left", size=8.5, color="#666666",
                style="italic", wrap=False, clip_on=True)
    extent = ax.get_window_extent(renderer)
    top_px, bottom_px = 16 * renderer.points_to_pixels(1.0), (14 if row.note else 2) * renderer.points_to_pixels(1.0)
    room = extent.height - top_px - bottom_px
    tokens = _tokens(row.instruction)
    if not tokens:
        return
    for height, size in LADDER:
        packed = _layout(tokens, extent.width, room, renderer, height, size, ax.figure)
        if packed is not None:
            break
    else:
        packed = _layout(tokens, extent.width, float("inf"), renderer, *LADDER[-1], ax.figure)  # may overflow
    anchor = AnchoredOffsetbox(
        loc="upper left", child=packed, frameon=False, pad=0, borderpad=0,
        bbox_to_anchor=(0, 1 - top_px / extent.height), bbox_transform=ax.transAxes,
    )
    ax.add_artist(anchor)


def _draw_image(ax, rgb: np.ndarray | None, label: str | None) -> None:
    ax.set_xticks([])
    ax.set_yticks([])
    if rgb is None:
        ax.text(0.5, 0.5, "not stored", ha="center", va="center", size=9, color="#888888", transform=ax.transAxes)
    else:
        ax.imshow(rgb, interpolation="antialiased")
    if label:
        ax.set_title(label, size=9, color="#444444")


def _draw_actions(ax, row: SheetRow, first: bool, last: bool) -> None:
    ax.tick_params(labelsize=7)
    ax.set_ylim(-1.15, 1.15)
    ax.grid(alpha=0.3, lw=0.5)
    if row.actions is None or not len(row.actions):
        ax.text(0.5, 0.5, "actions not stored", ha="center", va="center", size=9, color="#888888", transform=ax.transAxes)
        return
    x = row.first_frame + np.arange(len(row.actions))
    dims = row.actions.shape[1]  # CALVIN's 7; other sources' actions show their first 7 components, unnormalised
    names = ACTION_NAMES if dims == len(ACTION_NAMES) else tuple(f"a{k}" for k in range(dims))
    for k, (name, (colour, style)) in enumerate(zip(names, ACTION_STYLES)):
        ax.plot(x, row.actions[:, k], color=colour, ls=style, lw=1.1 if k < 6 else 1.4, label=name)
    if (peak := float(np.abs(row.actions).max())) > 1.15:
        ax.set_ylim(-1.05 * peak, 1.05 * peak)
    ax.set_xlim(x[0], max(x[-1], x[0] + 1))
    if first:
        ax.set_title("rel_actions over the window", size=9, color="#444444")
        ax.legend(ncol=7, fontsize=6.5, loc="lower center", bbox_to_anchor=(0.5, 1.12), frameon=False,
                  handlelength=1.4, columnspacing=0.8)
    if last:
        ax.set_xlabel("frame", size=8)


def contact_sheet(rows: list[SheetRow], title: str) -> Figure:
    """The sheet as a Matplotlib figure (no pyplot state), ready for `save_png`."""
    height = HEADER_IN + ROW_IN * max(len(rows), 1)
    fig = Figure(figsize=(WIDTH_IN, height), dpi=DPI)
    canvas = FigureCanvasAgg(fig)
    fig.suptitle(title, x=0.01, y=1 - 0.12 / height, ha="left", va="top", size=12, weight="bold")
    if not rows:
        return fig
    grid = fig.add_gridspec(len(rows), 4, width_ratios=COLUMNS, left=0.01, right=0.99, wspace=0.06,
                            top=1 - HEADER_IN / height, bottom=0.35 / height, hspace=0.22)
    axes = [[fig.add_subplot(grid[r, c]) for c in range(4)] for r in range(len(rows))]
    renderer = canvas.get_renderer()
    for r, (row, (ax_s, ax_g, ax_i, ax_a)) in enumerate(zip(rows, axes)):
        _draw_image(ax_s, row.static, "static" if r == 0 else None)
        _draw_image(ax_g, row.gripper, "gripper" if r == 0 else None)
        _draw_actions(ax_a, row, r == 0, r == len(rows) - 1)
    for row, (_, _, ax_i, _) in zip(rows, axes):
        _draw_instruction(ax_i, row, renderer)
    return fig


def save_png(sheet: Figure | Image.Image, path: str | Path) -> Path:
    """Write a sheet (a Matplotlib figure or a Pillow image) atomically as PNG, with no Software tag or other
    metadata, so that the same sheet gives the same bytes."""
    path = Path(path)
    with atomic(path) as tmp:
        if isinstance(sheet, Image.Image):
            sheet.save(tmp, format="PNG", optimize=False)
        else:
            sheet.savefig(tmp, format="png", dpi=DPI, metadata={"Software": None})
    return path


@lru_cache(maxsize=8)
def font(size: int, bold: bool = False) -> ImageFont.FreeTypeFont:
    """DejaVu Sans at `size` px for Pillow-drawn sheets: it ships with Matplotlib, so sheets look alike everywhere."""
    path = font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans", weight="bold" if bold else "normal"))
    return ImageFont.truetype(path, size)


def wrap_words(text: str, width: float, face: ImageFont.FreeTypeFont) -> list[str]:
    """Greedy word wrap of `text` into lines at most `width` px wide in `face` (a longer word gets its own line)."""
    lines, line = [], ""
    for word in text.split():
        trial = f"{line} {word}".strip()
        if line and face.getlength(trial) > width:
            lines.append(line)
            line = word
        else:
            line = trial
    return lines + ([line] if line else [])
