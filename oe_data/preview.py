"""Contact sheets of a shard set (per subset) or of a source's raw annotations, for a person to look at."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from oe_data import images, layout
from oe_data.config import check_seed
from oe_data.errors import ConfigError, ShardError, SourceError
from oe_data.subsets import registry
from oe_data.subsets.vdl import demo_frames
from oe_data.records import Sample
from oe_data.render.sheet import BREAK, Picture, SheetRow, contact_sheet, save_png
from oe_data.shards.manifest import looks_like_shard_set
from oe_data.shards.reader import ShardSet, open as open_shards
from oe_data.sources.registry import kind_of, open_source

SOURCE_FRAMES = 4  # frames shown across a raw annotation window, first and last included


def choose(total: int, n: int, seed: int) -> list[int]:
    """`n` distinct row numbers out of `total`, seeded, in ascending order."""
    rng = np.random.default_rng(seed)
    return sorted(rng.choice(total, size=min(n, total), replace=False).tolist())


def _check(n: int, out: Path, seed: int) -> None:
    check_seed(seed)
    if n < 1:
        raise ConfigError(f"--n must be at least 1, got {n}")
    if out.suffix.lower() != ".png":
        raise ConfigError(f"the contact sheet is a PNG; give --out a .png name (got '{out.name}')")


def _parse_subsets(subset: str | None, present: list[str]) -> list[str]:
    if subset is None or subset.strip() in ("", "all"):
        return present
    wanted = [s.strip() for s in subset.split(",") if s.strip()]
    unknown = [s for s in wanted if s not in registry.names()]
    if unknown:
        raise ConfigError(f"unknown subset(s) {', '.join(unknown)}; choose from {', '.join(registry.names())} or all")
    return wanted


def _picture(data: bytes, sample: Sample, pos: int, root: Path) -> Picture:
    try:
        return Picture(images.decode(data))
    except ValueError:
        raise ShardError(f"instruction image of sample {sample.sample_id} does not decode", root, pos) from None


def sample_row(shards: ShardSet, sample: Sample) -> SheetRow:
    """One sheet row of a stored sample: its first frame, its instruction with pictures resolved, its actions."""
    first_camera, second = (shards.camera_names + [None])[:2]
    parts: list = []
    for pos, seg in enumerate(sample.instruction):
        if seg.text is not None:
            parts.append(seg.text)
        elif seg.image is not None:
            parts.append(_picture(seg.image, sample, pos, shards.root))
        elif shards.has_frame(seg.frame):
            parts.append(Picture(shards.frame(seg.frame).images[first_camera], caption=f"frame {seg.frame}"))
        else:
            parts.append(f"[frame {seg.frame} not stored]")
    first = shards.frame(sample.start_frame) if shards.has_frame(sample.start_frame) else None
    try:
        actions = shards.vectors(shards.action_key, sample.start_frame, sample.end_frame)
    except ShardError:
        actions = None
    n = sample.end_frame - sample.start_frame + 1
    scene = f" · {first.scene}" if first is not None and first.scene else ""
    title = f"{sample.sample_id} · {sample.task or 'no task (raw segment)'} · frames {sample.start_frame}–{sample.end_frame} ({n}){scene}"
    plain = sample.subset == "lang" or not sample.source_text
    return SheetRow(
        title=title,
        static=None if first is None else first.images[first_camera],
        gripper=None if first is None or second is None else first.images[second],
        instruction=parts,
        actions=actions,
        first_frame=sample.start_frame,
        note=None if plain else f"source: “{sample.source_text}”",
    )


def _subset_path(out: Path, subset: str, several: bool) -> Path:
    return out.with_name(f"{out.stem}-{subset}{out.suffix}") if several else out


def preview_shards(root: str | Path, out: str | Path, subset: str | None = None, n: int = 8, seed: int = 0) -> list[Path]:
    """One sheet per subset (`out`, or `<stem>-<subset>.png` when several) of `n` seeded samples each."""
    root, out = Path(root), Path(out)
    _check(n, out, seed)
    shards = open_shards(root)
    subsets = _parse_subsets(subset, shards.subsets)
    if not subsets:
        raise ShardError("holds no samples", root)
    written = []
    for name in subsets:
        table = shards.samples(name)  # raises ShardError for a subset the set does not hold
        if table.num_rows == 0:
            raise ShardError(f"subset '{name}' has no samples", root)
        picks = choose(table.num_rows, n, seed)
        rows = [sample_row(shards, shards.sample(name, i)) for i in picks]
        title = f"{name} · {len(rows)} of {table.num_rows} samples (seed {seed}) · {root}"
        written.append(save_png(contact_sheet(rows, title), _subset_path(out, name, len(subsets) > 1)))
    return written


def _window_row(split, window) -> SheetRow:
    cameras = [c.name for c in split.cameras][:2]
    action = split.metadata()["action"] or split.vectors[0].name
    first = split.read(window.start, tuple(cameras))
    pictures = [Picture(split.read(f, (cameras[0],))[cameras[0]], caption=f"frame {f}")
                for f in demo_frames(window.start, window.end, SOURCE_FRAMES)]
    frames = range(window.start, window.end + 1)
    actions = np.stack([a[action] for _, a in split.iter_frames(frames, (action,))])
    scene = f" · {window.scene}" if window.scene else ""
    title = (f"{split.name} window {window.index} · {window.task} · frames {window.start}–{window.end} "
             f"({window.end - window.start + 1}){scene}")
    return SheetRow(title=title, static=first[cameras[0]], gripper=first[cameras[1]] if len(cameras) > 1 else None,
                    instruction=[f"“{window.text}”", BREAK, *pictures], actions=actions, first_frame=window.start)


def preview_source(src: str | Path, out: str | Path, n: int = 8, seed: int = 0) -> list[Path]:
    """One sheet of `n` seeded annotation windows of a source (every split of a root pooled)."""
    src, out = Path(src), Path(out)
    _check(n, out, seed)
    opened = open_source(src)
    pool = [(split, w) for split in opened.splits.values() for w in split.windows]
    if not pool:
        raise SourceError("has no annotated windows", src)
    rows = [_window_row(*pool[i]) for i in choose(len(pool), n, seed)]
    title = f"{opened.kind} annotations · {len(rows)} of {len(pool)} windows (seed {seed}) · {src}"
    return [save_png(contact_sheet(rows, title), out)]


def preview(path: str | Path, out: str | Path, subset: str | None = None, n: int = 8, seed: int = 0) -> list[Path]:
    """A shard set's samples, or a CALVIN source's annotations, as contact sheets; returns the PNGs written."""
    path = Path(path)
    if not path.exists():
        raise ShardError("does not exist", path)
    if looks_like_shard_set(path):
        return preview_shards(path, out, subset, n, seed)
    nested = sorted(p.parent.name for p in path.glob(f"*/{layout.MANIFEST}"))
    if nested:
        raise ShardError(f"holds several shard sets ({', '.join(nested)}); preview one of them, e.g. {path / nested[0]}", path)
    if kind_of(path) is not None:
        if subset not in (None, "", "all"):
            raise ConfigError("--subset applies to shard sets; a source has only its annotations")
        return preview_source(path, out, n, seed)
    raise ShardError(f"is neither a shard set (no {layout.MANIFEST}) nor a source (CALVIN split or root, LeRobot root)", path)
