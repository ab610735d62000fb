"""Contact sheets: the instruction drawn in reading order, seeded sample choice, shard and source previews, errors."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import typer
from PIL import Image
from typer.testing import CliRunner

from cli.data_preview import preview as preview_command
from oe_data.config import ConvertConfig
from oe_data.convert import convert
from oe_data.errors import ConfigError, ShardError
from oe_data.preview import choose, preview, preview_source, sample_row
from oe_data.render.sheet import DPI, HEADER_IN, ROW_IN, Picture, SheetRow, contact_sheet, save_png
from oe_data.shards.reader import ShardSet

SUBSETS = ("lang", "vdl", "vgr", "oif")


@pytest.fixture(scope="module")
def shards(calvin_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("preview") / "shards"
    convert(calvin_root / "training", out, ConvertConfig(subsets=SUBSETS))
    return ShardSet(out)


def _pixels(path):
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def _where(rgb, colour, tol=40):
    mask = (np.abs(rgb - np.array(colour)).sum(axis=2) < tol)
    ys, xs = np.nonzero(mask)
    return mask.sum(), (xs.mean() if len(xs) else None), (ys.mean() if len(ys) else None)


def _ocr_words(path, x0=0, x1=None):
    """(word, left x) read by tesseract from columns x0..x1 of the sheet."""
    pytesseract = pytest.importorskip("pytesseract")
    if shutil.which("tesseract") is None:
        pytest.skip("tesseract is not installed")
    rgb = _pixels(path)[:, x0:x1]
    ink = (rgb.max(2) - rgb.min(2) < 40) & (rgb.max(2) < 140)  # dark grey text only, not coloured pictures
    page = Image.fromarray(np.where(ink, 0, 255).astype(np.uint8))
    data = pytesseract.image_to_data(page, output_type=pytesseract.Output.DICT, config="--psm 11")
    return [(w.lower().strip("“”\"'.,"), x0 + x) for w, x in zip(data["text"], data["left"]) if w.strip()]


def test_sheet_draws_instruction_as_it_reads(tmp_path):
    t = np.linspace(-1, 1, 40)
    row = SheetRow(
        title="vos-0000001 · stack_block",
        static=np.full((200, 200, 3), (0, 200, 0), np.uint8),
        gripper=np.full((84, 84, 3), (0, 0, 220), np.uint8),
        instruction=["grasp the ", Picture(np.full((40, 40, 3), (230, 0, 0), np.uint8)), " and put it into ",
                     Picture(np.full((30, 50, 3), (240, 220, 0), np.uint8))],
        actions=np.stack([t * 0.5] * 6 + [np.sign(t)], axis=1),
        first_frame=100,
    )
    path = save_png(contact_sheet([row], "a test sheet"), tmp_path / "sheet.png")
    rgb = _pixels(path)
    assert rgb.shape == (round((HEADER_IN + ROW_IN) * DPI), 1500, 3)
    green, gx, _ = _where(rgb, (0, 200, 0))
    blue, bx, _ = _where(rgb, (0, 0, 220))
    red, rx, ry = _where(rgb, (230, 0, 0))
    yellow, yx, yy = _where(rgb, (240, 220, 0))
    assert green > 120 * 120 and blue > 120 * 120  # both observations drawn large
    assert gx < bx < rx < yx  # static, gripper, then the instruction's pictures in order
    assert red > 40 * 40 and yellow > 30 * 50 and abs(ry - yy) < 5  # on one line, upscaled
    words = dict(_ocr_words(path, 360, 1100))
    assert words["grasp"] < rx < words["put"] < yx  # text and pictures interleaved as the instruction reads


def test_choose_is_seeded():
    assert choose(20, 5, 3) == choose(20, 5, 3)
    assert choose(20, 5, 3) != choose(20, 5, 4)
    picks = choose(20, 5, 3)
    assert picks == sorted(set(picks)) and len(picks) == 5 and all(0 <= i < 20 for i in picks)
    assert choose(3, 8, 0) == [0, 1, 2]


def test_sample_row_resolves_frames_and_actions(shards):
    sample = shards.sample("vdl", 0)
    row = sample_row(shards, sample)
    pictures = [p for p in row.instruction if isinstance(p, Picture)]
    assert [p.caption for p in pictures] == [f"frame {f}" for f in sample.frames()]
    np.testing.assert_array_equal(pictures[-1].rgb, shards.frame(sample.end_frame).rgb_static)
    np.testing.assert_array_equal(row.static, shards.frame(sample.start_frame).rgb_static)
    np.testing.assert_array_equal(row.actions, shards.vectors("rel_actions", sample.start_frame, sample.end_frame))
    assert row.instruction[0] == "perform the demonstrated actions in " and "source:" in row.note


def test_preview_shards_one_sheet_per_subset(shards, tmp_path):
    written = preview(shards.root, tmp_path / "p.png", "vdl", n=3, seed=1)
    assert written == [tmp_path / "p.png"]
    assert _pixels(written[0]).shape[0] == round((HEADER_IN + 3 * ROW_IN) * DPI)
    again = preview(shards.root, tmp_path / "q.png", "vdl", n=3, seed=1)
    assert written[0].read_bytes() == again[0].read_bytes()  # same seed, same sheet
    words = [w for w, _ in _ocr_words(written[0], 360, 1100)]  # the instruction column
    assert "demonstrated" in words and "perform" in words
    every = preview(shards.root, tmp_path / "all.png", None, n=1, seed=0)
    assert [p.name for p in every] == [f"all-{s}.png" for s in shards.subsets]


def test_preview_source_shows_annotations(calvin_root, tmp_path):
    (path,) = preview_source(calvin_root / "validation", tmp_path / "src.png", n=2, seed=0)
    assert _pixels(path).shape[0] == round((HEADER_IN + 2 * ROW_IN) * DPI)
    words = {w for w, _ in _ocr_words(path, 360, 1100)}
    assert {"frame", "validation", "window"} <= words
    with pytest.raises(ConfigError, match="--subset applies to shard sets"):
        preview(calvin_root / "validation", tmp_path / "x.png", "vos")


def test_bad_input(shards, tmp_path):
    broken = tmp_path / "broken"
    (broken / "frames").mkdir(parents=True)
    with pytest.raises(ShardError, match="has no manifest.json"):
        preview(broken, tmp_path / "x.png")
    with pytest.raises(ConfigError, match="unknown subset"):
        preview(shards.root, tmp_path / "x.png", "nope")
    with pytest.raises(ShardError, match="has no subset 'vos'"):
        preview(shards.root, tmp_path / "x.png", "vos")
    with pytest.raises(ConfigError, match="--n"):
        preview(shards.root, tmp_path / "x.png", n=0)
    with pytest.raises(ConfigError, match=".png"):
        preview(shards.root, tmp_path / "x.jpg")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ShardError, match="neither a shard set"):
        preview(tmp_path / "empty", tmp_path / "x.png")


def test_cli_exit_codes(shards, tmp_path):
    app = typer.Typer()
    app.command()(preview_command)
    runner = CliRunner()
    ok = runner.invoke(app, [str(shards.root), "--subset", "lang", "--n", "2", "--out", str(tmp_path / "c.png")])
    assert ok.exit_code == 0, ok.output
    assert (tmp_path / "c.png").exists() and "wrote" in ok.output
    bad = runner.invoke(app, [str(shards.root), "--subset", "nope", "--out", str(tmp_path / "d.png")])
    assert bad.exit_code == 2
    assert bad.stderr.strip().count("\n") == 0 and bad.stderr.startswith("error: unknown subset")
    (tmp_path / "half" / "samples").mkdir(parents=True)
    missing = runner.invoke(app, [str(tmp_path / "half"), "--out", str(tmp_path / "e.png")])
    assert missing.exit_code == 2 and "has no manifest.json" in missing.stderr
